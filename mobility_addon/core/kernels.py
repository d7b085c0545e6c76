"""Optional compiled kernels: the hot inner loops of the quality model (``_cf``'s rotation
products, rotations applied to vectors, cross products and Rodrigues' rotations, the legs' rate
limits, the capsules' segment distances), compiled by numba when it is importable.

The numpy route stays the reference and the default. ``start(cache_dir)`` compiles the kernels
in a background thread (into `cache_dir`, so the next session loads them in a fraction of a
second); until they are ready every call takes the numpy route, so a map never waits for the
compiler. Each kernel does the numpy route's arithmetic in the same order (no fast-math, no
fused multiply-add), so the results agree to rounding and the classes are the same
(tests/test_kernels.py compares maps cell by cell). Kernels are serial (no ``parallel=True``:
numba's threading layers can abort Blender's process on macOS) and release the GIL, so the
quality model's threads over chunks run them side by side.

A map started while the kernels compile may take them for its last chunks; the routes agree
to rounding. The functions below are plain Python, written for numba's compiler; without numba
they are never called. Core never imports bpy: Blender's side (``blender/compiled.py``) passes
the cache directory in.
"""

from __future__ import annotations

import importlib.util
import logging
import math
import os
import threading

import numpy as np

log = logging.getLogger(__name__)

_HELPERS = ("_unit3", "_change", "_wrap")  # plain functions the kernels call
_ready: dict = {}  # kernel name -> compiled function, once all are compiled
_state = {"enabled": True, "thread": None, "error": None}


def available() -> bool:
    """Whether numba can be imported here."""
    return importlib.util.find_spec("numba") is not None


def ready() -> bool:
    """Whether the compiled kernels are in use (compiled, and not switched off)."""
    return bool(_ready) and _state["enabled"]


def enable(on: bool) -> None:
    """Switch the compiled kernels on or off (the numpy route); they stay compiled."""
    _state["enabled"] = bool(on)


def get(name: str):
    """The compiled kernel `name`, or None: the numpy route."""
    return _ready.get(name) if _state["enabled"] else None


def status() -> str:
    if _ready:
        return "compiled kernels in use" if _state["enabled"] else "compiled kernels off"
    if _state["error"]:
        return "numpy route (the kernels failed to compile: %s)" % _state["error"]
    if _state["thread"] is not None:
        return "numpy route while the kernels compile"
    return "numpy route" + ("" if available() else " (numba is not installed)")


def start(cache_dir: str | None = None, background: bool = True) -> threading.Thread | None:
    """Compile the kernels (once per process) when numba is importable, into `cache_dir` (the
    extension's user directory in Blender). In the background by default: returns the thread,
    or None when there is nothing to do. Failures are logged and leave the numpy route."""
    if _ready or _state["thread"] is not None or not available():
        return None
    if background:
        thread = threading.Thread(target=_compile, args=(cache_dir,), daemon=True)
        _state["thread"] = thread
        thread.start()
        return thread
    _compile(cache_dir)
    return None


def wait(timeout: float | None = None) -> bool:
    """Wait for a background compile; whether the kernels are ready."""
    thread = _state["thread"]
    if thread is not None:
        thread.join(timeout)
    return bool(_ready)


