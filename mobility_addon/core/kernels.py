"""Optional compiled kernels: the quality model's whole measure of a sample in one pass
(``quality``: the deformed path, both legs' IK, their capsules, balance and metrics, nothing
(samples, frames) between the steps, ``LANES`` samples side by side through every stage), the
leg IK alone (``leg_solve``), and the hot inner loops
the numpy route calls (``_cf``'s rotation products, rotations applied to vectors, cross
products and Rodrigues' rotations, the legs' rate limits, the capsules' segment distances),
compiled by numba when it is importable.

The numpy route stays the reference and the default. ``start(cache_dir)`` compiles the kernels
in a background thread (into `cache_dir`, so the next session loads them in a fraction of a
second); until they are ready every call takes the numpy route, so a map never waits for the
compiler. The kernels compute what the numpy route does (no fast-math); where the one pass
takes a shorter way to the same answer (a threshold compared on a squared distance or a unit
vector's dot product instead of an angle, a turn composed as a unit complex number instead of
an angle's cosine and sine, a capsule pair left out when its boxes or its segments'
separation put it too far apart to matter) the results agree to rounding and the classes and
counts are the same (tests/test_kernels.py compares them sample by sample and maps cell by
cell). Kernels are serial (no ``parallel=True``: numba's threading layers can abort Blender's
process on macOS) and release the GIL, so the quality model's threads over chunks run them side
by side.

A map started while the kernels compile may take them for its last chunks; the routes agree
to rounding. The functions below are plain Python, written for numba's compiler; without numba
they are never called. Core never imports bpy: Blender's side (``blender/compiled.py``) passes
the cache directory in.
"""

from __future__ import annotations

import hashlib
import importlib.util
import logging
import math
import os
import threading

import numpy as np

from . import vecmath
from .balance import extrapolated_centre, leg_centre

# the lanes' transcendentals (sin_cos gives (cos, sin)): within 1 ulp of libm's, and unlike a
# libm call they vectorise in a loop over lanes
from .vecmath import acos as _acos
from .vecmath import atan2 as _atan2
from .vecmath import exp as _exp
from .vecmath import sin_cos as _cos_sin

log = logging.getLogger(__name__)

_HELPERS = (  # plain functions the kernels call
    "_unit3",
    "_change",
    "_wrap",
    "_envelope",
    "_align_from",
    "_align_at",
    "_align_onto",
    "_onto",
    "_rodrigues_at",
    "_roll_axis",
    "_roll_angle_at",
    "_roll_reach",
    "_roll_turn",
    "_wrap_near",
    "_roll_apply_at",
    "_roll_by",
    "_pivot_need_at",
    "_pivot_apply_at",
    "_matrix_at",
    "_partial_at",
    "_axis_angle",
    "_part_of",
    "_two_bone_at",
    "_two_bone_parts",
    "_with_cross",
    "_pick",
    "_mm_at",
    "_mtm_at",
    "_mv_at",
    "_column9",
    "_angle_at",
    "_segment_at",
    "_segments_lanes",
    "_pair_near",
    "_pair_gap",
    "_on",
    "_put_segment",
    "_pose_at",
    "_bone_at",
    "_beyond_at",
    "_pose_checks_at",
    "leg_centre",
    "extrapolated_centre",
    "_support_lanes",
    "_leg_frames",
    "_change2",
    "_asin",
    "_angle_of2",
    "_over2",
    "_count_bits",
    "_count_bits_lanes",
    "_lane_at",
    "_cos_sin",
    "_atan2",
    "_acos",
    "_exp",
    "_envelope_lanes",
    "_roll_need_lanes",
    "_roll_lanes",
    "_put3",
    "_put4",
    "_put9",
    "_get3",
    "_get4",
    "_get9",
    "_foot_at",
    "_parts_at",
    "_solved_at",
    "_carried_at",
    "_plant_at",
    "_leg_results",
    "_copy_lanes",
    "_copy_rows",
)
_SAMPLE_HELPERS = (
    "_path_lanes",
    "_leg_lanes",
    "_plant_lanes",
    "_solve_lanes",
    "_most_lanes",
    "_axes_lanes",
    "_blend_lanes",
    "_capsules_lanes",
    "_metrics_lanes",
    "_balance_lanes",
)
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


def _sources_digest() -> str:
    """A digest of the sources the kernels are compiled from (this module and the modules
    whose functions they inline), naming the cache's directory: numba checks a cached
    kernel against its own file only, so an inlined helper changed elsewhere (vecmath) would
    otherwise load stale."""
    digest = hashlib.sha1()
    for module in (__name__, vecmath.__name__, extrapolated_centre.__module__):
        spec = importlib.util.find_spec(module)
        if spec is not None and spec.origin:
            with open(spec.origin, "rb") as source:
                digest.update(source.read())
    return digest.hexdigest()[:16]


def _compile(cache_dir: str | None) -> None:
    try:
        import numba  # pyright: ignore[reportMissingImports]
        from numba import types  # pyright: ignore[reportMissingImports]

        if cache_dir:
            cache_dir = os.path.join(cache_dir, _sources_digest())
            os.makedirs(cache_dir, exist_ok=True)
            numba.config.CACHE_DIR = str(cache_dir)  # read when a cached kernel is made
        f8 = types.float64
        b1 = types.boolean
        i8 = types.int64
        c16 = types.complex128

        def array(ndim, readonly=True, layout="A"):
            return types.Array(f8, ndim, layout, readonly=readonly)

        def c(dtype, ndim):  # C-contiguous, read only: ``quality`` passes its arrays so
            return types.Array(dtype, ndim, "C", readonly=True)

        signatures = {
            "product": (_product, (array(4), array(4), b1, array(4, False))),
            "matvec": (_matvec, (array(4), array(3), array(3, False))),
            "cross": (_cross, (array(3), array(3), array(3, False))),
            "rodrigues": (_rodrigues, (array(3), array(2), array(2), array(4, False))),
            "rate_limited": (_rate_limited, (array(2), array(1), array(1), array(2, False))),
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
            "leg_solve": (  # ``_leg_lanes``' inputs as ``quality`` passes them: compiled once
                _leg_solve,
                (c(f8, 2), c(i8, 1), c(i8, 1), c(b1, 1), b1, f8, c(f8, 1), c(c16, 2))
                + (types.Array(c16, 3, "A", readonly=True), array(2))
                + (array(3, False), array(3, False)),
            ),
            "quality": (
                _quality,
                (c(f8, 2), c(f8, 1), c(f8, 2), c(f8, 2), c(f8, 1), c(f8, 1))
                + (c(f8, 3), c(i8, 2), c(i8, 2), c(b1, 2), c(b1, 1), f8, c(f8, 1))
                + (c(c16, 3), c(f8, 3), c(i8, 3), c(f8, 2), c(f8, 1), c(i8, 2), c(f8, 2))
                + (c(f8, 2), c(i8, 1), c(b1, 1), b1, f8, c(f8, 1), b1, array(2, False, "C")),
            ),
            "joint_changes": (
                _joint_changes,
                (array(4), array(4), array(4), array(4), array(3, False)),
            ),
        }
        for name in _HELPERS:  # compiled first: the kernels call them through the globals
            globals()[name] = numba.njit(cache=bool(cache_dir), inline="always")(globals()[name])
        # called, not inlined: a sample's whole pass, or one frame's loop over the lanes
        # (inlined into ``_leg_lanes``, its loops took five minutes of a core to compile)
        for name in _SAMPLE_HELPERS:
            globals()[name] = numba.njit(cache=bool(cache_dir), nogil=True, error_model="numpy")(
                globals()[name]
            )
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


def _envelope(angle, a, rates, up, down, out, o):
    """Row `a` of `angle` (R, N) into row `o` of `out`, the rates summed from frame 0 rows `up`
    and `down` of `rates`: the envelope falling from the frames before and rising to the frames
    after, two passes. Rows by index, not views: a view made and dropped costs two atomic
    reference counts, more than a short row's passes."""
    n = angle.shape[1]
    best = angle[a, 0]
    out[o, 0] = best
    for i in range(1, n):
        best = max(angle[a, i], best - (rates[down, i] - rates[down, i - 1]))
        out[o, i] = best
    best = angle[a, n - 1]
    for i in range(n - 2, -1, -1):
        best = max(angle[a, i], best - (rates[up, i + 1] - rates[up, i]))
        if best > out[o, i]:
            out[o, i] = best


def _rate_limited(angle, up, down, out):
    """``legs._envelope`` on rows (R, N), `up` and `down` the rates summed from frame 0
    (``legs._summed_rates``; the numpy route's two running maxima, in one loop each)."""
    rates = np.empty((2, up.shape[0]))
    rates[0], rates[1] = up, down
    for r in range(angle.shape[0]):
        _envelope(angle, r, rates, 0, 1, out, r)


def _segment_at(x0, x1, x2, y0, y1, y2, r0, r1, r2, aa, ee):
    """``quality._segment_distance`` of segments p1 + s d1 and p2 + t d2 (s, t in [0, 1]):
    directions `x`, `y`, offset r = p1 - p2, squared lengths `aa`, `ee`."""
    eps = 1e-12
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
    return math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)


def _segment_distance(d1, d2, r, a, e, out):
    """``_segment_at`` of (3, P, Q) directions and offsets, squared lengths (P, Q) given."""
    for p in range(out.shape[0]):
        for q in range(out.shape[1]):
            out[p, q] = _segment_at(
                d1[0, p, q],
                d1[1, p, q],
                d1[2, p, q],
                d2[0, p, q],
                d2[1, p, q],
                d2[2, p, q],
                r[0, p, q],
                r[1, p, q],
                r[2, p, q],
                a[p, q],
                e[p, q],
            )


def _unit3(x0, x1, x2):
    n = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    n = n if n > 1e-12 else 1.0
    return x0 / n, x1 / n, x2 / n


def _align_from(f0, f1, f2, n0, n1, n2):
    """The frame ``ik.aligning_rotation_cf`` turns from, of a direction `f` and a normal `n`:
    its columns (x, z x x, z) as (x0, x1, x2, y0, y1, y2, z0, z1, z2)."""
    x0, x1, x2 = _unit3(f0, f1, f2)
    d = x0 * n0 + x1 * n1 + x2 * n2
    z0, z1, z2 = _unit3(n0 - d * x0, n1 - d * x1, n2 - d * x2)
    return (x0, x1, x2, z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0, z0, z1, z2)


def _align_at(before, t0, t1, t2, w0, w1, w2):
    """``ik.aligning_rotation_cf`` from the frame `before` (``_align_from``) onto the direction
    `t` and the unit normal `w`: the rotation row-major."""
    u0, u1, u2 = _unit3(t0, t1, t2)
    v = (w1 * u2 - w2 * u1, w2 * u0 - w0 * u2, w0 * u1 - w1 * u0)
    return _align_onto(before, (u0, u1, u2), v, (w0, w1, w2))


def _onto(u, v, w, m):
    """The frame of columns `u`, `v`, `w` times `m` (row-major): ``_align_onto`` times a
    bone, with the bone already in the before frame (its transpose times the bone)."""
    return _mtm_at((u[0], u[1], u[2], v[0], v[1], v[2], w[0], w[1], w[2]), m)


def _align_onto(before, u, v, w):
    """The rotation (row-major) from the frame `before` (``_align_from``) onto the orthonormal
    frame of columns `u`, `v` = `w` x `u`, `w`."""
    x0, x1, x2, y0, y1, y2, z0, z1, z2 = before
    u0, u1, u2 = u
    v0, v1, v2 = v
    w0, w1, w2 = w
    # rows of the after frame (x, y, z columns) against rows of the before frame
    return (
        u0 * x0 + v0 * y0 + w0 * z0,
        u0 * x1 + v0 * y1 + w0 * z1,
        u0 * x2 + v0 * y2 + w0 * z2,
        u1 * x0 + v1 * y0 + w1 * z0,
        u1 * x1 + v1 * y1 + w1 * z1,
        u1 * x2 + v1 * y2 + w1 * z2,
        u2 * x0 + v2 * y0 + w2 * z0,
        u2 * x1 + v2 * y1 + w2 * z1,
        u2 * x2 + v2 * y2 + w2 * z2,
    )


