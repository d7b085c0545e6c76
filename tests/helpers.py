"""Helpers shared by the tests: paths, the installed extension's modules, Blender's own pose,
synthetic skeletons and the support-drift measure. Tests import them from here, never from
each other.
"""

from __future__ import annotations

import importlib
import struct
import subprocess
import sys
import zlib
from pathlib import Path
from types import SimpleNamespace

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "sample_blends"
# the shared takes beside the checkout, or beside the folder of worktrees
MOCAP = next(
    (p for p in (ROOT.parent / "shared" / "mocap", ROOT.parent.parent / "shared" / "mocap")
     if p.is_dir()),
    ROOT.parent / "shared" / "mocap",
)  # fmt: skip
for _path in (ROOT, ROOT / "scripts"):
    if str(_path) not in sys.path:
        sys.path.insert(0, str(_path))

SAMPLE_BLENDS = sorted(p.name for p in SAMPLES.glob("*.blend"))
FOOT_BONES = {"l": ("LeftFoot", "LeftToeBase"), "r": ("RightFoot", "RightToeBase")}


def submodule(addon, name: str):
    """A module of the installed extension, e.g. ``submodule(addon, 'core.clip')``."""
    return importlib.import_module(addon.__name__ + "." + name)


def open_sample(bpy, name: str):
    """Open a sample blend; returns its armature object, made active."""
    bpy.ops.wm.open_mainfile(filepath=str(SAMPLES / name))
    obj = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    bpy.context.view_layer.objects.active = obj
    return obj


def append_armature(bpy, name: str):
    """Append the armature of a sample blend (with its clip) into the open file; returns it."""
    with bpy.data.libraries.load(str(SAMPLES / name), link=False) as (source, loaded):
        loaded.objects = list(source.objects)
    armatures = [o for o in loaded.objects if o.type == "ARMATURE"]
    for o in armatures:
        bpy.context.scene.collection.objects.link(o)
    return armatures[0]


def obj_action(obj):
    """(action, slot) assigned to an object."""
    ad = obj.animation_data
    return ad.action, ad.action_slot


def evaluated_world(bpy, obj, frames, names=None):
    """Blender's own evaluated world matrices (F, B, 4, 4) of `names` (default: all bones)."""
    names = names or [b.name for b in obj.data.bones]
    out = np.empty((len(frames), len(names), 4, 4))
    bpy.context.view_layer.update()  # a just-assigned action is not evaluated before this
    for k, f in enumerate(frames):
        bpy.context.scene.frame_set(int(f), subframe=float(f) % 1.0)
        mw = np.array(obj.matrix_world)
        for b, n in enumerate(names):
            out[k, b] = mw @ np.array(obj.pose.bones[n].matrix)
    return out


def core(name: str):
    """A module of this repository's core (``mobility_addon.core.<name>``); needs no bpy."""
    return importlib.import_module("mobility_addon.core." + name)


def read_sample(addon, sample, blend):
    """(clip, world matrices, bone map) of a sample blend, through the installed extension."""
    obj = sample(blend)
    clip = submodule(addon, "blender.rig").read_clip(obj, *obj_action(obj))
    world = submodule(addon, "core.clip").forward_kinematics(clip)
    bone_map = submodule(addon, "core.bonemap").resolve_bone_map(clip.skeleton, world, obj.name)
    return clip, world, bone_map


# A minimal legged skeleton, posed directly by world matrices (all bones axis-aligned, Y forward).
BALL_OFFSETS = {
    "toe": (0, 0, 0),
    "foot": (0, -0.15, 0),  # the foot bone's tail, 0.15 m along its Y axis, is the ball
    "shin": (0, -0.15, 0.5),
    "thigh": (0, -0.15, 0.95),
}


def skeleton(with_toes=True):
    names, parents = ["hips"], [-1]
    for side in ("l", "r"):
        for role in ("thigh", "shin", "foot", "toe")[: 4 if with_toes else 3]:
            parents.append(0 if role == "thigh" else len(names) - 1)
            names.append(role + "_" + side)
    return core("clip").Skeleton(
        names=tuple(names),
        parents=np.array(parents),
        rest=np.tile(np.eye(4), (len(names), 1, 1)),
        rotation_modes=("QUATERNION",) * len(names),
    )