def _compile(cache_dir: str | None) -> None:
    try:
        import numba  # pyright: ignore[reportMissingImports]
        from numba import types  # pyright: ignore[reportMissingImports]

        if cache_dir:
            os.makedirs(cache_dir, exist_ok=True)
            numba.config.CACHE_DIR = str(cache_dir)  # read when a cached kernel is made
        f8 = types.float64
        b1 = types.boolean
        i8 = types.int64

        def array(ndim, readonly=True):
            return types.Array(f8, ndim, "A", readonly=readonly)

        signatures = {
            "product": (_product, (array(4), array(4), b1, array(4, False))),
            "matvec": (_matvec, (array(4), array(3), array(3, False))),
            "cross": (_cross, (array(3), array(3), array(3, False))),
            "rodrigues": (_rodrigues, (array(3), array(2), array(2), array(4, False))),
            "rate_limited": (
                _rate_limited,
                (array(2), array(1), array(1), i8, array(2, False)),
            ),
            "segment_distance": (
                _segment_distance,
                (array(3), array(3), array(3), array(2), array(2), array(2, False)),
            ),
            "roll_angle": (
                _roll_angle,
                (array(3), array(3), array(3), array(2), array(2), array(2, False)),
            ),
            "roll_apply": (
                _roll_apply,
                (array(3), array(3), array(2), array(4, False), array(3, False)),
            ),
            "pose_angles": (
                _pose_angles,
                (array(3), array(3), array(3), array(4), array(1), array(1))
                + (types.Array(i8, 1, "A", readonly=True), types.Array(b1, 1, "A", readonly=True))
                + (f8, f8, array(3, False)),
            ),
            "pivot_need": (
                _pivot_need,
                (array(4), array(3), array(1), array(1), array(1), array(1))
                + (types.Array(b1, 1, "A", readonly=True), f8, array(2, False)),
            ),
            "pivot_apply": (
                _pivot_apply,
                (array(3), array(4), array(3), array(2), array(3, False), array(4, False)),
            ),
            "partial_rotation": (_partial_rotation, (array(4), array(2), array(4, False))),
            "two_bone": (
                _two_bone,
                (array(3), array(2), array(2), array(2), array(3), array(3), f8)
                + (array(3, False), array(3, False), array(2, False), array(3, False)),
            ),
            "aligning": (_aligning, (array(3), array(3), array(3), array(3), array(4, False))),
            "joint_changes": (
                _joint_changes,
                (array(4), array(4), array(4), array(4), array(3, False)),
            ),
        }
        for name in _HELPERS:  # compiled first: the kernels call them through the globals
            globals()[name] = numba.njit(cache=bool(cache_dir), inline="always")(globals()[name])
        compiled = {
            name: numba.njit(
                types.void(*sig), cache=bool(cache_dir), nogil=True, error_model="numpy"
            )(fn)
            for name, (fn, sig) in signatures.items()
        }
        _ready.update(compiled)
        log.info("compiled kernels ready (%s)", numba.__version__)
    except Exception as exc:  # the numpy route goes on
        _state["error"] = str(exc) or type(exc).__name__
        log.warning("compiled kernels unavailable: %s", exc)


# --- the kernels: arrays already broadcast to one shape, the output passed in ---------------


def _product(a, b, transpose_a, out):
    """out = a b (or a^T b), rotations (3, 3, P, Q)."""
    for i in range(3):
        for k in range(3):
            for p in range(out.shape[2]):
                for q in range(out.shape[3]):
                    if transpose_a:
                        r0, r1, r2 = a[0, i, p, q], a[1, i, p, q], a[2, i, p, q]
                    else:
                        r0, r1, r2 = a[i, 0, p, q], a[i, 1, p, q], a[i, 2, p, q]
                    out[i, k, p, q] = r0 * b[0, k, p, q] + r1 * b[1, k, p, q] + r2 * b[2, k, p, q]


def _matvec(m, v, out):
    """out = m v, rotations (3, 3, P, Q) and vectors (3, P, Q)."""
    for i in range(3):
        for p in range(out.shape[1]):
            for q in range(out.shape[2]):
                out[i, p, q] = (
                    m[i, 0, p, q] * v[0, p, q]
                    + m[i, 1, p, q] * v[1, p, q]
                    + (m[i, 2, p, q] * v[2, p, q])
                )


def _cross(a, b, out):
    for p in range(out.shape[1]):
        for q in range(out.shape[2]):
            out[0, p, q] = a[1, p, q] * b[2, p, q] - a[2, p, q] * b[1, p, q]
            out[1, p, q] = a[2, p, q] * b[0, p, q] - a[0, p, q] * b[2, p, q]
            out[2, p, q] = a[0, p, q] * b[1, p, q] - a[1, p, q] * b[0, p, q]


def _rodrigues(axis, c, s, out):
    """Rotations (3, 3, P, Q) about unit axes (3, P, Q) by cosines and sines (P, Q)."""
    for p in range(c.shape[0]):
        for q in range(c.shape[1]):
            cc, ss = c[p, q], s[p, q]
            x, y, z = axis[0, p, q], axis[1, p, q], axis[2, p, q]
            t = 1.0 - cc
            tx, ty, tz = t * x, t * y, t * z
            sx, sy, sz = ss * x, ss * y, ss * z
            xy, xz, yz = tx * y, tx * z, ty * z
            out[0, 0, p, q] = cc + tx * x
            out[1, 1, p, q] = cc + ty * y
            out[2, 2, p, q] = cc + tz * z
            out[0, 1, p, q] = xy - sz
            out[1, 0, p, q] = xy + sz
            out[0, 2, p, q] = xz + sy
            out[2, 0, p, q] = xz - sy
            out[1, 2, p, q] = yz - sx
            out[2, 1, p, q] = yz + sx