def _aligning(from_dir, from_normal, to_dir, to_normal, out):
    """``ik.aligning_rotation_cf`` of (3, P, Q) directions and normals into (3, 3, P, Q)."""
    for p in range(out.shape[2]):
        for q in range(out.shape[3]):
            before = _align_from(
                from_dir[0, p, q],
                from_dir[1, p, q],
                from_dir[2, p, q],
                from_normal[0, p, q],
                from_normal[1, p, q],
                from_normal[2, p, q],
            )
            m = _align_at(
                before,
                to_dir[0, p, q],
                to_dir[1, p, q],
                to_dir[2, p, q],
                to_normal[0, p, q],
                to_normal[1, p, q],
                to_normal[2, p, q],
            )
            for j in range(9):
                out[j // 3, j % 3, p, q] = m[j]


def _change(m, prev):
    """The angle between rotations `m` and `prev` (row-major), as ``sampling._change_angles``."""
    total = 0.0
    for j in range(9):
        d = m[j] - prev[j]
        total += d * d
    return 2.0 * math.asin(min(math.sqrt(total) / (2.0 * math.sqrt(2.0)), 1.0))


def _joint_changes(parent_t, thigh, shin, foot, out):
    """Per frame step the turn (3, P, Q - 1) of the hip (the thigh in its parent, `parent_t`
    transposed), knee (the shin in the thigh) and ankle (the foot in the shin), of world
    rotations (3, 3, P, Q)."""
    for p in range(thigh.shape[2]):
        th, sh = _matrix_at(thigh, p, 0), _matrix_at(shin, p, 0)
        hip = _mm_at(_matrix_at(parent_t, p, 0), th)
        knee, ankle = _mtm_at(th, sh), _mtm_at(sh, _matrix_at(foot, p, 0))
        for q in range(1, thigh.shape[3]):
            th, sh = _matrix_at(thigh, p, q), _matrix_at(shin, p, q)
            now = _mm_at(_matrix_at(parent_t, p, q), th)
            out[0, p, q - 1], hip = _change(now, hip), now
            now = _mtm_at(th, sh)
            out[1, p, q - 1], knee = _change(now, knee), now
            now = _mtm_at(sh, _matrix_at(foot, p, q))
            out[2, p, q - 1], ankle = _change(now, ankle), now


def _wrap(a):
    """Into [-pi, pi) as numpy's remainder does it, without it when already there."""
    w = a + math.pi
    if 0.0 <= w < 2 * math.pi:  # fmod leaves it as it is
        return w - math.pi
    return w % (2 * math.pi) - math.pi


def _roll_axis(b0, b1, b2, scale):
    """The heel roll's axis (horizontal, across the foot) of the ball `b` from the ankle, and
    the ankle from the ball r = -b turned a quarter about it: (axis, quarter). `scale` the
    axis's 1 / |b's horizontal part|; 0 for the one of its components."""
    r0, r1, r2 = -b0, -b1, -b2
    if scale == 0.0:
        a0, a1, a2 = _unit3(r1 * 1.0 - r2 * 0.0, r2 * 0.0 - r0 * 1.0, r0 * 0.0 - r1 * 0.0)
    else:  # r x Z scaled, the ball's horizontal length known
        a0, a1, a2 = r1 * scale, -r0 * scale, 0.0
    return (a0, a1, a2), (a1 * r2 - a2 * r1, a2 * r0 - a0 * r2, a0 * r1 - a1 * r0)


def _roll_angle_at(x0, x1, x2, b0, b1, b2, h0, h1, h2, limit, most, scale=0.0):
    """``legs._roll_over_ball_cf``'s turn before its rate limit: the planted ankle `x`, the
    ball `b` from it, the hip `h`, the hip's reach `limit` and the most (0 within reach: the
    turn's transcendentals only where it is out); `scale` as ``_roll_axis`` takes it."""
    beyond, sin_part, cos_part, wanted = _roll_reach(
        x0, x1, x2, b0, b1, b2, h0, h1, h2, limit, scale
    )
    if not beyond:
        return 0.0
    return _roll_turn(_atan2(sin_part, cos_part), _acos(wanted), most)


def _roll_reach(x0, x1, x2, b0, b1, b2, h0, h1, h2, limit, scale):
    """``_roll_angle_at`` up to its transcendentals: (whether the hip is out of reach, the
    arc tangent's sine and cosine parts, the arc cosine's argument)."""
    limit2 = limit**2
    d0, d1, d2 = x0 - h0, x1 - h1, x2 - h2
    r0, r1, r2 = -b0, -b1, -b2
    _, (c0, c1, c2) = _roll_axis(b0, b1, b2, scale)
    e0, e1, e2 = x0 + b0 - h0, x1 + b1 - h1, x2 + b2 - h2
    cos_part = 2 * (e0 * r0 + e1 * r1 + e2 * r2)
    sin_part = 2 * (e0 * c0 + e1 * c1 + e2 * c2)
    amplitude = max(math.sqrt(cos_part * cos_part + sin_part * sin_part), 1e-12)
    wanted = (limit2 - (e0 * e0 + e1 * e1 + e2 * e2) - (r0 * r0 + r1 * r1 + r2 * r2)) / amplitude
    beyond = d0 * d0 + d1 * d1 + d2 * d2 > limit2
    return beyond, sin_part, cos_part, min(max(wanted, -1.0), 1.0)


def _roll_turn(phase, spread, most):
    """The rest of ``_roll_angle_at``: of the arc tangent `phase` and arc cosine `spread`."""
    first, second = _wrap_near(phase + spread), _wrap_near(phase - spread)
    angle = second if abs(second) < abs(first) else first
    return min(max(angle, -most), most)


def _wrap_near(a):
    """``_wrap`` of an angle in [-2 pi, 2 pi], the same numbers without numpy's remainder (a
    call, which a loop over lanes would not vectorise past): a turn added or taken away."""
    w = a + math.pi
    w = w + 2 * math.pi if w < 0.0 else (w - 2 * math.pi if w >= 2 * math.pi else w)
    return w - math.pi


def _roll_apply_at(x0, x1, x2, b0, b1, b2, angle):
    """The roll (row-major) by `angle` within the heel straight over the ball, and the ankle it
    moves to: the rest of ``legs._roll_over_ball_cf``."""
    (a0, a1, a2), _ = _roll_axis(b0, b1, b2, 0.0)
    upright = max(math.pi / 2 - _atan2(-b2, math.sqrt(b0 * b0 + b1 * b1)), 0.0)
    cc, ss, moved = _roll_by(x0, x1, x2, b0, b1, b2, angle, upright, 0.0)
    return _rodrigues_at(a0, a1, a2, cc, ss), moved


def _roll_by(x0, x1, x2, b0, b1, b2, angle, upright, scale):
    """``_roll_apply_at``'s cosine and sine of the roll within `upright` (the heel straight
    over the ball) and the ankle it moves to (`scale` as ``_roll_axis`` takes it). Branch
    free: the cosine and sine made, then (1, 0) chosen where there is no roll."""
    r0, r1, r2 = -b0, -b1, -b2
    cc, ss = _cos_sin(min(max(angle, -upright), upright))
    cc, ss = (cc, ss) if angle != 0.0 else (1.0, 0.0)
    _, (c0, c1, c2) = _roll_axis(b0, b1, b2, scale)
    moved = (x0 + b0 + cc * r0 + ss * c0, x1 + b1 + cc * r1 + ss * c1, x2 + b2 + cc * r2 + ss * c2)
    return cc, ss, moved


def _rodrigues_at(x, y, z, cc, ss):
    """``_cf.rodrigues`` of one unit axis, cosine and sine: the rotation row-major."""
    t = 1.0 - cc
    tx, ty, tz = t * x, t * y, t * z
    sx, sy, sz = ss * x, ss * y, ss * z
    xy, xz, yz = tx * y, tx * z, ty * z
    return (
        cc + tx * x,
        xy - sz,
        xz + sy,
        xy + sz,
        cc + ty * y,
        yz - sx,
        xz - sy,
        yz + sx,
        cc + tz * z,
    )


def _roll_angle(ankle, ball, hip, limit, most, out):
    """``_roll_angle_at`` of (3, P, Q) points and (P, Q) limits."""
    for p in range(out.shape[0]):
        for q in range(out.shape[1]):
            out[p, q] = _roll_angle_at(
                ankle[0, p, q],
                ankle[1, p, q],
                ankle[2, p, q],
                ball[0, p, q],
                ball[1, p, q],
                ball[2, p, q],
                hip[0, p, q],
                hip[1, p, q],
                hip[2, p, q],
                limit[p, q],
                most[p, q],
            )


def _roll_apply(ankle, ball, angle, turn, moved):
    """``_roll_apply_at`` into the turns (3, 3, P, Q) and ankles (3, P, Q)."""
    for p in range(angle.shape[0]):
        for q in range(angle.shape[1]):
            m, x = _roll_apply_at(
                ankle[0, p, q],
                ankle[1, p, q],
                ankle[2, p, q],
                ball[0, p, q],
                ball[1, p, q],
                ball[2, p, q],
                angle[p, q],
            )
            for j in range(9):
                turn[j // 3, j % 3, p, q] = m[j]
            for j in range(3):
                moved[j, p, q] = x[j]


def _pose_at(h0, h1, h2, k0, k1, k2, x0, x1, x2, foot, ball, theta, straight, steep):
    """``sampling.QualityModel._pose_angles`` of one frame's hip `h`, knee `k`, ankle `x` and
    foot rotation (row-major), `ball` (3,) the ball in the foot's frame, `theta` the ground
    yaw: (the knee-from-foot angle, heel lift, knee bend, pelvis heading against the foot)."""
    a0, a1, a2 = x0 - h0, x1 - h1, x2 - h2
    n = math.sqrt(max(a0 * a0 + a1 * a1 + a2 * a2, 1e-18))
    a0, a1, a2 = a0 / n, a1 / n, a2 / n
    t0, t1, t2 = k0 - h0, k1 - h1, k2 - h2
    d = t0 * a0 + t1 * a1 + t2 * a2
    b0, b1 = t0 - d * a0, t1 - d * a1
    f0 = foot[0] * ball[0] + foot[1] * ball[1] + foot[2] * ball[2]
    f1 = foot[3] * ball[0] + foot[4] * ball[1] + foot[5] * ball[2]
    f2 = foot[6] * ball[0] + foot[7] * ball[1] + foot[8] * ball[2]
    if abs(f2) > steep * math.sqrt(f0 * f0 + f1 * f1 + f2 * f2):
        foot_yaw = math.nan
    else:
        foot_yaw = math.atan2(f1, f0)
    if math.hypot(b0, b1) < straight:
        knee = math.nan
    else:
        knee = _wrap(math.atan2(b1, b0) - foot_yaw)
    lift = math.atan2(-f2, math.hypot(f0, f1))
    s0, s1, s2 = x0 - k0, x1 - k1, x2 - k2
    cos = (t0 * s0 + t1 * s1 + t2 * s2) / math.sqrt(
        max((t0 * t0 + t1 * t1 + t2 * t2) * (s0 * s0 + s1 * s1 + s2 * s2), 1e-18)
    )
    return knee, lift, math.acos(min(max(cos, -1.0), 1.0)), _wrap(theta - foot_yaw)


def _pose_checks_at(
    h0, h1, h2, k0, k1, k2, x0, x1, x2, foot, ball, ct, st, straight, steep, par, k
):
    """``_pose_at``'s angles judged against leg k's numbers of `par` (2, ``M_PARAMS``) without
    them (``M_KNEE_U``, ``M_LIFT_SIN``, ...): as dot products of unit directions against the
    cosines of the allowed half widths. `ct`, `st` the ground yaw's cosine and sine. Returns
    (knee away from its foot, heel lifted too high, knee bent too far, the pelvis heading
    against the foot as a unit (x, y) and whether it has one (not a foot on its toes))."""
    a0, a1, a2 = x0 - h0, x1 - h1, x2 - h2
    n = math.sqrt(max(a0 * a0 + a1 * a1 + a2 * a2, 1e-18))
    a0, a1, a2 = a0 / n, a1 / n, a2 / n
    t0, t1, t2 = k0 - h0, k1 - h1, k2 - h2
    d = t0 * a0 + t1 * a1 + t2 * a2
    b0, b1 = t0 - d * a0, t1 - d * a1
    f0 = foot[0] * ball[0] + foot[1] * ball[1] + foot[2] * ball[2]
    f1 = foot[3] * ball[0] + foot[4] * ball[1] + foot[5] * ball[2]
    f2 = foot[6] * ball[0] + foot[7] * ball[1] + foot[8] * ball[2]
    s0, s1, s2 = x0 - k0, x1 - k1, x2 - k2
    cos = (t0 * s0 + t1 * s1 + t2 * s2) / math.sqrt(
        max((t0 * t0 + t1 * t1 + t2 * t2) * (s0 * s0 + s1 * s1 + s2 * s2), 1e-18)
    )
    crouch = min(max(cos, -1.0), 1.0) < par[k, M_BEND_COS]
    size = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    if not size > 1e-15:  # no ball: the angles' own rules (atan2(0, 0) = 0)
        knee, lift, _, over = _pose_at(
            h0, h1, h2, k0, k1, k2, x0, x1, x2, foot, ball, math.atan2(st, ct), straight, steep
        )
        knee_bad = _beyond_at(knee, par[k, M_KNEE], par[k, M_KNEE + 1])
        return knee_bad, lift > par[k, M_HEEL], crouch, math.cos(over), math.sin(over), True
    heel = -f2 > par[k, M_LIFT_SIN] * size
    if abs(f2) > steep * size:  # on its toes: no heading, no knee direction
        return False, heel, crouch, 0.0, 0.0, False
    flat = math.sqrt(f0 * f0 + f1 * f1)
    u0, u1 = f0 / flat, f1 / flat
    knee_bad = False
    if not b0 * b0 + b1 * b1 < straight * straight:  # the knee's direction against the foot's
        z0, z1 = b0 * u0 + b1 * u1, b1 * u0 - b0 * u1
        along = z0 * par[k, M_KNEE_U] + z1 * par[k, M_KNEE_U + 1]
        knee_bad = along < par[k, M_KNEE_U + 2] * math.sqrt(z0 * z0 + z1 * z1)
    return knee_bad, heel, crouch, ct * u0 + st * u1, st * u0 - ct * u1, True


def _pose_angles(hip, knee, ankle, foot, ball, theta, anchors, held, straight, steep, out):
    """``_pose_at`` of the joints (3, P, Q) and foot rotations (3, 3, P, Q): out (5, P, Q) the
    knee-from-foot angle, heel lift, pelvis turn over the plant, knee bend, pelvis heading
    against the foot; `theta` (Q,) the ground yaw, `anchors` (Q,) the plants, `held` (Q,)
    frames held on one."""
    for p in range(out.shape[1]):
        for q in range(out.shape[2]):
            angles = _pose_at(
                hip[0, p, q],
                hip[1, p, q],
                hip[2, p, q],
                knee[0, p, q],
                knee[1, p, q],
                knee[2, p, q],
                ankle[0, p, q],
                ankle[1, p, q],
                ankle[2, p, q],
                _matrix_at(foot, p, q),
                ball,
                theta[q],
                straight,
                steep,
            )
            out[0, p, q], out[1, p, q], out[3, p, q], out[4, p, q] = angles
        for q in range(out.shape[2]):
            out[2, p, q] = _wrap(out[4, p, q] - out[4, p, anchors[q]]) if held[q] else 0.0


def _pivot_need_at(m, v0, v1, v2, facing, centre, low, high, held, tan_steep):
    """``legs._pivot_on_ball_cf``'s swivel needed: the carried `forward` turned by the plant's
    turn `m` (row-major) brought back within `centre` + [`low`, `high`] against the pelvis
    `facing`, on a `held` frame."""
    if not held:
        return 0.0
    f0 = m[0] * v0 + m[1] * v1 + m[2] * v2
    f1 = m[3] * v0 + m[4] * v1 + m[5] * v2
    f2 = m[6] * v0 + m[7] * v1 + m[8] * v2
    off = _wrap(math.atan2(f1, f0) - facing - centre)
    if abs(f2) <= tan_steep * math.sqrt(f0 * f0 + f1 * f1):
        return min(max(off, low), high) - off
    return 0.0


def _pivot_apply_at(x0, x1, x2, m, o0, o1, o2, angle):
    """The plant `x` and its turn `m` (row-major) swivelled by `angle` about the vertical
    through the ball, `o` from the ankle in the carried foot: (moved, turned)."""
    c, s = (math.cos(angle), math.sin(angle)) if angle != 0.0 else (1.0, 0.0)
    e0 = x0 + (m[0] * o0 + m[1] * o1 + m[2] * o2)
    e1 = x1 + (m[3] * o0 + m[4] * o1 + m[5] * o2)
    e2 = x2 + (m[6] * o0 + m[7] * o1 + m[8] * o2)
    d0, d1, d2 = x0 - e0, x1 - e1, x2 - e2
    moved = (
        e0 + (c * d0 + -s * d1 + 0.0 * d2),
        e1 + (s * d0 + c * d1 + 0.0 * d2),
        e2 + (0.0 * d0 + 0.0 * d1 + 1.0 * d2),
    )
    turned = (
        c * m[0] + -s * m[3] + 0.0 * m[6],
        c * m[1] + -s * m[4] + 0.0 * m[7],
        c * m[2] + -s * m[5] + 0.0 * m[8],
        s * m[0] + c * m[3] + 0.0 * m[6],
        s * m[1] + c * m[4] + 0.0 * m[7],
        s * m[2] + c * m[5] + 0.0 * m[8],
        0.0 * m[0] + 0.0 * m[3] + 1.0 * m[6],
        0.0 * m[1] + 0.0 * m[4] + 1.0 * m[7],
        0.0 * m[2] + 0.0 * m[5] + 1.0 * m[8],
    )
    return moved, turned


def _matrix_at(m, p, q):
    """The rotation (3, 3, P, Q) at (p, q), row-major."""
    return (
        m[0, 0, p, q],
        m[0, 1, p, q],
        m[0, 2, p, q],
        m[1, 0, p, q],
        m[1, 1, p, q],
        m[1, 2, p, q],
        m[2, 0, p, q],
        m[2, 1, p, q],
        m[2, 2, p, q],
    )


def _pivot_need(turn, forward, facing, centre, low, high, held, tan_steep, out):
    """``_pivot_need_at`` of turns (3, 3, P, Q) and forwards (3, P, Q), the rest (Q,)."""
    for p in range(out.shape[0]):
        for q in range(out.shape[1]):
            out[p, q] = _pivot_need_at(
                _matrix_at(turn, p, q),
                forward[0, p, q],
                forward[1, p, q],
                forward[2, p, q],
                facing[q],
                centre[q],
                low[q],
                high[q],
                held[q],
                tan_steep,
            )


def _pivot_apply(plant, turn, offset, angle, moved, turned):
    """``_pivot_apply_at`` of plants (3, P, Q), turns (3, 3, P, Q), offsets and angles."""
    for p in range(angle.shape[0]):
        for q in range(angle.shape[1]):
            x, m = _pivot_apply_at(
                plant[0, p, q],
                plant[1, p, q],
                plant[2, p, q],
                _matrix_at(turn, p, q),
                offset[0, p, q],
                offset[1, p, q],
                offset[2, p, q],
                angle[p, q],
            )
            for j in range(3):
                moved[j, p, q] = x[j]
            for j in range(9):
                turned[j // 3, j % 3, p, q] = m[j]


def _partial_at(m, weight):
    """``_cf.partial_rotation_cf`` of one rotation (row-major) taken `weight` of the way."""
    return _part_of(_axis_angle(m), weight)


def _axis_angle(m):
    """The unit axis and angle (x, y, z, angle) of a rotation row-major, as
    ``_cf.partial_rotation_cf`` takes them."""
    k0 = 0.5 * (m[7] - m[5])
    k1 = 0.5 * (m[2] - m[6])
    k2 = 0.5 * (m[3] - m[1])
    sin = math.sqrt(k0 * k0 + k1 * k1 + k2 * k2)
    trace = m[0] + m[4] + m[8]
    n = max(sin, 1e-12)
    return k0 / n, k1 / n, k2 / n, _atan2(sin, 0.5 * (trace - 1.0))


def _part_of(axis_angle, weight):
    """The rotation (row-major) `weight` of the way of ``_axis_angle``'s."""
    x, y, z, angle = axis_angle
    c, s = _cos_sin(angle * weight)
    return _rodrigues_at(x, y, z, c, s)


def _partial_rotation(rot, weight, out):
    """``_partial_at`` of rotations (3, 3, P, Q) and weights (P, Q)."""
    for p in range(out.shape[2]):
        for q in range(out.shape[3]):
            m = _partial_at(_matrix_at(rot, p, q), weight[p, q])
            for j in range(9):
                out[j // 3, j % 3, p, q] = m[j]


def _two_bone_at(h0, h1, h2, up, lo, straight, m0, m1, m2, g0, g1, g2, zone):
    """``ik.solve_two_bone_cf`` (with ``ik._soft_reach``) of the hip `h`, the lengths, the
    leg plane's normal `m` and the target `g`: (knee, ankle, shortfall, solved plane's normal)."""
    knee, ankle, short, plane, _, _ = _two_bone_parts(
        h0, h1, h2, up, lo, straight, m0, m1, m2, g0, g1, g2, zone
    )
    return knee, ankle, short, plane


def _two_bone_parts(h0, h1, h2, up, lo, straight, m0, m1, m2, g0, g1, g2, zone):
    """``_two_bone_at`` and the solved thigh's and shin's directions: (knee, ankle, shortfall,
    plane's normal, (thigh, its normal's cross), (shin, its cross)), unit vectors made from the
    solve's own orthonormal pair (the direction to the target and the bend's), not
    normalised again; ``_unit3``'s where the pair is not one."""
    t0, t1, t2 = g0 - h0, g1 - h1, g2 - h2
    dist = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    n = dist if dist > 1e-12 else 1.0
    d0, d1, d2 = t0 / n, t1 / n, t2 / n
    full = up + lo
    start = min(max(straight, full * (1.0 - zone)), full)
    soft = max(full - start, 1e-9)
    beyond = max(dist - start, 0.0)
    grown = start + soft * (1.0 - _exp(-beyond / soft))  # made in every lane, then chosen
    reach = dist if dist <= start else grown
    reach = max(reach, abs(up - lo) + 1e-9)
    p0, p1, p2 = _unit3(m1 * d2 - m2 * d1, m2 * d0 - m0 * d2, m0 * d1 - m1 * d0)
    along = (up**2 - lo**2 + reach**2) / (2 * reach)
    height = math.sqrt(max(up**2 - along**2, 0.0))
    knee = (
        h0 + along * d0 + height * p0,
        h1 + along * d1 + height * p1,
        h2 + along * d2 + height * p2,
    )
    ankle = (h0 + reach * d0, h1 + reach * d1, h2 + reach * d2)
    plane = (d1 * p2 - d2 * p1, d2 * p0 - d0 * p2, d0 * p1 - d1 * p0)
    short = abs(dist - reach)
    # both ways made, then one chosen (no branch: a loop over lanes vectorises through it)
    pair = dist > 1e-12 and p0 * p0 + p1 * p1 + p2 * p2 > 0.5 and up > 1e-12 and lo > 1e-12
    thigh_u, thigh_w = _with_cross(_unit3(knee[0] - h0, knee[1] - h1, knee[2] - h2), plane)
    shin_u, shin_w = _with_cross(
        _unit3(ankle[0] - knee[0], ankle[1] - knee[1], ankle[2] - knee[2]), plane
    )
    # |knee - hip| = up, |ankle - knee| = lo; plane x d = p, plane x p = -d
    a, b = along / up, height / up
    thigh_u = _pick(pair, (a * d0 + b * p0, a * d1 + b * p1, a * d2 + b * p2), thigh_u)
    thigh_w = _pick(pair, (a * p0 - b * d0, a * p1 - b * d1, a * p2 - b * d2), thigh_w)
    a, b = (reach - along) / lo, height / lo
    shin_u = _pick(pair, (a * d0 - b * p0, a * d1 - b * p1, a * d2 - b * p2), shin_u)
    shin_w = _pick(pair, (a * p0 + b * d0, a * p1 + b * d1, a * p2 + b * d2), shin_w)
    thigh, shin = (thigh_u, thigh_w), (shin_u, shin_w)
    return knee, ankle, short, plane, thigh, shin


def _pick(c, x, y):
    """The tuple `x` where `c`, else `y`: one choice of the whole tuple (LLVM makes it selects,
    not a branch; numba inlines one choice, not one per component, whose blocks it copies)."""
    return x if c else y


def _with_cross(u, w):
    """(u, w x u)."""
    return u, (w[1] * u[2] - w[2] * u[1], w[2] * u[0] - w[0] * u[2], w[0] * u[1] - w[1] * u[0])


def _two_bone(hip, upper, lower, straight, normal, target, zone, knee, ankle, short, plane):
    """``_two_bone_at`` of (3, P, Q) points and normals and (P, Q) lengths."""
    for p in range(short.shape[0]):
        for q in range(short.shape[1]):
            k, a, sh, n = _two_bone_at(
                hip[0, p, q],
                hip[1, p, q],
                hip[2, p, q],
                upper[p, q],
                lower[p, q],
                straight[p, q],
                normal[0, p, q],
                normal[1, p, q],
                normal[2, p, q],
                target[0, p, q],
                target[1, p, q],
                target[2, p, q],
                zone,
            )
            for j in range(3):
                knee[j, p, q], ankle[j, p, q], plane[j, p, q] = k[j], a[j], n[j]
            short[p, q] = sh


# --- the leg IK fused: one sample's frames at a time, nothing (samples, frames) between steps

# rows of the per-frame constants (R, N) ``leg_solve`` takes (``legs.fused_rows`` fills them)
HIP, KNEE, ANKLE, FORWARD, OFFSET, NORMAL = 0, 3, 6, 9, 12, 15  # (3,) each; OFFSET ball-ankle
UPPER, LOWER, STRAIGHT, LIMIT, MOST, WEIGHT = 18, 19, 20, 21, 22, 23
FACING, CENTRE, LOW, HIGH, RAMP, ROOM = 24, 25, 26, 27, 28, 29  # the pivot's; the release's room
ROLL_UP, ROLL_DOWN, PIVOT_SUM = 30, 31, 32  # rates summed from frame 0
THIGH, SHIN, FOOT = 33, 42, 51  # the carried bones' rotations, row-major (9,) each
PLANT_Z = 60  # the plant's height
SOLVED = 61  # 1 where the frame's own solve is read, 0 where it is skipped (``_leg_lanes``)
# the carried foot's forward heading and whether it has one (not steeper than ``STEEP``), the
# heel roll's most (the heel straight over the ball): kept by the plants' turns about Z
FORWARD_YAW, FORWARD_FLAT, UPRIGHT = 62, 63, 64
ROWS = 65
# rows of ``_leg_frames``' after the thigh's and shin's frames (9,) each: the heel roll's axis
# scale, and the carried thigh and shin in their frames (row-major (9,) each)
F_SCALE, F_THIGH, F_SHIN, F_ROWS = 18, 19, 28, 37


def _mm_at(a, b):
    """a b of rotations row-major, in ``_product``'s order."""
    return (
        a[0] * b[0] + a[1] * b[3] + a[2] * b[6],
        a[0] * b[1] + a[1] * b[4] + a[2] * b[7],
        a[0] * b[2] + a[1] * b[5] + a[2] * b[8],
        a[3] * b[0] + a[4] * b[3] + a[5] * b[6],
        a[3] * b[1] + a[4] * b[4] + a[5] * b[7],
        a[3] * b[2] + a[4] * b[5] + a[5] * b[8],
        a[6] * b[0] + a[7] * b[3] + a[8] * b[6],
        a[6] * b[1] + a[7] * b[4] + a[8] * b[7],
        a[6] * b[2] + a[7] * b[5] + a[8] * b[8],
    )


def _mtm_at(a, b):
    """a^T b of rotations row-major, in ``_product``'s order."""
    return (
        a[0] * b[0] + a[3] * b[3] + a[6] * b[6],
        a[0] * b[1] + a[3] * b[4] + a[6] * b[7],
        a[0] * b[2] + a[3] * b[5] + a[6] * b[8],
        a[1] * b[0] + a[4] * b[3] + a[7] * b[6],
        a[1] * b[1] + a[4] * b[4] + a[7] * b[7],
        a[1] * b[2] + a[4] * b[5] + a[7] * b[8],
        a[2] * b[0] + a[5] * b[3] + a[8] * b[6],
        a[2] * b[1] + a[5] * b[4] + a[8] * b[7],
        a[2] * b[2] + a[5] * b[5] + a[8] * b[8],
    )


def _mv_at(m, v0, v1, v2):
    """m v, in ``_matvec``'s order."""
    return (
        m[0] * v0 + m[1] * v1 + (m[2] * v2),
        m[3] * v0 + m[4] * v1 + (m[5] * v2),
        m[6] * v0 + m[7] * v1 + (m[8] * v2),
    )


def _column9(a, row, i):
    """Nine rows from `row` of (R, N) at frame i, a rotation row-major."""
    return (
        a[row, i],
        a[row + 1, i],
        a[row + 2, i],
        a[row + 3, i],
        a[row + 4, i],
        a[row + 5, i],
        a[row + 6, i],
        a[row + 7, i],
        a[row + 8, i],
    )


def _leg_frames(rows, frames):
    """The carried thigh's and shin's frames the solve turns from (``_align_from``) and the
    heel roll's axis scale (``_roll_axis``), (``F_ROWS``, N) into `frames`: constant over
    samples (the plants turn the ball about Z), made once a call."""
    for i in range(rows.shape[1]):
        o0, o1 = rows[OFFSET, i], rows[OFFSET + 1, i]
        flat = math.sqrt(o0 * o0 + o1 * o1)
        frames[F_SCALE, i] = 1.0 / flat if flat > 1e-12 else 0.0
        h0, h1, h2 = rows[HIP, i], rows[HIP + 1, i], rows[HIP + 2, i]
        k0, k1, k2 = rows[KNEE, i], rows[KNEE + 1, i], rows[KNEE + 2, i]
        a0, a1, a2 = rows[ANKLE, i], rows[ANKLE + 1, i], rows[ANKLE + 2, i]
        m0, m1, m2 = rows[NORMAL, i], rows[NORMAL + 1, i], rows[NORMAL + 2, i]
        thigh = _align_from(k0 - h0, k1 - h1, k2 - h2, m0, m1, m2)
        shin = _align_from(a0 - k0, a1 - k1, a2 - k2, m0, m1, m2)
        for j in range(9):
            frames[j, i], frames[9 + j, i] = thigh[j], shin[j]
        for at, frame, bone in ((F_THIGH, thigh, THIGH), (F_SHIN, shin, SHIN)):
            for a in range(3):  # the frame's columns against the carried bone's
                for c in range(3):
                    frames[at + 3 * a + c, i] = (
                        frame[3 * a] * rows[bone + c, i]
                        + frame[3 * a + 1] * rows[bone + 3 + c, i]
                        + frame[3 * a + 2] * rows[bone + 6 + c, i]
                    )


def _leg_solve(rows, hold, anchors, pivot_held, pivot, zone, rates, ground, path, yaw, out, turns):
    """``legs.solve_joints_cf`` of one leg in the quality model's body frame (the carried leg
    the original, constants per frame in `rows` (``ROWS``, N)), ``LANES`` samples at a time
    (``_leg_lanes``), with the plants of ``sampling.QualityModel.solve``: of the captured
    ground point, ground turn and the foot's floor position in its plant's ground frame,
    `ground` (3, N) complex, and the deformed ground point and turn `path` (2, S, N) complex
    and the body frame's yaw (S, N); `hold` (N,) the release holds, `anchors` (N,) the plants,
    `pivot_held` (N,) the pivot's held frames (``FootTiming``), `rates` (3,) the joint rates.
    Writes `out` (10, S, N): the knee, ankle, target and the shortfall counted with the
    weight; `turns` (27, S, N): the solved thigh, shin and foot rotations (the solve's turns
    applied to the carried bones), row-major."""
    count, n = yaw.shape
    frames = np.empty((F_ROWS, n))
    _leg_frames(rows, frames)
    work = np.empty(W_ROWS * n * LANES)
    keep = np.empty(K_ROWS * LANES)
    lanes = np.empty((P_ROWS, n, LANES))
    solved = np.empty((n, 10, LANES))
    bones = np.empty((n, 27, LANES))
    for first in range(0, count, LANES):
        for v in range(LANES):  # the last group padded with its last sample
            s = min(first + v, count - 1)
            for i in range(n):
                spin = path[1, s, i] * ground[1, i].conjugate()
                lanes[P_X, i, v], lanes[P_Y, i, v] = path[0, s, i].real, path[0, s, i].imag
                lanes[P_C, i, v], lanes[P_S, i, v] = spin.real, spin.imag
                lanes[P_YAW, i, v] = yaw[s, i]
        _leg_lanes(
            rows, hold, anchors, pivot_held, pivot, zone, rates, ground, lanes, frames, work,
            keep, solved, bones,
        )  # fmt: skip
        for v in range(min(LANES, count - first)):
            for j in range(10):
                for i in range(n):
                    out[j, first + v, i] = solved[i, j, v]
            for j in range(27):
                for i in range(n):
                    turns[j, first + v, i] = bones[i, j, v]


# the samples ``_quality`` measures side by side (a constant: LLVM then sees a lanes' flat
# scratch's rows apart, ``_lane_at``), and the rows of their paths (P_ROWS, N, LANES): the
# deformed ground point, the body frame's turn e^(i yaw) and its yaw
LANES = 16
_LANES = np.uint64(LANES)  # a lane loop's count and a row's length, unsigned: indices then
# never wrap around (a signed term would, a select LLVM cannot vectorise through)
_ONE, _EIGHT = np.uint64(1), np.uint64(8)  # (``_copy_lanes`` copies eight lanes at a time)
assert LANES % 8 == 0
P_X, P_Y, P_C, P_S, P_YAW, P_ROWS = 0, 1, 2, 3, 4, 5
# rows of ``_leg_lanes``' scratch, flat and frame-major: frame i's row r at
# ``_lane_at(i W_ROWS + r, v)``, so a frame's rows are constants apart (LLVM then sees that a
# lane loop's loads and stores do not overlap). W_TURN the plant's turn about Z (cos, sin),
# W_PATH the frame's P_ROWS of the paths, W_PLANT its plant's (copied: the loops that read
# them then read one frame's rows), W_REACH the roll's reach (``_roll_reach``'s four)
W_NEED, W_SIDE, W_LIMITED, W_ANGLE, W_TURN, W_POINT, W_BALL = 0, 1, 3, 5, 6, 8, 11
W_BONES, W_PATH, W_PLANT, W_REACH, W_ROWS = 14, 41, 46, 51, 55
# and of its per-sample state (K_ROWS LANES,) flat: an envelope's running best, a release's
# limit, the release whose bones' axes (``_axis_angle`` of the shin in the thigh, thigh, foot)
# are kept, the roll's cosine and sine, the blend's weight, the frame's results (``out``'s 10
# rows, ``turns``' 27) before they are copied out, and a solve's parts (``_two_bone_parts``'
# plane's normal, the thigh's and shin's directions with their crosses, and the foot's turn)
K_BEST, K_MOST, K_AXES, K_CC, K_SS, K_W, K_OUT, K_TURNS = 0, 1, 2, 14, 15, 16, 17, 27
K_PLANE, K_ALONG, K_FOOT, K_ROWS = 54, 57, 69, 78


def _envelope_lanes(work, a, rates, up, down, o, keep):
    """``_envelope`` of row `a` of ``_leg_lanes``' `work` into its row `o`, lane by lane (the
    rates (R, N) the frames'); `keep` its per-sample state."""
    n = rates.shape[1]
    best = _lane_at(K_BEST, 0)
    for v in range(_LANES):
        work[_lane_at(o, v)] = work[_lane_at(a, v)]
    for i in range(1, n):
        step = rates[down, i] - rates[down, i - 1]
        at, prev = _lane_at(i * W_ROWS, 0), _lane_at((i - 1) * W_ROWS, 0)
        for v in range(_LANES):
            work[at + _lane_at(o, v)] = max(
                work[at + _lane_at(a, v)], work[prev + _lane_at(o, v)] - step
            )
    last = _lane_at((n - 1) * W_ROWS, 0)
    for v in range(_LANES):
        keep[best + v] = work[last + _lane_at(a, v)]
    for i in range(n - 2, -1, -1):
        step = rates[up, i + 1] - rates[up, i]
        at = _lane_at(i * W_ROWS, 0)
        for v in range(_LANES):
            best_v = max(work[at + _lane_at(a, v)], keep[best + v] - step)
            keep[best + v] = best_v
            was = work[at + _lane_at(o, v)]
            work[at + _lane_at(o, v)] = best_v if best_v > was else was


def _get3(a, at, step):
    """Three rows of flat `a` from index `at`, `step` apart."""
    return a[at], a[_on(at, 1, step)], a[_on(at, 2, step)]


def _put3(a, at, step, x):
    """`x` (3,) into rows of flat `a` from index `at`, `step` apart (stores one by one: a loop
    over a tuple would keep the lanes' loop from vectorising)."""
    a[at], a[_on(at, 1, step)], a[_on(at, 2, step)] = x[0], x[1], x[2]


def _get4(a, at, step):
    """Four rows of flat `a` from index `at`, `step` apart."""
    return a[at], a[_on(at, 1, step)], a[_on(at, 2, step)], a[_on(at, 3, step)]


def _put4(a, at, step, x):
    """`x` (4,) into rows of flat `a` from index `at`, `step` apart."""
    a[at], a[_on(at, 1, step)], a[_on(at, 2, step)], a[_on(at, 3, step)] = x[0], x[1], x[2], x[3]


def _get9(a, at, step):
    """Nine rows of flat `a` from index `at`, `step` apart: a rotation row-major."""
    x, y, z = _get3(a, at, step), _get3(a, _on(at, 3, step), step), _get3(a, _on(at, 6, step), step)
    return x[0], x[1], x[2], y[0], y[1], y[2], z[0], z[1], z[2]


def _put9(a, at, step, m):
    """A rotation row-major into rows of flat `a` from index `at`, `step` apart."""
    _put3(a, at, step, (m[0], m[1], m[2]))
    _put3(a, _on(at, 3, step), step, (m[3], m[4], m[5]))
    _put3(a, _on(at, 6, step), step, (m[6], m[7], m[8]))


def _foot_at(b0, b1, b2, cc, ss, c, sn, scale):
    """The foot's turn: the heel roll (cosine `cc`, sine `ss` about ``_roll_axis`` of the ball
    `b`) times the plant's turn about Z (`c`, `sn`), or without a roll the turn alone."""
    (u0, u1, u2), _ = _roll_axis(b0, b1, b2, scale)
    m = _rodrigues_at(u0, u1, u2, cc, ss)
    rolled = (
        m[0] * c + m[1] * sn, m[1] * c - m[0] * sn, m[2],
        m[3] * c + m[4] * sn, m[4] * c - m[3] * sn, m[5],
        m[6] * c + m[7] * sn, m[7] * c - m[6] * sn, m[8],
    )  # fmt: skip
    return _pick(not (ss == 0.0 and cc == 1.0), rolled, (c, -sn, 0.0, sn, c, 0.0, 0.0, 0.0, 1.0))


def _leg_lanes(
    rows, hold, anchors, pivot_held, pivot, zone, rates, ground, lanes, frames, work, keep,
    out, turns,
):  # fmt: skip
    """``LANES`` samples of ``_leg_solve`` side by side into `out` (N, 10, LANES) and `turns`
    (N, 27, LANES): `lanes` (``P_ROWS``, N, LANES) their paths, `frames` (``_leg_frames``),
    `work` (``W_ROWS`` N LANES,) and `keep` (``K_ROWS`` LANES,) flat scratch. What a frame
    decides for all samples (solved or not, held, its weight, a release's bookkeeping) is
    decided outside the loops over the lanes; what a sample's values decide, inside, each lane
    as it would alone, by selects: every lane's values are made, then chosen.

    Each frame decides for itself which way its joints blend (the numpy route decides a frame
    for all samples of a chunk at once: a weight of 0 or 1 taken as a partial turn there
    differs by rounding only). The plant's turn from the carried foot is the spins' quotient
    (no angle and back); a frame whose own solve nothing reads (the carried leg at weight 0,
    or a release hold's, which takes its release's) skips the two-bone solve.

    The lane loops are innermost, read the frame's constants from locals, and load and store
    only the scratch at constant distances from a frame's (or the state's) start, with
    unsigned indices, so LLVM runs them as vectors; the paths' rows (N LANES apart, known only
    at run time) are copied in, and a frame's results out, in loops of their own."""
    n = rows.shape[1]
    path, legs, bones = lanes.reshape(-1), out.reshape(-1), turns.reshape(-1)
    step = _lane_at(n, 0)  # a row of `lanes`: N frames of LANES
    for i in range(n):  # the paths into the frame-major scratch
        w, at = _lane_at(i * W_ROWS, 0), _lane_at(i, 0)
        for j in range(P_ROWS):
            row = _lane_at(W_PATH + j, 0)
            _copy_lanes(work, w + row, path, _on(at, j, step))
    for i in range(n):
        a = anchors[i]
        w, wa = _lane_at(i * W_ROWS, 0), _lane_at(a * W_ROWS, 0)
        for j in range(P_ROWS):  # the plant's paths beside the frame's own
            to, src = _lane_at(W_PLANT + j, 0), _lane_at(W_PATH + j, 0)
            _copy_lanes(work, w + to, work, wa + src)
        for v in range(_LANES):  # the plant's turn from the carried foot, spin[a] conj(spin[i])
            c, sn = work[w + _lane_at(W_PATH + P_C, v)], -work[w + _lane_at(W_PATH + P_S, v)]
            pc, ps = work[w + _lane_at(W_PLANT + P_C, v)], work[w + _lane_at(W_PLANT + P_S, v)]
            work[w + _lane_at(W_TURN, v)] = pc * c - ps * sn
            work[w + _lane_at(W_TURN + 1, v)] = pc * sn + ps * c
            work[w + _lane_at(W_NEED, v)] = 0.0
        if pivot and pivot_held[i] and rows[FORWARD_FLAT, i] != 0.0:  # ``_pivot_need_at``
            forward, facing, centre = rows[FORWARD_YAW, i], rows[FACING, i], rows[CENTRE, i]
            low, high = rows[LOW, i], rows[HIGH, i]
            for v in range(_LANES):  # (its own loop: the wrap's remainder is a call)
                yaw_a = work[w + _lane_at(W_PLANT + P_YAW, v)]
                twist = yaw_a - work[w + _lane_at(W_PATH + P_YAW, v)]  # turns the carried forward
                off = _wrap(forward + twist - facing - centre)
                work[w + _lane_at(W_NEED, v)] = min(max(off, low), high) - off
    if pivot:  # the swivel rate-limited on each side, within the ramp since the contact
        for i in range(n):
            w = _lane_at(i * W_ROWS, 0)
            for v in range(_LANES):
                need = work[w + _lane_at(W_NEED, v)]
                work[w + _lane_at(W_SIDE, v)] = max(need, 0.0)
                work[w + _lane_at(W_SIDE + 1, v)] = max(-need, 0.0)
        for k in range(2):
            _envelope_lanes(work, W_SIDE + k, rows, PIVOT_SUM, PIVOT_SUM, W_LIMITED + k, keep)
        for i in range(n):
            w, ramp, held = _lane_at(i * W_ROWS, 0), rows[RAMP, i], pivot_held[i]
            for v in range(_LANES):
                turned = min(work[w + _lane_at(W_LIMITED, v)], ramp) - min(
                    work[w + _lane_at(W_LIMITED + 1, v)], ramp
                )
                work[w + _lane_at(W_ANGLE, v)] = turned if held else 0.0
    for i in range(n):
        a = anchors[i]
        w = _lane_at(i * W_ROWS, 0)
        g0, g1, g2 = ground[0, i], ground[1, a], ground[2, i]
        z = rows[PLANT_Z, i]
        o0, o1, o2 = rows[OFFSET, i], rows[OFFSET + 1, i], rows[OFFSET + 2, i]
        h0, h1, h2 = rows[HIP, i], rows[HIP + 1, i], rows[HIP + 2, i]
        limit, scale = rows[LIMIT, i], frames[F_SCALE, i]
        _plant_lanes(work, w, pivot, g0, g1, g2, z, o0, o1, o2, h0, h1, h2, limit, scale)
    for i in range(n):
        _roll_need_lanes(work, _lane_at(i * W_ROWS, 0), rows[MOST, i])
    for i in range(n):  # the heel roll rate-limited, each sign apart
        w = _lane_at(i * W_ROWS, 0)
        for v in range(_LANES):
            need = work[w + _lane_at(W_NEED, v)]
            work[w + _lane_at(W_SIDE, v)] = max(need, 0.0)
            work[w + _lane_at(W_SIDE + 1, v)] = max(-need, 0.0)
    for k in range(2):
        _envelope_lanes(work, W_SIDE + k, rows, ROLL_UP, ROLL_DOWN, W_LIMITED + k, keep)
    # frame by frame: the roll, the solve, the blend; a release comes before the frames that
    # hold it (``legs.release_holds``), so its bones are there when they are read. A frame's
    # results go into `keep`, then out in a loop of their own
    released = axes_of = -1
    for i in range(n):
        w = _lane_at(i * W_ROWS, 0)
        scale, upright = frames[F_SCALE, i], rows[UPRIGHT, i]
        h0, h1, h2 = rows[HIP, i], rows[HIP + 1, i], rows[HIP + 2, i]
        k0, k1, k2 = rows[KNEE, i], rows[KNEE + 1, i], rows[KNEE + 2, i]
        a0, a1, a2 = rows[ANKLE, i], rows[ANKLE + 1, i], rows[ANKLE + 2, i]
        weight, r = rows[WEIGHT, i], hold[i]
        _roll_lanes(work, keep, w, upright, scale)
        if rows[SOLVED, i] != 0.0:  # this frame's own solve is read
            # the solved leg as it is and no swing holds it: the carried bones turned straight
            # onto the solved frames (their frames' own turns not made)
            direct = weight >= 1.0 and r == i and not (i + 1 < n and hold[i + 1] == i)
            up, lo, straight = rows[UPPER, i], rows[LOWER, i], rows[STRAIGHT, i]
            m0, m1, m2 = rows[NORMAL, i], rows[NORMAL + 1, i], rows[NORMAL + 2, i]
            thigh_at, shin_at = _column9(frames, F_THIGH, i), _column9(frames, F_SHIN, i)
            thigh_from, shin_from = _column9(frames, 0, i), _column9(frames, 9, i)
            foot_at = _column9(rows, FOOT, i)
            _solve_lanes(keep, work, w, direct, h0, h1, h2, up, lo, straight, m0, m1, m2, zone,
                         weight, scale, thigh_at, shin_at, foot_at, thigh_from,
                         shin_from)  # fmt: skip
            if direct:
                _leg_results(keep, legs, bones, i)
                continue
        else:
            for v in range(_LANES):
                keep[_lane_at(K_OUT + 9, v)] = 0.0
                _put3(keep, _lane_at(K_OUT, v), _LANES, (k0, k1, k2))
                _put3(keep, _lane_at(K_OUT + 3, v), _LANES, (a0, a1, a2))
                for g in range(3):
                    _put9(work, w + _lane_at(W_BONES + 9 * g, v), _LANES, _IDENTITY)
        # the swing after a release takes the release's correction, eased out
        wr = _lane_at(r * W_ROWS, 0)  # the bones' frame: the release's, or this frame's own
        if r != i and r != released:  # the frames a swing holds share their release's limits
            released = r
            _most_lanes(work, keep, wr, rates)
        room = rows[ROOM, i]
        for v in range(_LANES):
            span = min(max(1.5 * keep[_lane_at(K_MOST, v)], 1.0), room)
            u = min(max((i - r) / span, 0.0), 1.0)
            eased = max(weight, 1.0 - u * u * (3.0 - 2.0 * u))
            keep[_lane_at(K_W, v)] = eased if r != i else weight
        # some lane part of the way (begun at lane 0, not at False: a constant would type
        # `part` as one at first, and ``_blend_lanes`` be compiled for that too)
        part = 0 < keep[_lane_at(K_W, 0)] < 1
        for v in range(1, _LANES):
            part = part or 0 < keep[_lane_at(K_W, v)] < 1
        if part and r != axes_of:  # the frames a swing holds turn their release's bones
            axes_of = r
            _axes_lanes(work, keep, wr)
        thigh_at, shin_at, foot_at = (
            _column9(rows, THIGH, i), _column9(rows, SHIN, i), _column9(rows, FOOT, i)
        )  # fmt: skip
        _blend_lanes(keep, work, wr, part, h0, h1, h2, k0, k1, k2, a0, a1, a2, thigh_at,
                     shin_at, foot_at)  # fmt: skip
        _leg_results(keep, legs, bones, i)


# a frame's loops over the lanes: the plants', the solve's, the blend's and a release's called
# by ``_leg_lanes``, the rolls' small ones inlined into it. A constant that picks a way through
# a lane is tested outside its loop (a branch inside would keep the loop scalar), and the
# bodies call small helpers only: numba inlines a helper by copying its IR, its own helpers
# inlined, block by block with all its variables (a lane's whole solve or blend as one helper
# took minutes to compile)


def _plant_lanes(work, w, pivot, g0, g1, g2, z, o0, o1, o2, h0, h1, h2, limit, scale):
    """``_plant_at`` of every lane."""
    if pivot:
        for v in range(_LANES):
            _plant_at(work, w, v, True, g0, g1, g2, z, o0, o1, o2, h0, h1, h2, limit, scale)
    else:
        for v in range(_LANES):
            _plant_at(work, w, v, False, g0, g1, g2, z, o0, o1, o2, h0, h1, h2, limit, scale)


def _roll_need_lanes(work, w, most):
    """``_roll_angle_at``'s turn of every lane, its transcendentals where some lane needs them."""
    out_of_reach = False
    for v in range(_LANES):  # (a loop of its own: a reduction keeps a loop from vectorising)
        out_of_reach = out_of_reach or work[w + _lane_at(W_REACH, v)] != 0.0
    if out_of_reach:  # made in every lane, chosen where it is out
        for v in range(_LANES):
            beyond, sin_part, cos_part, wanted = _get4(work, w + _lane_at(W_REACH, v), _LANES)
            need = _roll_turn(_atan2(sin_part, cos_part), _acos(wanted), most)
            work[w + _lane_at(W_NEED, v)] = need if beyond != 0.0 else 0.0
    else:
        for v in range(_LANES):
            work[w + _lane_at(W_NEED, v)] = 0.0


def _roll_lanes(work, keep, w, upright, scale):
    """The heel roll of every lane (its rate-limited angle) into the frame's results."""
    for v in range(_LANES):
        p0, p1, p2 = _get3(work, w + _lane_at(W_POINT, v), _LANES)
        b0, b1, b2 = _get3(work, w + _lane_at(W_BALL, v), _LANES)
        angle = work[w + _lane_at(W_LIMITED, v)] - work[w + _lane_at(W_LIMITED + 1, v)]
        cc, ss, x = _roll_by(p0, p1, p2, b0, b1, b2, angle, upright, scale)
        keep[_lane_at(K_CC, v)], keep[_lane_at(K_SS, v)] = cc, ss
        _put3(keep, _lane_at(K_OUT + 6, v), _LANES, x)


def _solve_lanes(keep, work, w, direct, h0, h1, h2, up, lo, straight, m0, m1, m2, zone,
                 weight, scale, thigh_at, shin_at, foot_at, thigh_from, shin_from):  # fmt: skip
    """Every lane's two-bone solve: its joints and shortfall into the frame's results in `keep`,
    its bones turned straight onto the carried ones there too with `direct`, else into
    ``_leg_lanes``' `work` from `w` for the blend."""
    for v in range(_LANES):  # the solve and the foot's turn, both ways
        b0, b1, b2 = _get3(work, w + _lane_at(W_BALL, v), _LANES)
        foot = _foot_at(
            b0, b1, b2, keep[_lane_at(K_CC, v)], keep[_lane_at(K_SS, v)],
            work[w + _lane_at(W_TURN, v)], work[w + _lane_at(W_TURN + 1, v)], scale,
        )  # fmt: skip
        g0, g1, g2 = _get3(keep, _lane_at(K_OUT + 6, v), _LANES)
        knee, ankle, short, plane, along_thigh, along_shin = _two_bone_parts(
            h0, h1, h2, up, lo, straight, m0, m1, m2, g0, g1, g2, zone
        )
        keep[_lane_at(K_OUT + 9, v)] = short * weight
        _put3(keep, _lane_at(K_OUT, v), _LANES, knee)
        _put3(keep, _lane_at(K_OUT + 3, v), _LANES, ankle)
        _put3(keep, _lane_at(K_PLANE, v), _LANES, plane)
        _put3(keep, _lane_at(K_ALONG, v), _LANES, along_thigh[0])
        _put3(keep, _lane_at(K_ALONG + 3, v), _LANES, along_thigh[1])
        _put3(keep, _lane_at(K_ALONG + 6, v), _LANES, along_shin[0])
        _put3(keep, _lane_at(K_ALONG + 9, v), _LANES, along_shin[1])
        _put9(keep, _lane_at(K_FOOT, v), _LANES, foot)
    if direct:
        for v in range(_LANES):
            plane, thigh, shin, foot = _parts_at(keep, v)
            _put9(keep, _lane_at(K_TURNS, v), _LANES, _onto(thigh[0], thigh[1], plane, thigh_at))
            _put9(keep, _lane_at(K_TURNS + 9, v), _LANES, _onto(shin[0], shin[1], plane, shin_at))
            _put9(keep, _lane_at(K_TURNS + 18, v), _LANES, _mm_at(foot, foot_at))
    else:  # kept for the blend, and for the frames that hold a release
        for v in range(_LANES):
            plane, thigh, shin, foot = _parts_at(keep, v)
            _put9(
                work,
                w + _lane_at(W_BONES, v),
                _LANES,
                _align_onto(thigh_from, thigh[0], thigh[1], plane),
            )
            _put9(
                work,
                w + _lane_at(W_BONES + 9, v),
                _LANES,
                _align_onto(shin_from, shin[0], shin[1], plane),
            )
            _put9(work, w + _lane_at(W_BONES + 18, v), _LANES, foot)


def _parts_at(keep, v):
    """Lane v's solve parts in `keep` (``_solve_lanes``' first loop): the plane's normal, the
    thigh's and the shin's (direction, its cross) and the foot's turn."""
    thigh = _get3(keep, _lane_at(K_ALONG, v), _LANES), _get3(keep, _lane_at(K_ALONG + 3, v), _LANES)
    shin = (
        _get3(keep, _lane_at(K_ALONG + 6, v), _LANES),
        _get3(keep, _lane_at(K_ALONG + 9, v), _LANES),
    )
    return (
        _get3(keep, _lane_at(K_PLANE, v), _LANES),
        thigh,
        shin,
        _get9(keep, _lane_at(K_FOOT, v), _LANES),
    )


def _most_lanes(work, keep, wr, rates):
    """A release's limit of every lane: the most any of its bones (at `wr`) turned, in its
    rate's frames."""
    for v in range(_LANES):
        thigh = _get9(work, wr + _lane_at(W_BONES, v), _LANES)
        shin = _get9(work, wr + _lane_at(W_BONES + 9, v), _LANES)
        foot = _get9(work, wr + _lane_at(W_BONES + 18, v), _LANES)
        keep[_lane_at(K_MOST, v)] = max(
            _angle_at(thigh) / rates[0],
            _angle_at(_mtm_at(thigh, shin)) / rates[1],
            _angle_at(_mtm_at(shin, foot)) / rates[2],
        )


def _axes_lanes(work, keep, wr):
    """The axes and angles of every lane's bones at `wr` (the shin in the thigh, the thigh, the
    foot), for the blends part of the way."""
    for v in range(_LANES):
        thigh = _get9(work, wr + _lane_at(W_BONES, v), _LANES)
        shin = _get9(work, wr + _lane_at(W_BONES + 9, v), _LANES)
        foot = _get9(work, wr + _lane_at(W_BONES + 18, v), _LANES)
        _put4(keep, _lane_at(K_AXES, v), _LANES, _axis_angle(_mtm_at(thigh, shin)))
        _put4(keep, _lane_at(K_AXES + 4, v), _LANES, _axis_angle(thigh))
        _put4(keep, _lane_at(K_AXES + 8, v), _LANES, _axis_angle(foot))


def _blend_lanes(
    keep, work, wr, part, h0, h1, h2, k0, k1, k2, a0, a1, a2, thigh_at, shin_at, foot_at
):
    """Every lane's blend into its results in `keep`: the bones of the frame at `wr` of `work`
    (the release's, or its own) taken ``K_W`` of the way where that is part of it (only looked
    at with `part`: some lane's is), none of it (the carried bones `*_at` and joints `k`, `a` as
    they are) at 0, all of it at 1 (the solve's joints)."""
    if part:
        for v in range(_LANES):  # the thigh, the shin in the thigh and the foot part of the way
            w = keep[_lane_at(K_W, v)]
            thigh, shin, foot, knee, ankle = _solved_at(keep, work, wr, v)
            some = 0 < w < 1
            thigh_w = _part_of(_get4(keep, _lane_at(K_AXES + 4, v), _LANES), w)
            shin_w = _mm_at(thigh_w, _part_of(_get4(keep, _lane_at(K_AXES, v), _LANES), w))
            foot_w = _part_of(_get4(keep, _lane_at(K_AXES + 8, v), _LANES), w)
            d = _mv_at(thigh_w, k0 - h0, k1 - h1, k2 - h2)
            knee_w = (h0 + d[0], h1 + d[1], h2 + d[2])
            d = _mv_at(shin_w, a0 - k0, a1 - k1, a2 - k2)
            ankle_w = (knee_w[0] + d[0], knee_w[1] + d[1], knee_w[2] + d[2])
            _carried_at(
                keep, v, w <= 0, (k0, k1, k2), (a0, a1, a2), thigh_at, shin_at, foot_at,
                _pick(some, knee_w, knee), _pick(some, ankle_w, ankle),
                _pick(some, thigh_w, thigh), _pick(some, shin_w, shin),
                _pick(some, foot_w, foot),
            )  # fmt: skip
    else:
        for v in range(_LANES):
            thigh, shin, foot, knee, ankle = _solved_at(keep, work, wr, v)
            _carried_at(
                keep, v, keep[_lane_at(K_W, v)] <= 0, (k0, k1, k2), (a0, a1, a2), thigh_at,
                shin_at, foot_at, knee, ankle, thigh, shin, foot,
            )  # fmt: skip


def _solved_at(keep, work, wr, v):
    """Lane v's solved bones (thigh, shin, foot) of the frame at `wr` of ``_leg_lanes``' `work`
    and its frame's joints (knee, ankle) in `keep`."""
    thigh = _get9(work, wr + _lane_at(W_BONES, v), _LANES)
    shin = _get9(work, wr + _lane_at(W_BONES + 9, v), _LANES)
    foot = _get9(work, wr + _lane_at(W_BONES + 18, v), _LANES)
    knee = _get3(keep, _lane_at(K_OUT, v), _LANES)
    ankle = _get3(keep, _lane_at(K_OUT + 3, v), _LANES)
    return thigh, shin, foot, knee, ankle


def _carried_at(keep, v, carried, knee_at, ankle_at, thigh_at, shin_at, foot_at, knee, ankle,
                thigh, shin, foot):  # fmt: skip
    """Lane v's results into `keep`: where `carried` the carried leg's joints and bones as they
    are, else the joints given and the bones turned by those given."""
    _put3(keep, _lane_at(K_OUT, v), _LANES, _pick(carried, knee_at, knee))
    _put3(keep, _lane_at(K_OUT + 3, v), _LANES, _pick(carried, ankle_at, ankle))
    _put9(keep, _lane_at(K_TURNS, v), _LANES, _pick(carried, thigh_at, _mm_at(thigh, thigh_at)))
    _put9(keep, _lane_at(K_TURNS + 9, v), _LANES, _pick(carried, shin_at, _mm_at(shin, shin_at)))
    _put9(keep, _lane_at(K_TURNS + 18, v), _LANES, _pick(carried, foot_at, _mm_at(foot, foot_at)))


def _plant_at(work, w, v, pivot, g0, g1, g2, z, o0, o1, o2, h0, h1, h2, limit, scale):
    """Lane v of a frame's plant into ``_leg_lanes``' `work` (the frame's rows from `w`): the
    planted ankle, the ball from it, the turn about Z (swivelled with `pivot`, a constant where
    it is called: each loop has one way through) and the roll's reach (``_roll_reach``)."""
    # the plant in the body frame: ground[0, i] + conj(spin[i]) (spin[a] ground[1, a]
    # ground[2, i] + xy[a] - xy[i]), complex products written out as numba's
    tc, ts = work[w + _lane_at(W_PATH + P_C, v)], -work[w + _lane_at(W_PATH + P_S, v)]
    pc, ps = work[w + _lane_at(W_PLANT + P_C, v)], work[w + _lane_at(W_PLANT + P_S, v)]
    qc, qs = pc * g1.real - ps * g1.imag, pc * g1.imag + ps * g1.real
    x0, x1 = work[w + _lane_at(W_PATH + P_X, v)], work[w + _lane_at(W_PATH + P_Y, v)]
    xa0, xa1 = work[w + _lane_at(W_PLANT + P_X, v)], work[w + _lane_at(W_PLANT + P_Y, v)]
    mc = (qc * g2.real - qs * g2.imag + xa0) - x0
    ms = (qc * g2.imag + qs * g2.real + xa1) - x1
    x = (g0.real + (tc * mc - ts * ms), g0.imag + (tc * ms + ts * mc), z)
    c, sn = work[w + _lane_at(W_TURN, v)], work[w + _lane_at(W_TURN + 1, v)]
    b = (c * o0 - sn * o1, sn * o0 + c * o1, o2)  # the ball from the ankle
    angle = work[w + _lane_at(W_ANGLE, v)]  # (not made without a pivot: then unread)
    if pivot:  # ``_pivot_apply_at`` of a turn about Z: a turn about Z
        cp, sp = _cos_sin(angle)
        cp, sp = (cp, sp) if angle != 0.0 else (1.0, 0.0)
        e0, e1, e2 = x[0] + b[0], x[1] + b[1], x[2] + b[2]
        d0, d1, d2 = x[0] - e0, x[1] - e1, x[2] - e2
        x = (e0 + (cp * d0 - sp * d1), e1 + (sp * d0 + cp * d1), e2 + d2)
        c, sn = cp * c - sp * sn, sp * c + cp * sn
        work[w + _lane_at(W_TURN, v)], work[w + _lane_at(W_TURN + 1, v)] = c, sn
        b = (c * o0 - sn * o1, sn * o0 + c * o1, o2)
    _put3(work, w + _lane_at(W_POINT, v), _LANES, x)
    _put3(work, w + _lane_at(W_BALL, v), _LANES, b)
    beyond, sin_part, cos_part, wanted = _roll_reach(
        x[0], x[1], x[2], b[0], b[1], b[2], h0, h1, h2, limit, scale
    )
    reach = (1.0 if beyond else 0.0, sin_part, cos_part, wanted)
    _put4(work, w + _lane_at(W_REACH, v), _LANES, reach)


def _leg_results(keep, legs, bones, i):
    """Frame i's results in `keep` out to ``_leg_lanes``' `out` and `turns` flat (`legs`,
    `bones`)."""
    _copy_rows(legs, _lane_at(10 * i, 0), keep, _lane_at(K_OUT, 0), 10)
    _copy_rows(bones, _lane_at(27 * i, 0), keep, _lane_at(K_TURNS, 0), 27)


def _copy_rows(dst, to, src, at, rows):
    """`rows` whole rows of ``LANES`` of flat `src` from `at` into flat `dst` from `to`, as one
    run (a loop over rows of lanes, LLVM would run across the rows, gathering)."""
    for x in range(np.uint64(rows) * _LANES):
        dst[to + x] = src[at + x]


def _copy_lanes(dst, to, src, at):
    """The ``LANES`` values of flat `src` from `at` into flat `dst` from `to`, each eight read
    before any is written: LLVM then copies them as vectors (in a loop of loads and stores it
    copies one at a time, as it cannot tell the arrays apart)."""
    for g in range(_LANES // _EIGHT):
        a, b = _on(at, g, _EIGHT), _on(to, g, _EIGHT)
        x, y = _get4(src, a, _ONE), _get4(src, _on(a, 4, _ONE), _ONE)
        _put4(dst, b, _ONE, x)
        _put4(dst, _on(b, 4, _ONE), _ONE, y)


_IDENTITY = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


def _angle_at(m):
    """``legs._angle_cf`` of one rotation row-major."""
    return _acos(min(max(0.5 * (m[0] + m[4] + m[8] - 1.0), -1.0), 1.0))


# --- the metrics fused: both legs of one sample at a time, only the per-sample results out

# the per-sample results ``_quality`` writes, rows of (len(METRICS), S)
METRICS = (
    "ik_frames",
    "ik_error_sum",
    "ik_error_max",
    "continuity_frames",
    "continuity_excess",
    "speed_frames",
    "knee_frames",
    "heel_frames",
    "yaw_frames",
    "crouch_frames",
    "heading_frames",
    "balance_frames",
    "speed_ratio",
    "error_frames",
    "collision_frames",
    "clearance",
    "skate_max",
    "skate_fast",  # frame steps sliding too fast, both feet (over the steps held: the ratio)
)
# rows of a leg's per-frame constants (2, M_ROWS, N) and entries of its numbers (2, M_PARAMS)
M_HIP, M_TIP, M_PARENT = 0, 3, 6  # tip from the ankle, foot's frame
M_COS_THETA, M_SIN_THETA, M_ROWS = 15, 16, 17  # the ground yaw's cosine and sine
M_CHANGE, M_SPEED, M_FASTEST = 0, 3, 6  # (3,) each: per joint (hip, knee, ankle)
M_KNEE, M_YAW, M_HEADING = 9, 11, 13  # (centre, half width) of each allowed range
M_HEEL, M_CROUCH, M_STRAIGHT, M_BALL = 15, 16, 17, 18
# the ranges as ``_pose_checks_at`` takes them: (cos, sin) of the centre, cos of the half width
M_KNEE_U, M_YAW_U, M_HEADING_U = 21, 24, 27
M_LIFT_SIN, M_BEND_COS, M_PARAMS = 30, 31, 32  # the sine of the heel's limit, the knee's cos
_IK, _JUMP, _SPEED, _KNEE, _HEEL, _TWIST, _CROUCH, _HEADING, _BALANCE, _COLLIDE = (
    1 << b for b in range(10)
)
_CONTINUITY = _JUMP | _SPEED | _KNEE | _HEEL | _TWIST | _CROUCH | _HEADING | _BALANCE
M_COUNT = len(METRICS)
_SUM, _MAX, _EXCESS, _RATIO, _CLEARANCE, _WORST, _FAST = (
    METRICS.index(name)
    for name in (
        "ik_error_sum",
        "ik_error_max",
        "continuity_excess",
        "speed_ratio",
        "clearance",
        "skate_max",
        "skate_fast",
    )
)
_COLLISIONS = METRICS.index("collision_frames")
COLLISION_CAP = 4  # ``quality.COLLISION_CAP``: the most collision frames a class tells apart
ERROR_CAP = 3  # ``quality.ERROR_CAP``: the most error frames a class tells apart
_COUNTED = np.array(  # (row of METRICS, the frame's bits that count it)
    [
        (METRICS.index(name), bit)
        for name, bit in (
            ("ik_frames", _IK),
            ("continuity_frames", _CONTINUITY),
            ("speed_frames", _SPEED),
            ("knee_frames", _KNEE),
            ("heel_frames", _HEEL),
            ("yaw_frames", _TWIST),
            ("crouch_frames", _CROUCH),
            ("heading_frames", _HEADING),
            ("balance_frames", _BALANCE),
            ("error_frames", _IK | _CONTINUITY),
            ("collision_frames", _COLLIDE),
        )
    ],
    dtype=np.int64,
)


def _bone_at(t, k, row, s, i):
    """Nine rows from `row` of leg k's (2, N, R, LANES) at frame i, lane s: a rotation
    row-major."""
    return (
        t[k, i, row, s],
        t[k, i, row + 1, s],
        t[k, i, row + 2, s],
        t[k, i, row + 3, s],
        t[k, i, row + 4, s],
        t[k, i, row + 5, s],
        t[k, i, row + 6, s],
        t[k, i, row + 7, s],
        t[k, i, row + 8, s],
    )


def _beyond_at(angle, centre, half):
    """``sampling._beyond`` of one angle against an allowed range's centre and half width."""
    off = angle - centre
    if off != off:  # NaN: never
        off = 0.0
    return abs(_wrap(off)) > half


def _change2(m, prev):
    """The squared Frobenius distance of rotations `m` and `prev` (row-major): ``_change``
    is a rising function of it, so comparisons and largest values go through it."""
    total = 0.0
    for j in range(9):
        d = m[j] - prev[j]
        total += d * d
    return total


def _asin(x):
    """math.asin, named apart so a vectorisable one can take its place in the lanes."""
    return math.asin(x)


def _angle_of2(total):
    """``_change`` of a squared distance ``_change2``."""
    return 2.0 * _asin(min(math.sqrt(total) / (2.0 * math.sqrt(2.0)), 1.0))


def _over2(limit):
    """The squared distance (``_change2``) beyond which a change exceeds `limit` rad (>= 0):
    ``|A - B|_F = 2 sqrt(2) sin(angle / 2)``."""
    if limit >= math.pi:
        return math.inf
    half = math.sin(0.5 * max(limit, 0.0))
    return 8.0 * half * half


def _capsules_lanes(solved, turns, rows, pairs, limits, bits, classes_only, hint, seg, lane, out):
    """The capsules, left against right, of ``LANES`` samples side by side (``_leg_lanes``'
    `solved` (2, N, 10, L) and `turns` (2, N, 27, L): leg, frame, row, lane), per leg its
    `rows` (``M_ROWS``, N): the capsule `pairs` (P, 2) by segment (thigh, shin, foot) with
    `limits` (P, 2) (the sum of their radii, the overlap allowed). Marks the colliding frames
    in `bits` (N, L); each lane's clearance into `out` (L,).

    A pair whose segments' bounding boxes, or their separation along the line between their
    midpoints (``_pair_near``), are further apart than what would matter (the lane's
    clearance so far, the overlap allowed) can change neither, so a lane leaves it out; so
    does a frame whose legs' boxes are further apart than any pair's reach. A pair is
    measured in every lane once any lane needs it (a vector's work), else in none: a
    clearance is the least margin measured and a collision a margin below the overlap
    allowed, whatever the order. `hint` (2,) the (frame, pair) measured first (not with
    `classes_only`: neighbouring samples have their clearance there or near, which leaves
    more pairs out of reach), updated to the last lane's nearest. With `classes_only` only
    the collisions matter, up to the most a class counts (``COLLISION_CAP``).

    Scratch: `seg` (``C_SEG`` L,) the lanes' segments (``_segments_lanes``), `lane`
    (``C_ROWS``, L) per lane its collisions so far, the reach of the frame's pairs, whether
    the frame is measured. The lane loops are innermost and branch-free (every lane's
    distance made, then chosen), on flat arrays with unsigned indices and ``LANES`` a
    constant, so LLVM runs them as vectors."""
    n = bits.shape[0]
    legs, flags, feet = solved.reshape(-1), bits.reshape(-1), turns.reshape(-1)
    state = lane.reshape(-1)  # its rows at constant distances: LLVM sees they do not overlap
    hits, last = _lane_at(C_HITS, 0), _lane_at(0, LANES - 1)
    reach_of, frame_on = _lane_at(C_REACH, 0), _lane_at(C_FRAME, 0)
    for v in range(_LANES):
        out[v], state[hits + v] = math.inf, 0.0
    nearest = hint[0], hint[1]  # the last lane's
    if not classes_only and 0 <= hint[0] < n:
        i, p = hint[0], hint[1]
        _segments_lanes(legs, feet, rows, i, n, seg)
        a, b, radii, room = pairs[p, 0], pairs[p, 1], limits[p, 0], limits[p, 1]
        at = _lane_at(i, 0)
        for v in range(_LANES):
            margin = _pair_gap(seg, a, b, v) - radii
            margin = margin if _pair_near(seg, a, b, radii, math.inf, v) else math.inf
            out[v] = margin
            flags[at + v] |= _COLLIDE if margin < -room else 0
    for i in range(n):
        _segments_lanes(legs, feet, rows, i, n, seg)
        at = _lane_at(i, 0)
        for v in range(_LANES):
            state[reach_of + v] = -math.inf
        for p in range(pairs.shape[0]):  # the farthest any pair of the frame matters
            radii, room = limits[p, 0], limits[p, 1]
            for v in range(_LANES):
                floor = -room if classes_only else max(out[v], -room)
                state[reach_of + v] = max(state[reach_of + v], floor + radii + 1e-9)
        live = 0
        for v in range(_LANES):  # the legs' boxes as far apart as no pair's reach
            apart = 0.0
            for j in range(3):
                low0 = min(seg[_lane_at(7 + j, v)], seg[_lane_at(C_GAP + 7 + j, v)])
                low0 = min(low0, seg[_lane_at(2 * C_GAP + 7 + j, v)])
                high0 = max(seg[_lane_at(10 + j, v)], seg[_lane_at(C_GAP + 10 + j, v)])
                high0 = max(high0, seg[_lane_at(2 * C_GAP + 10 + j, v)])
                low1 = min(seg[_lane_at(3 * C_GAP + 7 + j, v)], seg[_lane_at(4 * C_GAP + 7 + j, v)])
                low1 = min(low1, seg[_lane_at(5 * C_GAP + 7 + j, v)])
                high1 = max(
                    seg[_lane_at(3 * C_GAP + 10 + j, v)], seg[_lane_at(4 * C_GAP + 10 + j, v)]
                )
                high1 = max(high1, seg[_lane_at(5 * C_GAP + 10 + j, v)])
                g = max(low1 - high0, low0 - high1)
                apart += g * g if g > 0.0 else 0.0
            reach = state[reach_of + v]
            off = (reach <= 0.0) | (apart >= reach * reach) | (state[hits + v] >= COLLISION_CAP)
            state[frame_on + v] = 0.0 if off else 1.0
            live += 0 if off else 1
        if live == 0:
            continue
        for p in range(pairs.shape[0]):
            a, b, radii, room = pairs[p, 0], pairs[p, 1], limits[p, 0], limits[p, 1]
            measured = 0
            for v in range(_LANES):
                floor = -room if classes_only else max(out[v], -room)
                on = (state[frame_on + v] != 0.0) & _pair_near(seg, a, b, radii, floor, v)
                measured += 1 if on else 0
            if measured == 0:
                continue
            before = out[last]
            for v in range(_LANES):
                floor = -room if classes_only else max(out[v], -room)
                on = (state[frame_on + v] != 0.0) & _pair_near(seg, a, b, radii, floor, v)
                gap = _pair_gap(seg, a, b, v)  # every lane's: a vector's work
                margin = gap - radii if on else math.inf
                flags[at + v] |= _COLLIDE if margin < -room else 0
                out[v] = min(margin, out[v])
            if out[last] < before:
                nearest = i, p
        if classes_only:  # up to the most collisions a class counts, then the lane stops
            for v in range(_LANES):
                hit = (state[frame_on + v] != 0.0) & (flags[at + v] & _COLLIDE != 0)
                state[hits + v] += 1.0 if hit else 0.0
    if math.isfinite(out[last]):
        hint[0], hint[1] = nearest


# rows of ``_capsules_lanes``' scratch: `seg` per leg and segment (thigh, shin, foot) C_GAP
# rows (its start (3,), direction (3,), squared length, box: lowest (3,), highest (3,));
# `lane` the collisions so far, the frame's reach, whether the frame is measured
C_GAP = 13
C_SEG = 6 * C_GAP
C_HITS, C_REACH, C_FRAME, C_ROWS = 0, 1, 2, 3


def _on(at, rows, step):
    """The flat index `rows` rows of `step` after `at`, unsigned throughout: a signed term
    would make numba wrap the index around (a select LLVM cannot see through)."""
    return at + np.uint64(rows) * step


def _segments_lanes(legs, feet, rows, i, n, seg):
    """Frame i's segments in every lane into `seg` (``C_SEG`` L,) flat: leg k's segment g
    (thigh, shin, foot: hip to knee, knee to ankle, ankle to toe tip) at rows
    ``(3 k + g) C_GAP`` (``_put_segment``); `legs` and `feet` ``_capsules_lanes``' `solved` and
    `turns` flat, `n` frames."""
    for k in range(2):
        h0, h1, h2 = rows[k, M_HIP, i], rows[k, M_HIP + 1, i], rows[k, M_HIP + 2, i]
        u0, u1, u2 = rows[k, M_TIP, i], rows[k, M_TIP + 1, i], rows[k, M_TIP + 2, i]
        o = np.uint64(3 * k * C_GAP)
        leg = _lane_at((k * n + i) * 10, 0)  # row j of frame i at leg + j L
        foot = _lane_at((k * n + i) * 27 + 18, 0)
        step = _LANES
        for v in range(_LANES):
            g, f = leg + v, foot + v
            k0, k1, k2 = legs[g], legs[_on(g, 1, step)], legs[_on(g, 2, step)]
            a0, a1, a2 = legs[_on(g, 3, step)], legs[_on(g, 4, step)], legs[_on(g, 5, step)]
            t0 = feet[f] * u0 + feet[_on(f, 1, step)] * u1 + (feet[_on(f, 2, step)] * u2)
            t1 = (
                feet[_on(f, 3, step)] * u0
                + feet[_on(f, 4, step)] * u1
                + (feet[_on(f, 5, step)] * u2)
            )
            t2 = (
                feet[_on(f, 6, step)] * u0
                + feet[_on(f, 7, step)] * u1
                + (feet[_on(f, 8, step)] * u2)
            )
            _put_segment(seg, o, v, h0, h1, h2, k0 - h0, k1 - h1, k2 - h2)
            _put_segment(seg, o + np.uint64(C_GAP), v, k0, k1, k2, a0 - k0, a1 - k1, a2 - k2)
            _put_segment(seg, o + np.uint64(2 * C_GAP), v, a0, a1, a2, t0, t1, t2)


def _put_segment(seg, row, v, s0, s1, s2, d0, d1, d2):
    """Lane v of a segment from (s0, s1, s2) along (d0, d1, d2) at `row` of `seg` flat: its
    start, direction, squared length, box (lowest, highest)."""
    at = _lane_at(row, v)
    seg[at], seg[_on(at, 1, _LANES)], seg[_on(at, 2, _LANES)] = s0, s1, s2
    seg[_on(at, 3, _LANES)], seg[_on(at, 4, _LANES)], seg[_on(at, 5, _LANES)] = d0, d1, d2
    seg[_on(at, 6, _LANES)] = d0 * d0 + d1 * d1 + d2 * d2
    e0, e1, e2 = s0 + d0, s1 + d1, s2 + d2
    seg[_on(at, 7, _LANES)], seg[_on(at, 10, _LANES)] = min(s0, e0), max(s0, e0)
    seg[_on(at, 8, _LANES)], seg[_on(at, 11, _LANES)] = min(s1, e1), max(s1, e1)
    seg[_on(at, 9, _LANES)], seg[_on(at, 12, _LANES)] = min(s2, e2), max(s2, e2)


def _pair_near(seg, a, b, radii, floor, v):
    """Whether the left segment a and the right b of lane v of `seg` (``_segments_lanes``)
    may have a margin (distance less `radii`) below `floor`: neither their boxes' distance
    nor their separation along the line between their midpoints (the midpoints' distance
    less the segments' half extents along it), lower bounds of theirs, put it at `floor` or
    above."""
    reach = floor + radii + 1e-9
    x, y = _lane_at(a * C_GAP, v), _lane_at((3 + b) * C_GAP, v)
    apart = 0.0
    for j in range(3):
        lo_x, hi_x = seg[_on(x, 7 + j, _LANES)], seg[_on(x, 10 + j, _LANES)]
        lo_y, hi_y = seg[_on(y, 7 + j, _LANES)], seg[_on(y, 10 + j, _LANES)]
        g = max(lo_y - hi_x, lo_x - hi_y)
        apart += g * g if g > 0.0 else 0.0
    x0, x1, x2 = seg[_on(x, 3, _LANES)], seg[_on(x, 4, _LANES)], seg[_on(x, 5, _LANES)]
    y0, y1, y2 = seg[_on(y, 3, _LANES)], seg[_on(y, 4, _LANES)], seg[_on(y, 5, _LANES)]
    r0 = seg[x] - seg[y]
    r1 = seg[_on(x, 1, _LANES)] - seg[_on(y, 1, _LANES)]
    r2 = seg[_on(x, 2, _LANES)] - seg[_on(y, 2, _LANES)]
    w0, w1, w2 = 0.5 * (y0 - x0) - r0, 0.5 * (y1 - x1) - r1, 0.5 * (y2 - x2) - r2
    ww = w0 * w0 + w1 * w1 + w2 * w2
    along = ww - 0.5 * (abs(w0 * x0 + w1 * x1 + w2 * x2) + abs(w0 * y0 + w1 * y1 + w2 * y2))
    far = (along > 0.0) & (along * along >= reach * reach * ww)
    return not ((reach <= 0.0) | (apart >= reach * reach) | far)


def _pair_gap(seg, a, b, v):
    """The distance of the left segment a and the right b of lane v of `seg`
    (``_segment_at``)."""
    x, y = _lane_at(a * C_GAP, v), _lane_at((3 + b) * C_GAP, v)
    return _segment_at(
        seg[_on(x, 3, _LANES)], seg[_on(x, 4, _LANES)], seg[_on(x, 5, _LANES)],
        seg[_on(y, 3, _LANES)], seg[_on(y, 4, _LANES)], seg[_on(y, 5, _LANES)],
        seg[x] - seg[y],
        seg[_on(x, 1, _LANES)] - seg[_on(y, 1, _LANES)],
        seg[_on(x, 2, _LANES)] - seg[_on(y, 2, _LANES)],
        seg[_on(x, 6, _LANES)], seg[_on(y, 6, _LANES)],
    )  # fmt: skip


# rows of ``_metrics_lanes``' scratch (ML_ROWS, L), per lane: the joints' rotations of the frame
# before (hip, knee, ankle, (9,) each), their largest squared changes (3,), the slide's world
# step of the frame before (2,), the sums and largest values ``_metrics_lanes`` keeps, and
# whether the frame's pose checks take ``_pose_checks_at``'s rule of a foot without a ball
ML_LAST, ML_MOST, ML_SLIDE = 0, 27, 30
ML_SUM, ML_MAX, ML_EXCESS, ML_RATIO, ML_WORST, ML_FAST, ML_BALL_LESS, ML_ROWS = range(32, 40)
# the most lanes a group has: the length of a row of the lanes' own scratch, flat, a constant


def _lane_at(row, q):
    """Lane q of `row` in a lanes' flat scratch (rows of ``LANES``)."""
    return np.uint64(row * LANES) + np.uint64(q)


def _metrics_lanes(
    solved, turns, rows, ints, par, over, common, spin_re, spin_im, bits, heading, lane,
    classes_only, counts,
):  # fmt: skip
    """``sampling.QualityModel.measure`` but the capsules (``_capsules_lanes``) and balance
    (``_balance_lanes``) of ``LANES`` samples at once, each one's ``_leg_lanes`` results in
    its lane (`solved` (2, N, 10, LANES), `turns` (2, N, 27, LANES)), into `counts`
    (``METRICS``, LANES): per leg its constants per frame `rows` (``M_ROWS``), `ints` (2, 4, N)
    the plants, contact and held frames and the frames whose pose angles are judged (contact
    frames, plants), `par` (2, ``M_PARAMS``) its limits and `over` (2, 6) its joints' change
    and speed limits as ``_over2`` has them; `common` (the IK tolerance, the steep line's
    sine, the frame rate, the skate speed); `spin_re` and `spin_im` (N, LANES) the body
    frame's turn e^(i yaw); `bits` (N, LANES) the frames' errors so far (collisions,
    balance), ORed with the rest; `heading` (3 N LANES,) (frame i's x, y and whether it has
    one at rows 3 i to 3 i + 2, ``_lane_at``) and `lane` (``ML_ROWS`` LANES,) scratch.

    Each joint's turn from frame to frame is compared as its squared distance (``_change2``),
    so only its largest takes the arc sine. Frame by frame, each step a loop over the lanes
    where what differs by lane is a select, not a branch (LLVM vectorises them), reading the
    arrays flat at unsigned indices as ``_leg_lanes`` does. A foot without a ball
    (``_pose_checks_at``'s angles) takes a lane loop of its own, where it is. With
    `classes_only` the second leg is left out only once every lane has ``ERROR_CAP`` error
    frames (a lane measured on has more of them, and the same class)."""
    n = bits.shape[0]
    tol, steep, fps, skate_speed = common[0], common[1], common[2], common[3]
    slide2 = (skate_speed / fps) ** 2  # the squared slide per frame step too fast
    legs, bones, flags = solved.reshape(-1), turns.reshape(-1), bits.reshape(-1)
    spins_c, spins_s = spin_re.reshape(-1), spin_im.reshape(-1)
    for j in range(ML_SUM, ML_FAST + 1):
        for v in range(_LANES):
            lane[_lane_at(j, v)] = 0.0
    for k in range(2):
        if classes_only:
            least = ERROR_CAP
            for q in range(LANES):
                erred = 0
                for i in range(n):
                    if bits[i, q] & (_IK | _CONTINUITY):
                        erred += 1
                least = min(least, erred)
            if least >= ERROR_CAP:
                break
        ball = (par[k, M_BALL], par[k, M_BALL + 1], par[k, M_BALL + 2])
        straight, lift, bend = par[k, M_STRAIGHT], par[k, M_LIFT_SIN], par[k, M_BEND_COS]
        # the allowed ranges' unit directions and cosines, read outside the lane loops (read
        # there, LLVM would version the loops on the array's width being 1: never true)
        knee_u = (par[k, M_KNEE_U], par[k, M_KNEE_U + 1], par[k, M_KNEE_U + 2])
        heading_u = (par[k, M_HEADING_U], par[k, M_HEADING_U + 1], par[k, M_HEADING_U + 2])
        yaw_u = (par[k, M_YAW_U], par[k, M_YAW_U + 1], par[k, M_YAW_U + 2])
        jump0, jump1, jump2 = over[k, 0], over[k, 1], over[k, 2]
        fast0, fast1, fast2 = over[k, 3], over[k, 4], over[k, 5]
        for j in range(ML_SLIDE + 2):  # the frame before's rotations, most changes, slide: 0
            for v in range(_LANES):
                lane[_lane_at(j, v)] = 0.0
        leg_rows = rows[k]
        for i in range(n):
            h0, h1, h2 = leg_rows[M_HIP, i], leg_rows[M_HIP + 1, i], leg_rows[M_HIP + 2, i]
            parent = _column9(leg_rows, M_PARENT, i)
            later = i > 0
            # frame i's lane 0 in leg k's rows of `solved` and `turns` (all a constant apart,
            # so LLVM checks a lane loop's arrays' overlap once, not row by row), in `bits`
            g, b = _lane_at((k * n + i) * 10, 0), _lane_at((k * n + i) * 27, 0)
            f = _lane_at(i, 0)
            h = _lane_at(3 * i, 0)  # its heading's (its rows a constant apart, so the pose
            # checks' stores vectorise: LLVM cannot order stores a run-time distance apart)
            for v in range(_LANES):  # continuity and speed, and the IK's shortfall
                th, sh = _get9(bones, b + v, _LANES), _get9(bones, _on(b + v, 9, _LANES), _LANES)
                ft = _get9(bones, _on(b + v, 18, _LANES), _LANES)
                hip_n, knee_n, ankle_n = _mm_at(parent, th), _mtm_at(th, sh), _mtm_at(sh, ft)
                c0 = _change2(hip_n, _get9(lane, _lane_at(ML_LAST, v), _LANES))
                c1 = _change2(knee_n, _get9(lane, _lane_at(ML_LAST + 9, v), _LANES))
                c2 = _change2(ankle_n, _get9(lane, _lane_at(ML_LAST + 18, v), _LANES))
                jumped = later & ((c0 > jump0) | (c1 > jump1) | (c2 > jump2))
                sped = later & ((c0 > fast0) | (c1 > fast1) | (c2 > fast2))
                m0, m1, m2 = _get3(lane, _lane_at(ML_MOST, v), _LANES)
                lane[_lane_at(ML_MOST, v)] = max(m0, c0) if later else m0
                lane[_lane_at(ML_MOST + 1, v)] = max(m1, c1) if later else m1
                lane[_lane_at(ML_MOST + 2, v)] = max(m2, c2) if later else m2
                _put9(lane, _lane_at(ML_LAST, v), _LANES, hip_n)
                _put9(lane, _lane_at(ML_LAST + 9, v), _LANES, knee_n)
                _put9(lane, _lane_at(ML_LAST + 18, v), _LANES, ankle_n)
                short = legs[_on(g + v, 9, _LANES)]
                flags[f + v] |= (
                    (_JUMP if jumped else 0) | (_SPEED if sped else 0) | (_IK if short > tol else 0)
                )
                lane[_lane_at(ML_SUM, v)] += short
                lane[_lane_at(ML_MAX, v)] = max(lane[_lane_at(ML_MAX, v)], short)
            if not ints[k, 3, i]:  # no pose angle of this frame is judged
                continue
            ct, st = rows[k, M_COS_THETA, i], rows[k, M_SIN_THETA, i]
            contact = ints[k, 1, i] != 0
            for v in range(_LANES):  # ``_pose_checks_at`` of a foot with a ball, selects
                k0, k1, k2 = _get3(legs, g + v, _LANES)
                x0, x1, x2 = _get3(legs, _on(g + v, 3, _LANES), _LANES)
                foot = _get9(bones, _on(b + v, 18, _LANES), _LANES)
                a0, a1, a2 = x0 - h0, x1 - h1, x2 - h2
                r = math.sqrt(max(a0 * a0 + a1 * a1 + a2 * a2, 1e-18))
                a0, a1, a2 = a0 / r, a1 / r, a2 / r
                t0, t1, t2 = k0 - h0, k1 - h1, k2 - h2
                d = t0 * a0 + t1 * a1 + t2 * a2
                b0, b1 = t0 - d * a0, t1 - d * a1
                f0 = foot[0] * ball[0] + foot[1] * ball[1] + foot[2] * ball[2]
                f1 = foot[3] * ball[0] + foot[4] * ball[1] + foot[5] * ball[2]
                f2 = foot[6] * ball[0] + foot[7] * ball[1] + foot[8] * ball[2]
                s0, s1, s2 = x0 - k0, x1 - k1, x2 - k2
                cos = (t0 * s0 + t1 * s1 + t2 * s2) / math.sqrt(
                    max((t0 * t0 + t1 * t1 + t2 * t2) * (s0 * s0 + s1 * s1 + s2 * s2), 1e-18)
                )
                crouch = min(max(cos, -1.0), 1.0) < bend
                size = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
                none = not size > 1e-15
                heel = -f2 > lift * size
                flat = not abs(f2) > steep * size  # else on its toes: no heading, no knee
                u = math.sqrt(f0 * f0 + f1 * f1)
                u0, u1 = f0 / u, f1 / u
                z0, z1 = b0 * u0 + b1 * u1, b1 * u0 - b0 * u1
                along = z0 * knee_u[0] + z1 * knee_u[1]
                knee = flat & (not b0 * b0 + b1 * b1 < straight * straight)
                knee = knee & (along < knee_u[2] * math.sqrt(z0 * z0 + z1 * z1))
                hx = ct * u0 + st * u1 if flat else 0.0
                hy = st * u0 - ct * u1 if flat else 0.0
                _put3(heading, h + v, _LANES, (hx, hy, 1.0 if flat else 0.0))
                lane[_lane_at(ML_BALL_LESS, v)] = 1.0 if none else 0.0
                turned = hx * heading_u[0] + hy * heading_u[1]
                away = flat & (turned < heading_u[2])
                bad = (_KNEE if knee else 0) | (_HEEL if heel else 0)
                bad |= (_CROUCH if crouch else 0) | (_HEADING if away else 0)
                flags[f + v] |= bad if contact & (not none) else 0
            ball_less = 0.0  # (a loop of its own: a sum in the one above slows it)
            for v in range(_LANES):
                ball_less = max(ball_less, lane[_lane_at(ML_BALL_LESS, v)])
            if ball_less:  # the angles' own rules (``_pose_checks_at``)
                for v in range(_LANES):
                    if lane[_lane_at(ML_BALL_LESS, v)] == 0.0:
                        continue
                    k0, k1, k2 = _get3(legs, g + v, _LANES)
                    x0, x1, x2 = _get3(legs, _on(g + v, 3, _LANES), _LANES)
                    knee_bad, heel_bad, crouch_bad, hx, hy, hv = _pose_checks_at(
                        h0, h1, h2, k0, k1, k2, x0, x1, x2,
                        _get9(bones, _on(b + v, 18, _LANES), _LANES), ball, ct, st, straight, steep,
                        par, k,
                    )  # fmt: skip
                    _put3(heading, h + v, _LANES, (hx, hy, 1.0 if hv else 0.0))
                    if contact:
                        if knee_bad:
                            flags[f + v] |= _KNEE
                        if heel_bad:
                            flags[f + v] |= _HEEL
                        if crouch_bad:
                            flags[f + v] |= _CROUCH
                        if hv and hx * heading_u[0] + hy * heading_u[1] < heading_u[2]:
                            flags[f + v] |= _HEADING
            if not contact:
                continue
            counted = ints[k, 2, i] != 0 and later
            for v in range(_LANES):  # the planted foot's slide
                x0, x1 = legs[_on(g + v, 3, _LANES)], legs[_on(g + v, 4, _LANES)]
                dx, dy = x0 - legs[_on(g + v, 6, _LANES)], x1 - legs[_on(g + v, 7, _LANES)]
                lane[_lane_at(ML_WORST, v)] = max(lane[_lane_at(ML_WORST, v)], dx * dx + dy * dy)
                c, sn = spins_c[f + v], spins_s[f + v]
                wx, wy = c * dx - sn * dy, sn * dx + c * dy
                ex, ey = wx - lane[_lane_at(ML_SLIDE, v)], wy - lane[_lane_at(ML_SLIDE + 1, v)]
                lane[_lane_at(ML_FAST, v)] += 1.0 if counted & (ex * ex + ey * ey > slide2) else 0.0
                lane[_lane_at(ML_SLIDE, v)], lane[_lane_at(ML_SLIDE + 1, v)] = wx, wy
        for v in range(_LANES):
            for j in range(3):
                angle = _angle_of2(lane[_lane_at(ML_MOST + j, v)])
                lane[_lane_at(ML_EXCESS, v)] = max(
                    lane[_lane_at(ML_EXCESS, v)], angle - par[k, M_CHANGE + j]
                )
                lane[_lane_at(ML_RATIO, v)] = max(
                    lane[_lane_at(ML_RATIO, v)], angle / par[k, M_FASTEST + j]
                )
        for i in range(n):  # the pelvis turned over a plant since its contact
            if not ints[k, 2, i]:
                continue
            f, h, ha = _lane_at(i, 0), _lane_at(3 * i, 0), _lane_at(3 * ints[k, 0, i], 0)
            for v in range(_LANES):
                hx, hy, hv = _get3(heading, h + v, _LANES)
                ax, ay, av = _get3(heading, ha + v, _LANES)
                qx, qy = hx * ax + hy * ay, hy * ax - hx * ay
                held = (hv != 0.0) & (av != 0.0)
                twist = qx * yaw_u[0] + qy * yaw_u[1] < yaw_u[2]
                flags[f + v] |= _TWIST if held & twist else 0
    _count_bits_lanes(flags, lane, counts)  # the rows of the frame before's rotations
    for v in range(_LANES):
        counts[_SUM, v], counts[_MAX, v] = lane[_lane_at(ML_SUM, v)], lane[_lane_at(ML_MAX, v)]
        counts[_EXCESS, v], counts[_RATIO, v] = (
            lane[_lane_at(ML_EXCESS, v)],
            lane[_lane_at(ML_RATIO, v)],
        )
        counts[_WORST, v], counts[_FAST, v] = (
            math.sqrt(lane[_lane_at(ML_WORST, v)]),
            lane[_lane_at(ML_FAST, v)],
        )


def _count_bits(bits, counts):
    """`counts` (``METRICS``) the frames counted per result row by their `bits` (N,), the rest
    0."""
    for j in range(M_COUNT):
        counts[j] = 0.0
    for i in range(bits.shape[0]):  # (row, the bits that count)
        b = bits[i]
        for j in range(_COUNTED.shape[0]):
            if b & _COUNTED[j, 1]:
                counts[_COUNTED[j, 0]] += 1.0


def _count_bits_lanes(flags, tally, counts):
    """``_count_bits`` of ``LANES`` samples' bits (N, LANES) flat (`flags`) into `counts`
    (``METRICS``, LANES), counted in `tally`, a lanes' flat scratch of len(``_COUNTED``) rows
    (``_lane_at``): per frame and row one vector loop."""
    for j in range(_COUNTED.shape[0]):
        for v in range(_LANES):
            tally[_lane_at(j, v)] = 0.0
    for i in range(flags.shape[0] // LANES):
        f = _lane_at(i, 0)
        for j in range(_COUNTED.shape[0]):
            row, mask = _lane_at(j, 0), _COUNTED[j, 1]
            for v in range(_LANES):
                tally[row + v] += 1.0 if flags[f + v] & mask else 0.0
    for j in range(M_COUNT):
        for v in range(_LANES):
            counts[j, v] = 0.0
    for j in range(_COUNTED.shape[0]):
        for v in range(_LANES):
            counts[_COUNTED[j, 0], v] = tally[_lane_at(j, v)]


# rows of ``_balance_lanes``' flat scratch (``_lane_at``): the point judged, the nearest edge's
# squared distance, the deepest inside, whether the hull is flat; and of its corners' (apart:
# the rows read there are the pair's, which LLVM does not see apart from the rows written)
BL_PX, BL_PY, BL_NEAR, BL_DEEP, BL_FLAT, BL_ROWS = 0, 1, 2, 3, 4, 5
BL_CX, BL_CY, BL_CORNERS = 0, 6, 12  # x (6,), y (6,)


def _support_lanes(corners, lane, m):
    """``balance.support_distance`` of L floor points in `lane` (``BL_PX``, ``BL_PY``) from
    the hulls of their `corners` (``BL_CX``, ``BL_CY``), what differs by lane a select; the
    distances into row ``BL_NEAR``."""
    for q in range(m):
        lane[_lane_at(BL_NEAR, q)], lane[_lane_at(BL_DEEP, q)] = math.inf, -math.inf
        lane[_lane_at(BL_FLAT, q)] = 0.0
    for a in range(6):
        for b in range(a + 1, 6):
            for q in range(m):
                px, py = lane[_lane_at(BL_PX, q)], lane[_lane_at(BL_PY, q)]
                ax, ay = corners[_lane_at(BL_CX + a, q)], corners[_lane_at(BL_CY + a, q)]
                e0 = corners[_lane_at(BL_CX + b, q)] - ax
                e1 = corners[_lane_at(BL_CY + b, q)] - ay
                length2 = e0**2 + e1**2
                size = math.sqrt(max(length2, 1e-18))
                nx, ny = e1 / size, -e0 / size
                right, left = True, True
                for j in range(6):
                    cx, cy = corners[_lane_at(BL_CX + j, q)], corners[_lane_at(BL_CY + j, q)]
                    side = nx * (cx - ax) + ny * (cy - ay)
                    right = right & (side <= 1e-9)
                    left = left & (side >= -1e-9)
                qx, qy = px - ax, py - ay
                t = nx * qx + ny * qy
                t = t if right else -t  # along the outward normal
                deepest = lane[_lane_at(BL_DEEP, q)]
                lane[_lane_at(BL_DEEP, q)] = max(deepest, t) if right | left else deepest
                was = lane[_lane_at(BL_FLAT, q)]  # (loaded either way: LLVM vectorises it)
                lane[_lane_at(BL_FLAT, q)] = 1.0 if right & left & (length2 > 1e-18) else was
                u = min(max((qx * e0 + qy * e1) / max(length2, 1e-18), 0.0), 1.0)
                g0, g1 = qx - u * e0, qy - u * e1
                lane[_lane_at(BL_NEAR, q)] = min(lane[_lane_at(BL_NEAR, q)], g0 * g0 + g1 * g1)
    for q in range(m):
        deepest = lane[_lane_at(BL_DEEP, q)]
        inside = math.isfinite(deepest) & (deepest <= 0) & (lane[_lane_at(BL_FLAT, q)] == 0.0)
        lane[_lane_at(BL_NEAR, q)] = deepest if inside else math.sqrt(lane[_lane_at(BL_NEAR, q)])


def _balance_lanes(
    solved, turns, rows, params, upper, ground, xy_re, xy_im, spin_re, spin_im, frames, at_rest,
    walking, fps, leg, centre, mark, corners, lane, out,
):  # fmt: skip
    """``sampling.QualityModel._balance`` of L samples at once, each one's ``_leg_lanes``
    results in its lane (`solved` (2, N, 10, L), `turns` (2, N, 27, L)), into `out` (N, L)
    (-inf on the frames not judged): `rows` and `params` as ``_metrics_lanes`` takes them,
    `upper` (3, N) the upper body's weighted sum, `ground` (N,) the captured ground point,
    `xy_re`, `xy_im` (N, L) the deformed ones, `spin_re`, `spin_im` (N, L) the body frame's
    turns, `frames` the judged frames, `at_rest` (N,) those judged statically; `walking`
    whether any is not, which needs the centre's velocity (by np.gradient's rule, ``fps``);
    Hof's pendulum of `leg` m. Scratch: `centre` (4, N, L) (the centre's x, y, its world x,
    y), `mark` (N,), `corners` (``BL_CORNERS`` * ``LANES``,) and `lane` (``BL_ROWS`` *
    ``LANES``,) (``_metrics_lanes``' will do). Frame by frame a loop over the lanes."""
    n, m = out.shape[0], out.shape[1]
    for i in range(n):
        mark[i] = False
        for q in range(m):
            out[i, q] = -math.inf
    for f in range(frames.shape[0]):  # the judged frames, and their neighbours for a velocity
        i = frames[f]
        mark[i] = True
        if walking and not at_rest[i]:
            mark[max(i - 1, 0)], mark[min(i + 1, n - 1)] = True, True
    ball = ((params[0, M_BALL], params[0, M_BALL + 1], params[0, M_BALL + 2]),
            (params[1, M_BALL], params[1, M_BALL + 1], params[1, M_BALL + 2]))  # fmt: skip
    for i in range(n):
        if not mark[i]:
            continue
        hip0, hip1 = (
            (rows[0, M_HIP, i], rows[1, M_HIP, i]),
            (rows[0, M_HIP + 1, i], rows[1, M_HIP + 1, i]),
        )
        g = ground[i]
        for q in range(m):
            c0, c1 = upper[0, i], upper[1, i]
            for k in range(2):
                foot = _bone_at(turns, k, 18, q, i)
                x0, x1 = solved[k, i, 3, q], solved[k, i, 4, q]
                b = _mv_at(foot, ball[k][0], ball[k][1], ball[k][2])
                c0 += leg_centre(hip0[k], solved[k, i, 0, q], x0, x0 + b[0])
                c1 += leg_centre(hip1[k], solved[k, i, 1, q], x1, x1 + b[1])
            centre[0, i, q], centre[1, i, q] = c0, c1
            w = complex(spin_re[i, q], spin_im[i, q]) * (complex(c0, c1) - g)
            w += complex(xy_re[i, q], xy_im[i, q])
            centre[2, i, q], centre[3, i, q] = w.real, w.imag
    for f in range(frames.shape[0]):
        i = frames[f]
        moving = walking and not at_rest[i]
        before, after = max(i - 1, 0), min(i + 1, n - 1)  # np.gradient's rule
        tip = (rows[0, M_TIP, i], rows[0, M_TIP + 1, i], rows[0, M_TIP + 2, i]), (
            rows[1, M_TIP, i], rows[1, M_TIP + 1, i], rows[1, M_TIP + 2, i],
        )  # fmt: skip
        for q in range(m):
            point = complex(centre[0, i, q], centre[1, i, q])
            if moving:  # the extrapolated centre
                grad = complex(centre[2, after, q], centre[3, after, q]) - complex(
                    centre[2, before, q], centre[3, before, q]
                )
                if 0 < i < n - 1:
                    grad = grad / 2.0
                turn = complex(spin_re[i, q], spin_im[i, q]).conjugate()
                point = extrapolated_centre(point, turn * grad * fps, leg)
            lane[_lane_at(BL_PX, q)], lane[_lane_at(BL_PY, q)] = point.real, point.imag
            for k in range(2):
                foot = _bone_at(turns, k, 18, q, i)
                x0, x1 = solved[k, i, 3, q], solved[k, i, 4, q]
                b = _mv_at(foot, ball[k][0], ball[k][1], ball[k][2])
                u = _mv_at(foot, tip[k][0], tip[k][1], tip[k][2])
                corners[_lane_at(BL_CX + 3 * k, q)], corners[_lane_at(BL_CY + 3 * k, q)] = x0, x1
                corners[_lane_at(BL_CX + 3 * k + 1, q)] = x0 + b[0]
                corners[_lane_at(BL_CY + 3 * k + 1, q)] = x1 + b[1]
                corners[_lane_at(BL_CX + 3 * k + 2, q)] = x0 + u[0]
                corners[_lane_at(BL_CY + 3 * k + 2, q)] = x1 + u[1]
        _support_lanes(corners, lane, m)
        for q in range(m):
            out[i, q] = lane[_lane_at(BL_NEAR, q)]


def _path_lanes(samples, first, start, moves, pushes, fractions, even, state, lanes):
    """``deform.deform_trajectory`` of the ``LANES`` samples of `samples` (3, S) (stretch,
    turn, orientation) from `first` (the last one again past the end) side by side into
    `lanes` (``P_ROWS``, N, LANES): the deformed ground point, the body frame's turn
    e^(i yaw) (the deformed ground turn over the captured) and its yaw. `start` (2,) the
    first ground point, `moves` (M, 2) the displacements, `pushes` (M, 2) their stretch
    weights times their unit directions, `fractions` and `even` (M,) the shares of the turn
    and the orientation done by each frame. Frame by frame a loop over the lanes; `state`
    (5, LANES) scratch (the lanes' stretch, turn, orientation and sums)."""
    last = samples.shape[1] - 1
    x0, x1 = start[0], start[1]
    for v in range(LANES):
        s = min(first + v, last)
        state[0, v], state[1, v], state[2, v] = samples[0, s], samples[1, s], samples[2, s]
        state[3, v], state[4, v] = 0.0, 0.0
        lanes[P_X, 0, v], lanes[P_Y, 0, v] = x0, x1
        lanes[P_C, 0, v], lanes[P_S, 0, v], lanes[P_YAW, 0, v] = 1.0, 0.0, 0.0
    for j in range(fractions.shape[0]):
        d0, d1, u0, u1 = moves[j, 0], moves[j, 1], pushes[j, 0], pushes[j, 1]
        share, even_share = fractions[j], even[j]
        for v in range(LANES):
            stretch, angle = state[0, v], state[1, v] * share
            extra = angle + state[2, v] * even_share  # the angle itself where level
            c, sn = _cos_sin(angle)
            sum0 = state[3, v] + ((c * d0 - sn * d1) + stretch * (c * u0 - sn * u1))
            sum1 = state[4, v] + ((sn * d0 + c * d1) + stretch * (sn * u0 + c * u1))
            state[3, v], state[4, v] = sum0, sum1
            lanes[P_X, j + 1, v], lanes[P_Y, j + 1, v] = x0 + sum0, x1 + sum1
            ce, se = _cos_sin(extra)
            lanes[P_C, j + 1, v], lanes[P_S, j + 1, v], lanes[P_YAW, j + 1, v] = ce, se, extra


def _quality(
    samples, start, moves, pushes, fractions, even, legs, holds, anchors, pivot_held, pivots,
    zone, rates, ground, m_rows, ints, params, common, pairs, limits, upper, frames,
    at_rest, walking, leg, balance_limit, classes_only, out,
):  # fmt: skip
    """``sampling.QualityModel.measure`` in one pass, ``LANES`` samples side by side: the
    deformed paths (``_path_lanes``) of `samples` (3, S) (stretch, turn, orientation) and the
    trajectory's `start`, `moves`, `pushes`, `fractions`, `even`; both legs solved
    (``_leg_lanes``, the legs' arguments of ``_leg_solve`` stacked (2, ...)), their capsules,
    balance and metrics (``_capsules_lanes``, ``_balance_lanes``, ``_metrics_lanes``) while
    the group is in cache, into `out` (``METRICS``, S); `balance_limit` (N,) how far out of
    balance each frame may be. With `classes_only`, a sample whose legs collide has its
    class from the collisions alone (they take precedence): its other results are left 0;
    one with ``ERROR_CAP`` frames of IK errors has them counted alone; the balance and
    metrics are measured only where some lane of the group needs them."""
    n = ground.shape[2]
    leg_frames = np.empty((2, F_ROWS, n))
    for k in range(2):
        _leg_frames(legs[k], leg_frames[k])
    work = np.empty(W_ROWS * n * LANES)
    keep = np.empty(K_ROWS * LANES)
    lanes = np.empty((P_ROWS, n, LANES))
    paths = np.empty((5, LANES))
    solved = np.empty((2, n, 10, LANES))  # leg, frame, row, lane: a frame's rows a constant
    turns = np.empty((2, n, 27, LANES))  # apart for the stages after the legs
    # the stages after the legs, the group's lanes side by side
    group_bits = np.empty((n, LANES), dtype=np.int64)
    bits = np.empty(n, dtype=np.int64)  # a lane's, where the IK's errors settle its class
    nearest = np.full(2, -1, dtype=np.int64)
    cseg = np.empty(C_SEG * LANES)
    cstate = np.empty((C_ROWS, LANES))
    clearance = np.empty(LANES)
    settled = np.empty((2, LANES))  # per lane its collisions and IK error frames (classes only)
    heading = np.empty(3 * n * LANES)
    mstate = np.empty(max(ML_ROWS, BL_ROWS, len(_COUNTED)) * LANES)
    centre = np.empty((4, n, LANES))
    corners = np.empty(BL_CORNERS * LANES)
    mark = np.empty(n, dtype=np.bool_)
    away = np.empty((n, LANES))
    counts = np.empty((M_COUNT, LANES))
    one = np.empty(M_COUNT)
    over = np.empty((2, 6))  # per leg ``_over2`` of its joints' change limits, then speeds'
    for k in range(2):
        for j in range(3):
            over[k, j] = _over2(params[k, M_CHANGE + j])
            over[k, 3 + j] = _over2(params[k, M_SPEED + j])
    fps = common[2]
    # the legs' views made once, not per sample: a view costs two atomic reference counts
    rows0, rows1, holds0, holds1 = legs[0], legs[1], holds[0], holds[1]
    anchors0, anchors1, held0, held1 = anchors[0], anchors[1], pivot_held[0], pivot_held[1]
    ground0, ground1, frames0, frames1 = ground[0], ground[1], leg_frames[0], leg_frames[1]
    solved0, solved1, turns0, turns1 = solved[0], solved[1], turns[0], turns[1]
    captured = ground[0, 0]
    count = samples.shape[1]
    for first in range(0, count, LANES):
        size = min(LANES, count - first)  # the last group padded with its last sample
        _path_lanes(samples, first, start, moves, pushes, fractions, even, paths, lanes)
        _leg_lanes(
            rows0, holds0, anchors0, held0, pivots[0], zone, rates, ground0, lanes, frames0,
            work, keep, solved0, turns0,
        )  # fmt: skip
        _leg_lanes(
            rows1, holds1, anchors1, held1, pivots[1], zone, rates, ground1, lanes, frames1,
            work, keep, solved1, turns1,
        )  # fmt: skip
        for i in range(n):
            for v in range(LANES):
                group_bits[i, v] = 0
        _capsules_lanes(
            solved, turns, m_rows, pairs, limits, group_bits, classes_only, nearest, cseg,
            cstate, clearance,
        )  # fmt: skip
        decided = 0  # lanes whose class the collisions or the IK's errors settle alone
        for v in range(LANES):
            hits, erred = 0, 0
            for i in range(n):
                if classes_only and group_bits[i, v] & _COLLIDE:
                    hits += 1
                if classes_only and (
                    solved[0, i, 9, v] > common[0] or solved[1, i, 9, v] > common[0]
                ):
                    erred += 1
            settled[0, v], settled[1, v] = hits, erred
            decided += 1 if hits > 0 or erred >= ERROR_CAP else 0
        if decided < LANES:
            _balance_lanes(
                solved, turns, m_rows, params, upper, captured, lanes[P_X], lanes[P_Y],
                lanes[P_C], lanes[P_S], frames, at_rest, walking, fps, leg, centre, mark,
                corners, mstate, away,
            )  # fmt: skip
            for i in range(n):
                for v in range(LANES):
                    group_bits[i, v] |= _BALANCE if away[i, v] > balance_limit[i] else 0
            _metrics_lanes(
                solved, turns, m_rows, ints, params, over, common, lanes[P_C], lanes[P_S],
                group_bits, heading, mstate, classes_only, counts,
            )  # fmt: skip
        for t in range(size):
            if settled[0, t] > 0:  # collided (classes only): the collisions decide
                for j in range(M_COUNT):
                    out[j, first + t] = 0.0
                out[_COLLISIONS, first + t] = settled[0, t]
            elif classes_only and settled[1, t] >= ERROR_CAP:
                for i in range(n):
                    bits[i] = group_bits[i, t]
                    if solved[0, i, 9, t] > common[0] or solved[1, i, 9, t] > common[0]:
                        bits[i] |= _IK
                _count_bits(bits, one)
                for j in range(M_COUNT):
                    out[j, first + t] = one[j]
            else:
                for j in range(M_COUNT):
                    out[j, first + t] = counts[j, t]
            out[_CLEARANCE, first + t] = clearance[t]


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


def rate_limited(kernel, angle, up, down) -> np.ndarray:
    n = angle.shape[-1]
    rows = np.ascontiguousarray(angle, dtype=float).reshape(-1, n)
    out = np.empty_like(rows)
    kernel(rows, up, down, out)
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


def leg_solve(kernel, fixed: tuple, rates, ground, path, yaw, out, turns):
    """``_leg_solve`` of a leg's (rows, hold, anchors, pivot_held, pivot, zone)
    `fixed` into `out` (10, S, N) and `turns` (27, S, N): (knee, ankle, target (3, S, N),
    shortfall (S, N), thigh, shin, foot rotations (3, 3, S, N)), views of them."""
    count, n = yaw.shape
    rows, hold, anchors, pivot_held, pivot, zone = fixed
    kernel(
        *(np.ascontiguousarray(a) for a in (rows, hold, anchors, pivot_held)),
        pivot,
        zone,
        np.ascontiguousarray(rates, dtype=float),
        np.ascontiguousarray(ground),
        path,
        np.ascontiguousarray(yaw, dtype=float),
        out,
        turns,
    )
    bones = turns.reshape((3, 3, 3, count, n))
    return out[0:3], out[3:6], out[6:9], out[9], bones[0], bones[1], bones[2]


def quality(
    kernel,
    samples,
    path: tuple,
    legs: tuple,
    fixed: tuple,
    metric: tuple,
    balance: tuple,
    classes_only,
):
    """``_quality``: the per-sample results by name (``METRICS``), (S,) each, of `samples`
    (3, S) (stretch, turn, orientation). `path` the trajectory's (start, moves, pushes,
    fractions, even); `legs` both legs' (rows, holds, anchors, pivot's held frames, pivots)
    stacked, `fixed` (zone, rates, ground (2, 3, N)), `metric` (``_metrics_lanes``' rows,
    ints, params, common, pairs, limits), `balance` (upper (3, N), judged frames, at rest,
    walking, Hof's leg, the limit (N,))."""
    out = np.empty((M_COUNT, samples.shape[1]))
    args = [samples, *path, *legs, *fixed, *metric, *balance]
    args = [np.ascontiguousarray(a) if isinstance(a, np.ndarray) else a for a in args]
    kernel(*args, bool(classes_only), out)
    return dict(zip(METRICS, out))