def posed_world(sk, balls, lift=0.0):
    """World matrices (N, B, 4, 4) with the balls of the feet at (N, 3) positions per side."""
    up = np.array([0, 0, lift])
    world = np.tile(np.eye(4), (len(balls["l"]), len(sk.names), 1, 1))
    for side in ("l", "r"):
        for role, offset in BALL_OFFSETS.items():
            if role + "_" + side in sk.names:
                world[:, sk.index(role + "_" + side), :3, 3] = balls[side] + offset + up
    world[:, 0, :3, 3] = (balls["l"] + balls["r"]) / 2 + [0, -0.15, 1.0] + up
    return world


def bone_map(sk):
    return {b: b for b in sk.names}


def source_snapshot(action):
    curves = {}
    for fc in action.layers[0].strips[0].channelbags[0].fcurves:
        co = np.empty(2 * len(fc.keyframe_points))
        fc.keyframe_points.foreach_get("co", co)
        curves[(fc.data_path, fc.array_index)] = co
    return curves, sorted((m.name, m.frame) for m in action.pose_markers), tuple(action.frame_range)


def assert_unchanged(before, action):
    after = source_snapshot(action)
    assert before[1:] == after[1:]
    assert before[0].keys() == after[0].keys()
    for key, co in before[0].items():
        np.testing.assert_array_equal(co, after[0][key])


def pose_of(bpy, obj, action, frames):
    obj.animation_data.action = action
    obj.animation_data.action_slot = action.slots[0]
    return evaluated_world(bpy, obj, frames)


def contact_intervals(action, first):
    out = {}
    for side in "lr":
        starts = sorted(m.frame for m in action.pose_markers if m.name == side.upper() + "_contact")
        ends = sorted(m.frame for m in action.pose_markers if m.name == side.upper() + "_release")
        out[side] = [(a - first, b - first) for a, b in zip(starts, ends)]
    return out


def yaw(v):
    return np.arctan2(v[..., 1], v[..., 0])


def support_drift(src, out, names, intervals, shortfall):
    """Worst horizontal slide of a planted ball beyond the source's own: during a contact the
    deformed ball must move as the source ball did, turned by the foot's yaw change."""
    worst = 0.0
    for side, found in intervals.items():
        foot, toe = (names.index(n) for n in FOOT_BONES[side])
        for a, b in found:
            ok = [i for i in range(a, b + 1) if shortfall[side][i] < 1e-3]
            if len(ok) < 2:
                continue
            r = ok[0]
            turn = yaw(out[r, toe, :2, 3] - out[r, foot, :2, 3]) - yaw(
                src[r, toe, :2, 3] - src[r, foot, :2, 3]
            )
            c, s = np.cos(turn), np.sin(turn)
            d = src[ok, toe, :2, 3] - src[r, toe, :2, 3]
            expected = out[r, toe, :2, 3] + np.stack(
                [c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]], -1
            )
            worst = max(worst, np.linalg.norm(out[ok, toe, :2, 3] - expected, axis=-1).max())
    return worst


def face_values(mesh, name):
    """A map mesh's face attribute as a numpy array of its type."""
    attr = mesh.attributes[name]
    kind = {"BOOLEAN": bool, "INT": np.int32, "FLOAT": np.float32}[attr.data_type]
    out = np.empty(len(attr.data), dtype=kind)
    attr.data.foreach_get("value", out)
    return out