def _rate_limited(angle, up, down, reach, out):
    """``legs._rate_limited`` on rows (R, N), `up` and `down` the rates summed from frame 0:
    the envelope falling from the frames before and rising to the frames after, two passes
    (the numpy route takes the max over every frame within `reach`: the same envelope, as
    beyond `reach` nothing is left above 0; sums regrouped, so equal to rounding)."""
    n = angle.shape[1]
    for r in range(angle.shape[0]):
        best = angle[r, 0]
        out[r, 0] = best
        for i in range(1, n):
            best = max(angle[r, i], best - (down[i] - down[i - 1]))
            out[r, i] = best
        best = angle[r, n - 1]
        for i in range(n - 2, -1, -1):
            best = max(angle[r, i], best - (up[i + 1] - up[i]))
            if best > out[r, i]:
                out[r, i] = best


def _segment_distance(d1, d2, r, a, e, out):
    """``quality._segment_distance`` of (3, P, Q) directions and offsets, squared lengths
    (P, Q) given."""
    eps = 1e-12
    for p in range(out.shape[0]):
        for q in range(out.shape[1]):
            x0, x1, x2 = d1[0, p, q], d1[1, p, q], d1[2, p, q]
            y0, y1, y2 = d2[0, p, q], d2[1, p, q], d2[2, p, q]
            r0, r1, r2 = r[0, p, q], r[1, p, q], r[2, p, q]
            aa, ee = a[p, q], e[p, q]
            b = x0 * y0 + x1 * y1 + x2 * y2
            c = x0 * r0 + x1 * r1 + x2 * r2
            f = y0 * r0 + y1 * r1 + y2 * r2
            a_ok, e_ok = aa > eps, ee > eps
            a_safe = aa if a_ok else 1.0
            e_safe = ee if e_ok else 1.0
            denom = aa * ee - b * b
            s = 0.0
            if denom > eps * a_safe * e_safe:
                s = min(max((b * f - c * ee) / denom, 0.0), 1.0)
            t = (b * s + f) / e_safe
            t_clamped = min(max(t, 0.0), 1.0)
            if t != t_clamped:
                s = min(max((b * t_clamped - c) / a_safe, 0.0), 1.0)
            if not a_ok:
                s = 0.0
            t = t_clamped if e_ok else 0.0
            if not (e_ok or not a_ok):
                s = min(max(-c / a_safe, 0.0), 1.0)
            g0 = r0 + x0 * s - y0 * t
            g1 = r1 + x1 * s - y1 * t
            g2 = r2 + x2 * s - y2 * t
            out[p, q] = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)


def _unit3(x0, x1, x2):
    n = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    n = n if n > 1e-12 else 1.0
    return x0 / n, x1 / n, x2 / n


def _aligning(from_dir, from_normal, to_dir, to_normal, out):
    """``ik.aligning_rotation_cf`` of (3, P, Q) directions and normals into (3, 3, P, Q)."""
    for p in range(out.shape[2]):
        for q in range(out.shape[3]):
            x0, x1, x2 = _unit3(from_dir[0, p, q], from_dir[1, p, q], from_dir[2, p, q])
            n0, n1, n2 = from_normal[0, p, q], from_normal[1, p, q], from_normal[2, p, q]
            d = x0 * n0 + x1 * n1 + x2 * n2
            z0, z1, z2 = _unit3(n0 - d * x0, n1 - d * x1, n2 - d * x2)
            y0, y1, y2 = z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0
            u0, u1, u2 = _unit3(to_dir[0, p, q], to_dir[1, p, q], to_dir[2, p, q])
            w0, w1, w2 = to_normal[0, p, q], to_normal[1, p, q], to_normal[2, p, q]
            v0, v1, v2 = w1 * u2 - w2 * u1, w2 * u0 - w0 * u2, w0 * u1 - w1 * u0
            after = ((u0, v0, w0), (u1, v1, w1), (u2, v2, w2))  # rows of (x, y, z) columns
            before = ((x0, y0, z0), (x1, y1, z1), (x2, y2, z2))
            for i in range(3):
                a = after[i]
                for k in range(3):
                    b = before[k]
                    out[i, k, p, q] = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _change(m, prev):
    """The angle between rotations (3, 3) `m` and `prev`, as ``sampling._change_angles``."""
    total = 0.0
    for i in range(3):
        for j in range(3):
            d = m[i, j] - prev[i, j]
            total += d * d
    return 2.0 * math.asin(min(math.sqrt(total) / (2.0 * math.sqrt(2.0)), 1.0))


def _joint_changes(parent_t, thigh, shin, foot, out):
    """Per frame step the turn (3, P, Q - 1) of the hip (the thigh in its parent, `parent_t`
    transposed), knee (the shin in the thigh) and ankle (the foot in the shin), of world
    rotations (3, 3, P, Q)."""
    local = np.empty((2, 3, 3, 3))  # (previous, current) x joint
    for p in range(thigh.shape[2]):
        for q in range(thigh.shape[3]):
            cur = local[q % 2]
            for i in range(3):
                for k in range(3):
                    cur[0, i, k] = (
                        parent_t[i, 0, p, q] * thigh[0, k, p, q]
                        + parent_t[i, 1, p, q] * thigh[1, k, p, q]
                        + parent_t[i, 2, p, q] * thigh[2, k, p, q]
                    )
                    cur[1, i, k] = (
                        thigh[0, i, p, q] * shin[0, k, p, q]
                        + thigh[1, i, p, q] * shin[1, k, p, q]
                        + thigh[2, i, p, q] * shin[2, k, p, q]
                    )
                    cur[2, i, k] = (
                        shin[0, i, p, q] * foot[0, k, p, q]
                        + shin[1, i, p, q] * foot[1, k, p, q]
                        + shin[2, i, p, q] * foot[2, k, p, q]
                    )
            if q > 0:
                prev = local[(q - 1) % 2]
                for j in range(3):
                    out[j, p, q - 1] = _change(cur[j], prev[j])


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def _roll_angle(ankle, ball, hip, limit, most, out):
    """``legs._roll_over_ball_cf``'s turn (P, Q) before its rate limit, of the planted ankle,
    the ball from it and the hip (3, P, Q), the hip's reach `limit` and the most (P, Q)."""
    for p in range(out.shape[0]):
        for q in range(out.shape[1]):
            r0, r1, r2 = -ball[0, p, q], -ball[1, p, q], -ball[2, p, q]
            x0, x1, x2 = _unit3(r1 * 1.0 - r2 * 0.0, r2 * 0.0 - r0 * 1.0, r0 * 0.0 - r1 * 0.0)
            c0, c1, c2 = x1 * r2 - x2 * r1, x2 * r0 - x0 * r2, x0 * r1 - x1 * r0
            b0 = ankle[0, p, q] + ball[0, p, q] - hip[0, p, q]
            b1 = ankle[1, p, q] + ball[1, p, q] - hip[1, p, q]
            b2 = ankle[2, p, q] + ball[2, p, q] - hip[2, p, q]
            cos_part = 2 * (b0 * r0 + b1 * r1 + b2 * r2)
            sin_part = 2 * (b0 * c0 + b1 * c1 + b2 * c2)
            amplitude = max(math.hypot(cos_part, sin_part), 1e-12)
            phase = math.atan2(sin_part, cos_part)
            limit2 = limit[p, q] ** 2
            wanted = (limit2 - (b0 * b0 + b1 * b1 + b2 * b2) - (r0 * r0 + r1 * r1 + r2 * r2)) / (
                amplitude
            )
            spread = math.acos(min(max(wanted, -1.0), 1.0))
            first, second = _wrap(phase + spread), _wrap(phase - spread)
            angle = second if abs(second) < abs(first) else first
            a0 = ankle[0, p, q] - hip[0, p, q]
            a1 = ankle[1, p, q] - hip[1, p, q]
            a2 = ankle[2, p, q] - hip[2, p, q]
            m = most[p, q]
            out[p, q] = min(max(angle, -m), m) if a0 * a0 + a1 * a1 + a2 * a2 > limit2 else 0.0


def _roll_apply(ankle, ball, angle, turn, moved):
    """The roll (3, 3, P, Q) by `angle` (P, Q) within the heel straight over the ball, and the
    ankle it moves to (3, P, Q): the rest of ``legs._roll_over_ball_cf``."""
    for p in range(angle.shape[0]):
        for q in range(angle.shape[1]):
            r0, r1, r2 = -ball[0, p, q], -ball[1, p, q], -ball[2, p, q]
            x0, x1, x2 = _unit3(r1 * 1.0 - r2 * 0.0, r2 * 0.0 - r0 * 1.0, r0 * 0.0 - r1 * 0.0)
            c0, c1, c2 = x1 * r2 - x2 * r1, x2 * r0 - x0 * r2, x0 * r1 - x1 * r0
            upright = max(math.pi / 2 - math.atan2(r2, math.hypot(r0, r1)), 0.0)
            a = min(max(angle[p, q], -upright), upright)
            cc, ss = math.cos(a), math.sin(a)
            t = 1.0 - cc
            tx, ty, tz = t * x0, t * x1, t * x2
            sx, sy, sz = ss * x0, ss * x1, ss * x2
            xy, xz, yz = tx * x1, tx * x2, ty * x2
            turn[0, 0, p, q] = cc + tx * x0
            turn[1, 1, p, q] = cc + ty * x1
            turn[2, 2, p, q] = cc + tz * x2
            turn[0, 1, p, q] = xy - sz
            turn[1, 0, p, q] = xy + sz
            turn[0, 2, p, q] = xz + sy
            turn[2, 0, p, q] = xz - sy
            turn[1, 2, p, q] = yz - sx
            turn[2, 1, p, q] = yz + sx
            moved[0, p, q] = ankle[0, p, q] + ball[0, p, q] + cc * r0 + ss * c0
            moved[1, p, q] = ankle[1, p, q] + ball[1, p, q] + cc * r1 + ss * c1
            moved[2, p, q] = ankle[2, p, q] + ball[2, p, q] + cc * r2 + ss * c2