def read_png(data: bytes) -> np.ndarray:
    """Decode the PNGs the add-on writes (8-bit RGBA, filter 0), checking every chunk's CRC."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG file"
    pos, idat, size = 8, b"", None
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        tag, body = data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + length]
        (crc,) = struct.unpack(">I", data[pos + 8 + length : pos + 12 + length])
        assert zlib.crc32(tag + body) == crc, "PNG chunk %r is corrupt" % tag
        if tag == b"IHDR":
            size = struct.unpack(">IIBBBBB", body)
        elif tag == b"IDAT":
            idat += body
        pos += 12 + length
    w, h, depth, colour = size[:4]
    assert depth == 8 and colour == 6, "only 8-bit RGBA PNGs are written"
    raw = np.frombuffer(zlib.decompress(idat), dtype=np.uint8).reshape(h, 1 + 4 * w)
    assert not raw[:, 0].any(), "only unfiltered PNGs are written"
    return raw[:, 1:].reshape(h, w, 4).copy()


CLI = ROOT / "scripts" / "mobility_cli.py"


def run_cli(*args):
    """Run the CLI in bpy-wheel mode; a clean run must print none of Blender's own errors."""
    proc = subprocess.run(
        [sys.executable, str(CLI), *args], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    if proc.returncode == 0:
        lines = (proc.stdout + proc.stderr).splitlines()
        assert [line for line in lines if line.startswith("Error:")] == [], args[0]
        assert [line for line in lines if "newer Blender" in line] == [], args[0]
    return proc


# --- a synthetic controller for the planners ------------------------------------------------

# the dark-blue box of walk_steps: stretch (m), turn and orientation (rad, within +-)
STRETCH, TURN, ORIENTATION = (-0.5, 0.3), np.radians(35), np.radians(20)


def walk_steps(name="walk", length=1.3, frames=38):
    """A StepSet of a straight walk cycle whose dark-blue region is a box of parameters, and
    its trajectory shape (the exact forward map: ``deform.end_placement(shape, *params)``)."""
    deform, planner = core("deform"), core("planner")
    t = np.linspace(0, length, frames + 1)
    traj = core("trajectory").GroundTrajectory(
        xy=np.stack([np.zeros_like(t), t], -1), theta=np.zeros(frames + 1)
    )
    shape = deform.TrajectoryShape.of(traj)
    grid = np.meshgrid(
        np.linspace(*STRETCH, 9),
        np.linspace(-TURN, TURN, 15),
        np.linspace(-ORIENTATION, ORIENTATION, 5),
    )
    params = np.stack([g.ravel() for g in grid], -1)

    def valid_many(p):
        s, phi, psi = np.asarray(p, dtype=float).reshape(-1, 3).T
        return (
            (STRETCH[0] - 1e-9 <= s)
            & (s <= STRETCH[1] + 1e-9)
            & (np.abs(phi) <= TURN + 1e-9)
            & (np.abs(psi) <= ORIENTATION + 1e-9)
        )

    def solve(target, guess=None):
        sol = deform.solve_placement(shape, target, resolution=241)
        return np.array([sol.stretch, sol.turn, sol.orientation]) if sol.reachable else None

    return planner.StepSet(
        name=name,
        params=params,
        moves=deform.end_placement(shape, *params.T),
        solve=solve,
        valid_many=valid_many,
        scale=np.array([length, TURN, ORIENTATION]),
    ), shape


# a curve with a 0.5 m-radius hairpin (start frame): x = 0 up to y = 3, a half circle about
# (-0.5, 3) turning left, x = -1 back down to y = 0; the hairpin's middle is this far along it
HAIRPIN_MIDDLE = 3.0 + 0.25 * np.pi


def hairpin():
    lead = np.stack([np.zeros(30), np.linspace(0.0, 3.0, 30)], -1)
    a = np.linspace(0.0, np.pi, 40)[1:]
    bend = np.stack([0.5 * np.cos(a) - 0.5, 3.0 + 0.5 * np.sin(a)], -1)
    back = np.stack([np.full(30, -1.0), np.linspace(3.0, 0.0, 30)], -1)[1:]
    return np.concatenate([lead, bend, back])


def hairpin_gap(xy):
    """Distance of a floor point from ``hairpin()``'s curve, from its geometry."""
    arc = abs(np.hypot(xy[0] + 0.5, xy[1] - 3.0) - 0.5) if xy[1] >= 3.0 else np.inf
    legs = [np.hypot(x - xy[0], max(xy[1] - 3.0, 0.0, -xy[1])) for x in (0.0, -1.0)]
    return min(arc, *legs)


# --- independent oracles ------------------------------------------------------------------

MIRROR = np.diag([-1.0, 1.0, 1.0, 1.0])  # the reflection x -> -x


def mirrored_clip(clip):
    """The clip reflected in the plane x = 0 of its world: every matrix of its FK (object,
    rest, basis) conjugated by the reflection, so that its world matrices are exactly
    ``MIRROR @ world @ MIRROR`` (proper rotations; positions mirrored). Conjugating a rotation
    about an axis u by the reflection gives the rotation about the mirrored axis by the opposite
    angle: Euler (x, y, z) -> (x, -y, -z); quaternion (w, x, y, z) and axis-angle (a, x, y, z)
    -> (w, x, -y, -z). The bones keep their names: pair it with ``mirrored_bone_map``."""
    from dataclasses import replace

    sk = clip.skeleton
    rotation = clip.rotation.copy()
    for b, mode in enumerate(sk.rotation_modes):
        flip = [2, 3] if mode in ("QUATERNION", "AXIS_ANGLE") else [1, 2]
        rotation[:, b, flip] *= -1.0
    location = clip.location * [-1.0, 1.0, 1.0]
    return replace(
        clip,
        name=clip.name + " mirrored",
        skeleton=replace(sk, rest=MIRROR @ sk.rest @ MIRROR),
        location=location,
        rotation=rotation,
        object_matrix=MIRROR @ clip.object_matrix @ MIRROR,
    )


def mirrored_bone_map(bone_map):
    """Left and right roles swapped: the mirrored left leg is the bones of the right one."""
    swap = {"_l": "_r", "_r": "_l"}
    return {
        (role[:-2] + swap[role[-2:]] if role[-2:] in swap else role): name
        for role, name in bone_map.items()
    }


def ground_frame(world, hips, thigh_l, thigh_r):
    """(position, forward, right) on the floor of world matrices (B, 4, 4) by the design's
    definition: the hips projected on the floor, forward = Z x (right hip - left hip).
    Independent of the add-on's trajectory code."""
    across = world[thigh_r, :2, 3] - world[thigh_l, :2, 3]
    forward = np.array([-across[1], across[0]]) / np.linalg.norm(across)
    return world[hips, :2, 3], forward, np.array([forward[1], -forward[0]])


def ground_placement(start, end, hips, thigh_l, thigh_r):
    """Placement (right, forward, turn) of the ground frame of world matrices `end` (B, 4, 4)
    in that of `start`, both from ``ground_frame``; turn > 0 is to the left."""
    origin, forward, right = ground_frame(start, hips, thigh_l, thigh_r)
    position, end_forward, _ = ground_frame(end, hips, thigh_l, thigh_r)
    d = position - origin
    cross = forward[0] * end_forward[1] - forward[1] * end_forward[0]
    return np.array([d @ right, d @ forward, np.arctan2(cross, forward @ end_forward)])


def evaluated_placement(bpy, obj, first, last, bone_map):
    """The end placement of frames first..last from Blender's own evaluated pose."""
    names = [bone_map[r] for r in ("hips", "thigh_l", "thigh_r")]
    start, end = evaluated_world(bpy, obj, [first, last], names)
    return ground_placement(start, end, 0, 1, 2)


def use_action(obj, action):
    obj.animation_data.action = action
    obj.animation_data.action_slot = action.slots[0]


def local_rotations(world, parents):
    """Each bone's rotation relative to its parent (F, B, 3, 3), scale removed."""
    rot = world[..., :3, :3] / np.linalg.norm(world[..., :3, :3], axis=-2, keepdims=True)
    rel = rot.copy()
    has = parents >= 0
    rel[:, has] = np.swapaxes(rot[:, parents[has]], -1, -2) @ rot[:, has]
    return rel


def frame_angles(rot):
    """Rotation angle from each frame to the next, per bone (F - 1, B)."""
    rel = np.swapaxes(rot[:-1], -1, -2) @ rot[1:]
    return np.arccos(np.clip((np.trace(rel, axis1=-2, axis2=-1) - 1) / 2, -1, 1))


def foot_slide(ball, src_ball, intervals, n, yaw=None, src_yaw=None):
    """Per contact of the chain, how far the ball slides beyond the source ball's own motion at
    the same cycle frames (sum of the excess of each frame's horizontal step), and the same
    for the foot's yaw. Chain frame t is cycle frame t mod (n - 1)."""
    cycle = np.arange(len(ball)) % (n - 1)
    src_step = np.linalg.norm(np.diff(src_ball[:, :2], axis=0), axis=-1)
    src_turn = np.abs(np.angle(np.exp(1j * np.diff(src_yaw))))
    i = cycle[:-1]
    return excess_slide(ball, yaw, src_step[i], src_turn[i], intervals)


def excess_slide(ball, yaw, src_step, src_turn, intervals):
    """(worst slide, worst twist) of a chain's ball (T, 3) and foot yaw (T,) over its contact
    intervals beyond the source's own per-step motion (src_step, src_turn: (T - 1,), the
    source's step from the frame before each chain frame's to its own)."""
    worst_slide = worst_twist = 0.0
    step = np.linalg.norm(np.diff(ball[:, :2], axis=0), axis=-1)
    turn = np.abs(np.angle(np.exp(1j * np.diff(yaw))))
    for a, b in intervals:
        frames = np.arange(a, b)  # steps a -> a + 1 ... b - 1 -> b
        worst_slide = max(worst_slide, np.maximum(step[frames] - src_step[frames], 0).sum())
        worst_twist = max(worst_twist, np.maximum(turn[frames] - src_turn[frames], 0).sum())
    return worst_slide, worst_twist


def planted_heading_beyond(bpy, addon, obj, action, frames):
    """On Blender's pose of a chained result: how far (rad) a planted foot's heading against the
    pelvis (the ankle-to-ball line against the facing of the thigh heads, on the floor) goes
    outside the capture's own range over its contact frames, worst over both feet (issue 24:
    feet pivot on the ball, so the heading stays in range however the body turns)."""
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    names = [b.name for b in obj.data.bones]
    bone_map = controller.analysis.bone_map
    chain = evaluated_world(bpy, obj, frames, names)
    use_action(obj, action["mobility_source_action"])
    source = evaluated_world(bpy, obj, controller.clip.frames, names)
    use_action(obj, action)
    thighs = [names.index(bone_map["thigh_" + s]) for s in "lr"]
    hips = names.index(bone_map["hips"])

    def heading(world, side):
        f, t = names.index(bone_map["foot_" + side]), names.index(bone_map["toe_" + side])
        facing = np.array([ground_frame(w, hips, *thighs)[1] for w in world])
        return yaw(world[:, t, :2, 3] - world[:, f, :2, 3]) - yaw(facing)

    worst = 0.0
    found = contact_intervals(action, frames[0])
    for side in "lr":
        own = heading(source, side)[
            np.concatenate([np.arange(a, b + 1) for a, b in controller.contacts.intervals[side]])
        ]
        centre = np.angle(np.exp(1j * own).mean())
        spread = np.angle(np.exp(1j * (own - centre)))
        got = heading(chain, side)
        for a, b in found[side]:
            off = np.angle(np.exp(1j * (got[a : b + 1] - centre)))
            worst = max(worst, float(np.max(np.maximum(off - spread.max(), spread.min() - off))))
    return worst


def foot_yaw(world, foot, toe):
    d = world[:, toe, :2, 3] - world[:, foot, :2, 3]
    return np.unwrap(np.arctan2(d[:, 1], d[:, 0]))


def heel_lift(world, foot, toe):
    """(T,) how far the heel is lifted (rad): the ankle-to-ball line's pitch below the floor."""
    d = world[:, toe, :3, 3] - world[:, foot, :3, 3]
    return np.arctan2(-d[:, 2], np.hypot(d[:, 0], d[:, 1]))


def sequence_measures(bpy, obj, action, frames):
    """On Blender's pose of a result chaining several controllers (its ``mobility_sequence``:
    per cycle, the armature, clip and frames it came from): the worst slide and twist of a
    planted ball beyond its own capture's, the frames of every join, the chain's pose, and the
    heel where it is lifted most beyond its capture's own highest on contact frames (the
    quality's measure: (the chain's lift on a contact frame, the capture's highest lift on the
    contact frames of that frame's cycle, both rad, and that chain frame's index). Each
    cycle's source is that armature's own evaluated pose of its clip, its contacts its action's
    markers."""
    names = [b.name for b in obj.data.bones]
    chain = evaluated_world(bpy, obj, frames, names)  # before any source is played
    before, after, joins = [], [], []  # per chain step t -> t + 1: its source's step
    highest = {side: [] for side in FOOT_BONES}  # per chain step: its cycle's capture's lift
    for cycle in action["mobility_sequence"]:
        first, last = cycle["frames"]
        source = bpy.data.objects[cycle["armature"]]
        playing = source.animation_data.action  # the result itself, on the baked armature
        clip = bpy.data.actions[cycle["action"]]
        use_action(source, clip)
        world = evaluated_world(bpy, source, np.arange(first, last + 1), names)
        use_action(source, playing)
        before.append(world[:-1])
        after.append(world[1:])
        joins.append(sum(len(b) for b in before))  # the chain frame the cycle ends on
        for side, (foot, toe) in FOOT_BONES.items():
            on = np.zeros(len(world), bool)
            for a, b in contact_intervals(clip, first)[side]:
                on[max(int(a), 0) : max(int(b) + 1, 0)] = True
            lift = heel_lift(world, names.index(foot), names.index(toe))
            highest[side].append(np.full(len(world) - 1, lift[on].max(initial=-np.inf)))
    before, after, joins = np.concatenate(before), np.concatenate(after), joins[:-1]
    assert len(before) == len(chain) - 1, "the sequence does not cover the chain's frames"
    found = contact_intervals(action, frames[0])
    slides, twists, heels = [], [], [(-np.inf, 0.0, 0)]
    for side, (foot, toe) in FOOT_BONES.items():
        f, t = names.index(foot), names.index(toe)
        src_step = np.linalg.norm(after[:, t, :2, 3] - before[:, t, :2, 3], axis=-1)
        src_turn = np.abs(np.angle(np.exp(1j * (foot_yaw(after, f, t) - foot_yaw(before, f, t)))))
        s, w = excess_slide(
            chain[:, t, :3, 3], foot_yaw(chain, f, t), src_step, src_turn, found[side]
        )
        slides.append(s)
        twists.append(w)
        lift, own = heel_lift(chain, f, t)[1:], np.concatenate(highest[side])  # frames 1..T-1
        planted = np.zeros(len(lift), bool)
        for a, b in found[side]:
            planted[max(int(a), 1) - 1 : max(int(b), 0)] = True  # chain frames max(a, 1) .. b
        planted &= np.isfinite(own)  # (a cycle whose capture never plants that foot: no bound)
        if planted.any():
            k = int(np.argmax(np.where(planted, lift - own, -np.inf)))
            heels.append((lift[k], own[k], k + 1))
    return max(slides), max(twists), joins, chain, max(heels, key=lambda h: h[0] - h[1])


def chain_measures(bpy, addon, obj, action, frames):
    """On Blender's pose of a chained result: the worst slide and twist of a planted ball beyond
    the capture's own, the worst pop at a join, the chain's pose and its controller."""
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    n = controller.frame_count
    names = [b.name for b in obj.data.bones]
    parents = np.array([names.index(b.parent.name) if b.parent else -1 for b in obj.data.bones])
    chain = evaluated_world(bpy, obj, frames, names)
    use_action(obj, action["mobility_source_action"])
    source = evaluated_world(bpy, obj, controller.clip.frames, names)
    use_action(obj, action)
    found = contact_intervals(action, frames[0])
    slides, twists = [], []
    bone_map = controller.analysis.bone_map  # (any rig's names)
    for side in ("l", "r"):
        f, t = names.index(bone_map["foot_" + side]), names.index(bone_map["toe_" + side])
        s, w = foot_slide(
            chain[:, t, :3, 3],
            source[:, t, :3, 3],
            found[side],
            n,
            foot_yaw(chain, f, t),
            foot_yaw(source, f, t),
        )
        slides.append(s)
        twists.append(w)
    # pops: at every join, no bone turns faster than anywhere in the source cycle (+ margin)
    src_max = frame_angles(local_rotations(source, parents)).max(axis=0)
    steps = frame_angles(local_rotations(chain, parents))
    joins = np.arange(n - 1, len(frames) - 1, n - 1)
    around = np.unique(np.clip(np.concatenate([joins - 1, joins]), 0, len(steps) - 1))
    pop = (steps[around] - src_max).max()
    return max(slides), max(twists), pop, chain, controller


def pose_placement(bpy, addon, obj, frame, start):
    """(x right, y forward, facing) of Blender's pose at `frame` in the ground frame `start`:
    the hips on the floor, facing from the thigh heads, as the add-on defines the trajectory."""
    m = obj.mobility.bone_map
    pose = evaluated_world(bpy, obj, [frame], [m.hips, m.thigh_l, m.thigh_r])[0, :, :3, 3]
    trajectory = submodule(addon, "core.trajectory")
    yaw = trajectory.facing_yaw(pose[1][None], pose[2][None])[0]
    g = trajectory.ground_matrices(pose[0][None, :2], np.array([yaw]))[0]
    rel = np.linalg.inv(start) @ g
    return np.array([rel[0, 3], rel[1, 3], np.arctan2(rel[1, 0], rel[0, 0])])


def sequential_follow(follow, points, steps, lookahead=None):
    """(schedule, placements, reached) of ``follow.follow_path`` as it was first written, each
    cycle's validity checked on its own before the next: the reference its optimistic walk
    (full steps solved ahead, checked together; halvings solved ahead every way they may go,
    checked together) must reproduce exactly. `follow` is the module
    (``core.follow`` of this repository or of the installed extension)."""
    curve, gait = follow.Polyline(points), follow.Gait.of(steps)
    stride = float(lookahead) if lookahead else gait.stride
    longest = max(gait.longest, stride)

    def curve_goal(at):
        return np.array([*curve.at(at), curve.heading(at) - gait.travel])

    state = np.zeros(3)
    arc, _ = curve.project(state[:2], 0.0, stride)
    schedule, placements = [], [state]
    for _ in range(int(2 * curve.length / gait.shortest) + 8):
        remaining = curve.length - arc
        if remaining < gait.shortest / 2:
            break
        left = max(int(np.ceil(remaining / longest)), round(remaining / stride), 1)
        step = remaining / left
        params = None
        lengths = np.linspace(step, gait.shortest, follow.SHORTER)
        for length in lengths if step > gait.shortest else [step]:
            wanted = follow.relative(state, curve_goal(arc + length))
            solved = steps.solve(wanted, np.array(schedule[-1]) if schedule else None)
            if solved is not None and steps.valid(solved):
                params, move = solved, wanted
                break
            if solved is not None and gait.turns[0] <= solved[1] <= gait.turns[1]:
                break
        if params is None:
            wanted = follow.relative(state, curve_goal(arc + step))
            params, move = _sequential_closest_step(follow, steps, wanted, gait)
        state = follow.compose(state, move)
        schedule.append(tuple(float(v) for v in params))
        placements.append(state)
        ahead, _ = curve.project(state[:2], arc, arc + 2 * longest)
        if ahead - arc < 1e-3 and left == 1:
            break
        arc = ahead
    return np.array(schedule), np.array(placements), arc


def _sequential_closest_step(follow, steps, wanted, gait):
    """``follow._Closest`` halving one step at a time, each checked on its own."""

    def dark_blue(goal, guess=None):
        params = steps.solve(goal, guess)
        return params if params is not None and steps.valid(params) else None

    def toward(near, params, far):
        best, low, high = (params, near), 0.0, 1.0
        for _ in range(follow.SEARCH_STEPS):
            mid = (low + high) / 2
            goal = follow.compose(near, mid * follow.relative(near, far))
            solved = dark_blue(goal, best[0])
            if solved is None:
                high = mid
            else:
                low, best = mid, (solved, goal)
        return best

    x, y = wanted[:2]
    arc = np.array([x, y, 2 * (np.arctan2(-x, y) - gait.travel)])
    params = dark_blue(arc)
    if params is not None:
        return toward(arc, params, wanted)
    moves = steps.moves
    heading = np.abs(np.angle(np.exp(1j * (moves[:, 2] - wanted[2]))))
    k = int(np.argmin(np.hypot(*(moves[:, :2] - wanted[:2]).T) + gait.stride * heading / np.pi))
    return toward(moves[k], steps.params[k], wanted)


# --- stand-ins for Blender's UI, for driving modal operators and overlays headless ---------


def stand_in_gpu(drawn):
    """Stand-ins for the gpu module (no GPU in the background) recording what is drawn."""

    class Shader:
        def __init__(self):
            self.uniforms = {}

        def uniform_float(self, name, value):
            self.uniforms[name] = value

    class Batch:
        def __init__(self, kind, points):
            self.kind, self.points = kind, points

        def draw(self, shader):
            drawn.append((self.kind, len(self.points), dict(shader.uniforms)))

    shader = Shader()
    gpu = SimpleNamespace(
        shader=SimpleNamespace(from_builtin=lambda name: shader),
        state=SimpleNamespace(
            viewport_get=lambda: (0, 0, 800, 600),
            blend_set=lambda mode: None,
            depth_test_set=lambda mode: None,
        ),
    )
    batch = SimpleNamespace(batch_for_shader=lambda sh, kind, data: Batch(kind, data["pos"]))
    return gpu, SimpleNamespace(batch=batch), batch


class WindowManager:
    def __init__(self):
        self.timers = []

    def event_timer_add(self, interval, window=None):
        timer = SimpleNamespace(interval=interval, window=window, removed=False)
        self.timers.append(timer)
        return timer

    def event_timer_remove(self, timer):
        timer.removed = True


class Area:
    type = "VIEW_3D"

    def __init__(self):
        self.headers = []

    def header_text_set(self, text):
        self.headers.append(text)


class Workspace:
    def __init__(self):
        self.texts = []

    def status_text_set(self, text):
        self.texts.append(text)


def stand_in_context(bpy):
    return SimpleNamespace(
        window_manager=WindowManager(),
        workspace=Workspace(),
        area=Area(),
        screen=None,
        window=None,
        scene=bpy.context.scene,
        active_object=bpy.context.active_object,
    )


def event(kind, value="NOTHING", **mods):
    return SimpleNamespace(type=kind, value=value, **({"ctrl": False, "alt": False} | mods))


def press(kind, repeat=False):
    return event(kind, "PRESS", is_repeat=repeat)


def place_target(bpy, origin, placement, name="Goal"):
    """An Empty at `placement` (x right, y forward, facing) of the ground frame `origin`."""
    target = bpy.data.objects.get(name)
    if target is None:
        target = bpy.data.objects.new(name, None)
        bpy.context.scene.collection.objects.link(target)
    x, y, facing = placement
    world = origin @ np.array([x, y, 0.0, 1.0])
    target.location = (world[0], world[1], 0.0)
    target.rotation_euler = (0.0, 0.0, np.arctan2(origin[1, 0], origin[0, 0]) + facing)
    bpy.context.view_layer.update()
    return target


# numpy's float64 ufuncs whose SIMD loops (AVX-512) give way to scalar ones, an ulp apart,
# where the output might overlap a strided input's span (``core.rotations.steady_arctan2``)
HEAP_SENSITIVE = (
    "tan",
    "arcsin",
    "arccos",
    "arctan",
    "arctan2",
    "exp",
    "log",
    "expm1",
    "log1p",
    "cbrt",
    "sinh",
    "cosh",
    "arcsinh",
    "arctanh",
    "exp2",
    "log2",
    "log10",
    "power",
)


def watch_heap_sensitive(monkeypatch) -> list[tuple]:
    """Wraps numpy's ``HEAP_SENSITIVE`` ufuncs (``np.<name>`` and numpy.lib's, for the test) with a
    check that records each ndarray input with gaps between its elements (more than one
    element): (name, shape, strides, the innermost caller in the add-on's core, file:line). Such
    an input's result depends on where the allocator puts the output, not on the inputs."""
    import traceback

    found = []

    def where() -> str:
        for frame in reversed(traceback.extract_stack()[:-2]):
            parts = Path(frame.filename).parts
            if len(parts) > 1 and parts[-2] == "core":
                return "%s:%d" % (parts[-1], frame.lineno)
        return "?"

    def checked(name, ufunc):
        def call(*args, **kwargs):
            for a in args[:2]:
                if isinstance(a, np.ndarray) and a.size > 1:
                    span = sum((n - 1) * abs(st) for n, st in zip(a.shape, a.strides))
                    if span + a.itemsize != a.nbytes:
                        found.append((name, a.shape, a.strides, where()))
            return ufunc(*args, **kwargs)

        return call

    # numpy's own functions call them too (``np.angle``: arctan2 on a complex array's imag and
    # real, strided views), by their modules' names
    modules = [np] + [m for n, m in sorted(sys.modules.items()) if n.startswith("numpy.lib.")]
    for name in HEAP_SENSITIVE:
        ufunc = getattr(np, name)
        wrapped = checked(name, ufunc)
        for module in modules:
            if getattr(module, name, None) is ufunc:
                monkeypatch.setattr(module, name, wrapped)
    return found