def _pose_angles(hip, knee, ankle, foot, ball, theta, anchors, held, straight, steep, out):
    """``sampling.QualityModel._pose_angles`` of the joints (3, P, Q) and foot rotations
    (3, 3, P, Q): out (5, P, Q) the knee-from-foot angle, heel lift, pelvis turn over the plant,
    knee bend, pelvis heading against the foot; `ball` (3,) the ball in the foot's frame,
    `theta` (Q,) the ground yaw, `anchors` (Q,) the plants, `held` (Q,) frames held on one."""
    for p in range(out.shape[1]):
        for q in range(out.shape[2]):
            h0, h1, h2 = hip[0, p, q], hip[1, p, q], hip[2, p, q]
            k0, k1, k2 = knee[0, p, q], knee[1, p, q], knee[2, p, q]
            a0, a1, a2 = ankle[0, p, q] - h0, ankle[1, p, q] - h1, ankle[2, p, q] - h2
            n = math.sqrt(max(a0 * a0 + a1 * a1 + a2 * a2, 1e-18))
            a0, a1, a2 = a0 / n, a1 / n, a2 / n
            t0, t1, t2 = k0 - h0, k1 - h1, k2 - h2
            d = t0 * a0 + t1 * a1 + t2 * a2
            b0, b1 = t0 - d * a0, t1 - d * a1
            f0 = (
                foot[0, 0, p, q] * ball[0] + foot[0, 1, p, q] * ball[1] + foot[0, 2, p, q] * ball[2]
            )
            f1 = (
                foot[1, 0, p, q] * ball[0] + foot[1, 1, p, q] * ball[1] + foot[1, 2, p, q] * ball[2]
            )
            f2 = (
                foot[2, 0, p, q] * ball[0] + foot[2, 1, p, q] * ball[1] + foot[2, 2, p, q] * ball[2]
            )
            if abs(f2) > steep * math.sqrt(f0 * f0 + f1 * f1 + f2 * f2):
                foot_yaw = math.nan
            else:
                foot_yaw = math.atan2(f1, f0)
            if math.hypot(b0, b1) < straight:
                out[0, p, q] = math.nan
            else:
                out[0, p, q] = _wrap(math.atan2(b1, b0) - foot_yaw)
            out[1, p, q] = math.atan2(-f2, math.hypot(f0, f1))
            out[4, p, q] = _wrap(theta[q] - foot_yaw)
            s0, s1, s2 = ankle[0, p, q] - k0, ankle[1, p, q] - k1, ankle[2, p, q] - k2
            cos = (t0 * s0 + t1 * s1 + t2 * s2) / math.sqrt(
                max((t0 * t0 + t1 * t1 + t2 * t2) * (s0 * s0 + s1 * s1 + s2 * s2), 1e-18)
            )
            out[3, p, q] = math.acos(min(max(cos, -1.0), 1.0))
        for q in range(out.shape[2]):
            out[2, p, q] = _wrap(out[4, p, q] - out[4, p, anchors[q]]) if held[q] else 0.0


def _pivot_need(turn, forward, facing, centre, low, high, held, tan_steep, out):
    """``legs._pivot_on_ball_cf``'s swivel needed (P, Q) to bring the planted foot's heading
    (its carried `forward` (3, P, Q) turned by the plant's `turn` (3, 3, P, Q)) back within
    `centre` + [`low`, `high`] (Q,) against the pelvis `facing` (Q,), on `held` frames."""
    for p in range(out.shape[0]):
        for q in range(out.shape[1]):
            v0, v1, v2 = forward[0, p, q], forward[1, p, q], forward[2, p, q]
            f0 = turn[0, 0, p, q] * v0 + turn[0, 1, p, q] * v1 + turn[0, 2, p, q] * v2
            f1 = turn[1, 0, p, q] * v0 + turn[1, 1, p, q] * v1 + turn[1, 2, p, q] * v2
            f2 = turn[2, 0, p, q] * v0 + turn[2, 1, p, q] * v1 + turn[2, 2, p, q] * v2
            off = _wrap(math.atan2(f1, f0) - facing[q] - centre[q])
            if held[q] and abs(f2) <= tan_steep * math.hypot(f0, f1):
                out[p, q] = min(max(off, low[q]), high[q]) - off
            else:
                out[p, q] = 0.0


def _pivot_apply(plant, turn, offset, angle, moved, turned):
    """The plant (3, P, Q) and its turn (3, 3, P, Q) swivelled by `angle` (P, Q) about the
    vertical through the ball, `offset` (3, P, Q) from the ankle in the carried foot."""
    for p in range(angle.shape[0]):
        for q in range(angle.shape[1]):
            c, s = math.cos(angle[p, q]), math.sin(angle[p, q])
            o0, o1, o2 = offset[0, p, q], offset[1, p, q], offset[2, p, q]
            x0, x1, x2 = plant[0, p, q], plant[1, p, q], plant[2, p, q]
            e0 = x0 + (turn[0, 0, p, q] * o0 + turn[0, 1, p, q] * o1 + turn[0, 2, p, q] * o2)
            e1 = x1 + (turn[1, 0, p, q] * o0 + turn[1, 1, p, q] * o1 + turn[1, 2, p, q] * o2)
            e2 = x2 + (turn[2, 0, p, q] * o0 + turn[2, 1, p, q] * o1 + turn[2, 2, p, q] * o2)
            d0, d1, d2 = x0 - e0, x1 - e1, x2 - e2
            moved[0, p, q] = e0 + (c * d0 + -s * d1 + 0.0 * d2)
            moved[1, p, q] = e1 + (s * d0 + c * d1 + 0.0 * d2)
            moved[2, p, q] = e2 + (0.0 * d0 + 0.0 * d1 + 1.0 * d2)
            for k in range(3):
                t0, t1, t2 = turn[0, k, p, q], turn[1, k, p, q], turn[2, k, p, q]
                turned[0, k, p, q] = c * t0 + -s * t1 + 0.0 * t2
                turned[1, k, p, q] = s * t0 + c * t1 + 0.0 * t2
                turned[2, k, p, q] = 0.0 * t0 + 0.0 * t1 + 1.0 * t2


def _partial_rotation(rot, weight, out):
    """``_cf.partial_rotation_cf``: rotations (3, 3, P, Q) taken `weight` (P, Q) of the way."""
    for p in range(out.shape[2]):
        for q in range(out.shape[3]):
            k0 = 0.5 * (rot[2, 1, p, q] - rot[1, 2, p, q])
            k1 = 0.5 * (rot[0, 2, p, q] - rot[2, 0, p, q])
            k2 = 0.5 * (rot[1, 0, p, q] - rot[0, 1, p, q])
            sin = math.sqrt(k0 * k0 + k1 * k1 + k2 * k2)
            trace = rot[0, 0, p, q] + rot[1, 1, p, q] + rot[2, 2, p, q]
            angle = math.atan2(sin, 0.5 * (trace - 1.0)) * weight[p, q]
            n = max(sin, 1e-12)
            x, y, z = k0 / n, k1 / n, k2 / n
            cc, ss = math.cos(angle), math.sin(angle)
            t = 1.0 - cc
            tx, ty, tz = t * x, t * y, t * z
            sx, sy, sz = ss * x, ss * y, ss * z
            xy, xz, yz = tx * y, tx * z, ty * z
            out[0, 0, p, q] = cc + tx * x
            out[1, 1, p, q] = cc + ty * y
            out[2, 2, p, q] = cc + tz * z
            out[0, 1, p, q] = xy - sz
            out[1, 0, p, q] = xy + sz
            out[0, 2, p, q] = xz + sy
            out[2, 0, p, q] = xz - sy
            out[1, 2, p, q] = yz - sx
            out[2, 1, p, q] = yz + sx


def _two_bone(hip, upper, lower, straight, normal, target, zone, knee, ankle, short, plane):
    """``ik.solve_two_bone_cf`` (with ``ik._soft_reach``) of (3, P, Q) points and normals and
    (P, Q) lengths, into the knee, the ankle, the shortfall and the solved plane's normal."""
    for p in range(short.shape[0]):
        for q in range(short.shape[1]):
            h0, h1, h2 = hip[0, p, q], hip[1, p, q], hip[2, p, q]
            t0, t1, t2 = target[0, p, q] - h0, target[1, p, q] - h1, target[2, p, q] - h2
            dist = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
            n = dist if dist > 1e-12 else 1.0
            d0, d1, d2 = t0 / n, t1 / n, t2 / n
            up, lo = upper[p, q], lower[p, q]
            full = up + lo
            start = min(max(straight[p, q], full * (1.0 - zone)), full)
            soft = max(full - start, 1e-9)
            beyond = max(dist - start, 0.0)
            reach = dist if dist <= start else start + soft * (1.0 - math.exp(-beyond / soft))
            reach = max(reach, abs(up - lo) + 1e-9)
            m0, m1, m2 = normal[0, p, q], normal[1, p, q], normal[2, p, q]
            p0, p1, p2 = _unit3(m1 * d2 - m2 * d1, m2 * d0 - m0 * d2, m0 * d1 - m1 * d0)
            along = (up**2 - lo**2 + reach**2) / (2 * reach)
            height = math.sqrt(max(up**2 - along**2, 0.0))
            knee[0, p, q] = h0 + along * d0 + height * p0
            knee[1, p, q] = h1 + along * d1 + height * p1
            knee[2, p, q] = h2 + along * d2 + height * p2
            ankle[0, p, q] = h0 + reach * d0
            ankle[1, p, q] = h1 + reach * d1
            ankle[2, p, q] = h2 + reach * d2
            short[p, q] = abs(dist - reach)
            plane[0, p, q] = d1 * p2 - d2 * p1
            plane[1, p, q] = d2 * p0 - d0 * p2
            plane[2, p, q] = d0 * p1 - d1 * p0


# --- calling them on component-first arrays of any broadcasting shape ------------------------


def planes(x, lead: tuple, shape: tuple) -> np.ndarray:
    """`x` broadcast to `lead` + `shape` with the trailing axes as two (P, Q), float64: a
    view where it can be (always for an array of that shape already: the outputs)."""
    x = np.asarray(x, dtype=float)
    if x.shape != lead + shape:
        missing = len(lead) + len(shape) - x.ndim  # trailing axes broadcast from the right
        if missing > 0:
            x = x.reshape(x.shape[: len(lead)] + (1,) * missing + x.shape[len(lead) :])
        x = np.broadcast_to(x, lead + shape)
    if len(shape) == 0:
        return x.reshape(lead + (1, 1))
    if len(shape) == 1:
        return x.reshape(lead + (1,) + shape)
    return x.reshape(lead + (-1, shape[-1]))


def product(kernel, a, b, transpose_a: bool) -> np.ndarray:
    shape = np.broadcast_shapes(a.shape[2:], b.shape[2:])
    out = np.empty((3, 3) + shape)
    lead = (3, 3)
    kernel(planes(a, lead, shape), planes(b, lead, shape), transpose_a, planes(out, lead, shape))
    return out


def matvec(kernel, m, v) -> np.ndarray:
    shape = np.broadcast_shapes(m.shape[2:], v.shape[1:])
    out = np.empty((3,) + shape)
    kernel(planes(m, (3, 3), shape), planes(v, (3,), shape), planes(out, (3,), shape))
    return out


def cross(kernel, a, b) -> np.ndarray:
    shape = np.broadcast_shapes(a.shape[1:], b.shape[1:])
    out = np.empty((3,) + shape)
    kernel(planes(a, (3,), shape), planes(b, (3,), shape), planes(out, (3,), shape))
    return out


def rodrigues(kernel, axis, c, s) -> np.ndarray:
    shape = np.broadcast_shapes(np.shape(axis)[1:], np.shape(c), np.shape(s))
    out = np.empty((3, 3) + shape)
    kernel(
        planes(axis, (3,), shape),
        planes(c, (), shape),
        planes(s, (), shape),
        planes(out, (3, 3), shape),
    )
    return out


def rate_limited(kernel, angle, up, down, reach: int) -> np.ndarray:
    n = angle.shape[-1]
    rows = np.ascontiguousarray(angle, dtype=float).reshape(-1, n)
    out = np.empty_like(rows)
    kernel(rows, up, down, int(reach), out)
    return out.reshape(angle.shape)


def segment_distance(kernel, d1, d2, r, a, e) -> np.ndarray:
    shape = np.broadcast_shapes(d1.shape[1:], d2.shape[1:], r.shape[1:], np.shape(a), np.shape(e))
    out = np.empty(shape)
    kernel(
        planes(d1, (3,), shape),
        planes(d2, (3,), shape),
        planes(r, (3,), shape),
        planes(a, (), shape),
        planes(e, (), shape),
        planes(out, (), shape),
    )
    return out


def aligning(kernel, from_dir, from_normal, to_dir, to_normal) -> np.ndarray:
    shape = np.broadcast_shapes(*(v.shape[1:] for v in (from_dir, from_normal, to_dir, to_normal)))
    out = np.empty((3, 3) + shape)
    args = [planes(v, (3,), shape) for v in (from_dir, from_normal, to_dir, to_normal)]
    kernel(*args, planes(out, (3, 3), shape))
    return out


def joint_changes(kernel, parent_t, thigh, shin, foot) -> tuple[np.ndarray, ...]:
    shape = np.broadcast_shapes(*(m.shape[2:] for m in (parent_t, thigh, shin, foot)))
    out = np.empty((3,) + shape[:-1] + (shape[-1] - 1,))
    args = [planes(m, (3, 3), shape) for m in (parent_t, thigh, shin, foot)]
    kernel(*args, out.reshape((3, -1, shape[-1] - 1)))
    return tuple(out[j] for j in range(3))


def roll(angle_kernel, apply_kernel, ankle, ball, hip, limit, most, rate_limit):
    """``legs._roll_over_ball_cf`` in two kernels, `rate_limit` (a function of the angles, or
    None) between them: (the turn (3, 3, ...), the new ankle (3, ...))."""
    shape = np.broadcast_shapes(ankle.shape[1:], ball.shape[1:], hip.shape[1:])
    shape = np.broadcast_shapes(shape, np.shape(limit), np.shape(most))
    ankle, ball = planes(ankle, (3,), shape), planes(ball, (3,), shape)
    angle = np.empty(shape)
    flat = planes(angle, (), shape)
    angle_kernel(
        ankle,
        ball,
        planes(hip, (3,), shape),
        planes(limit, (), shape),
        planes(most, (), shape),
        flat,
    )
    if rate_limit is not None:
        flat = planes(rate_limit(angle), (), shape)
    turn, moved = np.empty((3, 3) + shape), np.empty((3,) + shape)
    apply_kernel(ankle, ball, flat, planes(turn, (3, 3), shape), planes(moved, (3,), shape))
    return turn, moved


def pose_angles(
    kernel, hip, knee, ankle, foot, ball, theta, anchors, held, straight, steep
) -> tuple[np.ndarray, ...]:
    shape = np.broadcast_shapes(hip.shape[1:], knee.shape[1:], ankle.shape[1:], foot.shape[2:])
    out = np.empty((5,) + shape)
    kernel(
        planes(hip, (3,), shape),
        planes(knee, (3,), shape),
        planes(ankle, (3,), shape),
        planes(foot, (3, 3), shape),
        np.asarray(ball, dtype=float).reshape(3),
        np.asarray(theta, dtype=float),
        np.asarray(anchors, dtype=np.int64),
        np.asarray(held, dtype=bool),
        float(straight),
        float(steep),
        out.reshape((5, -1, shape[-1])),
    )
    return tuple(out[j] for j in range(5))


def pivot_need(kernel, turn, forward, facing, centre, low, high, held, tan_steep):
    shape = np.broadcast_shapes(turn.shape[2:], forward.shape[1:])
    out = np.empty(shape)
    frames = [np.asarray(v, dtype=float) for v in (facing, centre, low, high)]
    kernel(
        planes(turn, (3, 3), shape),
        planes(forward, (3,), shape),
        *frames,
        np.asarray(held, dtype=bool),
        float(tan_steep),
        planes(out, (), shape),
    )
    return out


def pivot_apply(kernel, plant, turn, offset, angle):
    shape = np.broadcast_shapes(plant.shape[1:], turn.shape[2:], offset.shape[1:], angle.shape)
    moved, turned = np.empty((3,) + shape), np.empty((3, 3) + shape)
    kernel(
        planes(plant, (3,), shape),
        planes(turn, (3, 3), shape),
        planes(offset, (3,), shape),
        planes(angle, (), shape),
        planes(moved, (3,), shape),
        planes(turned, (3, 3), shape),
    )
    return moved, turned


def partial_rotation(kernel, rot, weight) -> np.ndarray:
    shape = np.broadcast_shapes(rot.shape[2:], np.shape(weight))
    out = np.empty((3, 3) + shape)
    kernel(planes(rot, (3, 3), shape), planes(weight, (), shape), planes(out, (3, 3), shape))
    return out


def two_bone(kernel, hip, upper, lower, straight, normal, target, zone: float):
    lengths = (np.shape(upper), np.shape(lower), np.shape(straight))
    shape = np.broadcast_shapes(hip.shape[1:], normal.shape[1:], target.shape[1:], *lengths)
    knee, ankle, plane = (np.empty((3,) + shape) for _ in range(3))
    short = np.empty(shape)
    kernel(
        planes(hip, (3,), shape),
        planes(upper, (), shape),
        planes(lower, (), shape),
        planes(straight, (), shape),
        planes(normal, (3,), shape),
        planes(target, (3,), shape),
        float(zone),
        planes(knee, (3,), shape),
        planes(ankle, (3,), shape),
        planes(short, (), shape),
        planes(plane, (3,), shape),
    )
    return knee, ankle, short, plane
