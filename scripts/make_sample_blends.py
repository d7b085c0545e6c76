"""Build the sample .blend files from the mocap clips in /work/shared/mocap.

    python scripts/make_sample_blends.py [--out DIR] [--mocap DIR] [--only NAME ...]
    blender-4.5 -b -P scripts/make_sample_blends.py -- [--out DIR] [--mocap DIR] [--only NAME]

The files are written by Blender 4.5 LTS, the oldest version the extension supports, so that
4.5 opens them without "File written by newer Blender binary" and 5.0 reads them as any older
file. Run with another bpy (the .venv's 5.0), the script runs itself again with .venv45's
Python; inside another Blender binary it stops and says so.

Each clip becomes one armature with one action (metres, Z-up, scene fps = clip fps).
retarget_walk.blend holds the ACCAD walk baked onto a differently built, transformed rig.
door.blend holds the ACCAD walk in front of a wall with a hinged door (paper, Figure 8).
"""

import argparse
import math
import os
import re
import sys
from pathlib import Path

import bpy
from bpy_extras.anim_utils import action_get_channelbag_for_slot
from mathutils import Euler, Matrix

WRITER = (4, 5)  # the LTS: every supported version reads its files without a warning
LTS_PYTHON = Path(__file__).resolve().parent.parent / ".venv45" / "bin" / "python"


def ensure_writer():
    """Continue only on Blender 4.5; from the bpy module of another version, re-run on 4.5."""
    if tuple(bpy.app.version[:2]) == WRITER:
        return
    found = "Blender %d.%d" % tuple(bpy.app.version[:2])
    if bpy.app.binary_path or not LTS_PYTHON.exists():
        sys.exit(
            "make_sample_blends: the samples are written by Blender %d.%d LTS, this is %s; run "
            "it with Blender 4.5 or with %s (python3 scripts/dev.py test makes that environment)"
            % (*WRITER, found, LTS_PYTHON)
        )
    print("make_sample_blends: %s here; running again with %s" % (found, LTS_PYTHON), flush=True)
    os.execv(str(LTS_PYTHON), [str(LTS_PYTHON), os.path.abspath(__file__), *sys.argv[1:]])


CLIPS = {
    "accad_f1_b03_walk.bvh": "ACCAD_Walk",
    "accad_f1_b01_stand_to_walk.bvh": "ACCAD_StandToWalk",
    "accad_f1_b02_walk_to_stand.bvh": "ACCAD_WalkToStand",
    "accad_f1_b04_stand_to_walk_back.bvh": "ACCAD_StandToWalkBack",
    "accad_f1_b06_walk_back_to_stand.bvh": "ACCAD_WalkBackToStand",
    "accad_f1_b09_walk_turn_left90.bvh": "ACCAD_TurnLeft90",
    "accad_f1_b12_walk_turn_right90.bvh": "ACCAD_TurnRight90",
    "accad_f1_b22_sidestep_left.bvh": "ACCAD_SidestepLeft",
    "accad_f1_b23_sidestep_right.bvh": "ACCAD_SidestepRight",
    "cmu_02_01_walk.bvh": "CMU_Walk",
}
UNIT_SCALE = {"accad": 0.01, "cmu": 0.056444}  # file units (cm, CMU/ASF units) to metres

RETARGET_CLIP = "accad_f1_b03_walk.bvh"
RETARGET_NAME = "Retarget_Walk"
REST_FRAME = 20  # mid-stride: the target rig's rest geometry is the source's pose here
RIG_MATRIX = Matrix.LocRotScale(
    (2.0, -1.0, 0.0), Euler((0.0, 0.0, math.radians(97.0))), (1.25,) * 3
)
ROLL_OFFSET = 0.6  # radians added to the source bone's roll, so no target roll matches it
CHECK_FRAMES = (1, 60, 120, 200)
TOLERANCE = 1e-3  # metres

# Target bone: (source joint, target parent, joint at the tail; None = the source bone's tail).
RIG_BONES = {
    "hips": ("Hips", None, "Spine"),  # ToSpine is dropped
    "spine": ("Spine", "hips", "Spine1"),
    "chest": ("Spine1", "spine", "Neck"),
    "neck": ("Neck", "chest", "Head"),
    "head": ("Head", "neck", None),
}
for _s, _side in (("L", "Left"), ("R", "Right")):
    RIG_BONES |= {
        f"shoulder.{_s}": (f"{_side}Shoulder", "chest", f"{_side}Arm"),
        f"upper_arm.{_s}": (f"{_side}Arm", f"shoulder.{_s}", f"{_side}ForeArm"),
        f"forearm.{_s}": (f"{_side}ForeArm", f"upper_arm.{_s}", f"{_side}Hand"),
        f"hand.{_s}": (f"{_side}Hand", f"forearm.{_s}", None),
        f"thigh.{_s}": (f"{_side}UpLeg", "hips", f"{_side}Leg"),
        f"shin.{_s}": (f"{_side}Leg", f"thigh.{_s}", f"{_side}Foot"),
        f"foot.{_s}": (f"{_side}Foot", f"shin.{_s}", f"{_side}ToeBase"),
        f"toe.{_s}": (f"{_side}ToeBase", f"foot.{_s}", None),
    }

# Mixed on purpose, so consumers of the sample must handle every rotation mode.
ROTATION_MODES = {
    "hips": "QUATERNION",
    "thigh": "AXIS_ANGLE",
    "shin": "XYZ",
    "foot": "YXZ",
    "toe": "ZYX",
    "spine": "XZY",
    "chest": "YZX",
    "neck": "ZXY",
}
ROTATION_PATHS = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}


def parse_args():
    # Blender keeps its own options in sys.argv; the script's come after "--".
    if "--" in sys.argv:
        argv = sys.argv[sys.argv.index("--") + 1 :]
    elif bpy.app.binary_path:  # a Blender binary run without "--"
        argv = []
    else:
        argv = sys.argv[1:]
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out",
        type=Path,
        default=Path(__file__).resolve().parent.parent / "sample_blends",
        help="output directory (default: %(default)s)",
    )
    parser.add_argument(
        "--mocap",
        type=Path,
        default=Path("/work/shared/mocap"),
        help="directory of the BVH clips (default: %(default)s)",
    )
    parser.add_argument(
        "--only", nargs="+", metavar="NAME", help="make only these files (e.g. door accad_walk)"
    )
    return parser.parse_args(argv)


def snake_case(name):
    return re.sub(r"(?<=[a-z0-9])(?=[A-Z])|(?<=[a-z])(?=[0-9])", "_", name).lower()


def fcurves(obj):
    adt = obj.animation_data
    return action_get_channelbag_for_slot(adt.action, adt.action_slot).fcurves


def key_range(obj):
    ranges = [fc.range() for fc in fcurves(obj)]
    return round(min(r[0] for r in ranges)), round(max(r[1] for r in ranges))


def without_scale(matrix):
    return Matrix.LocRotScale(matrix.to_translation(), matrix.to_quaternion(), None)


def set_mode(obj, mode):
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode=mode)


def import_clip(bvh_path, name):
    """Import one BVH into an empty file; return its armature object."""
    bpy.ops.wm.read_homefile(use_empty=True)
    source = bvh_path.name.split("_")[0]
    bpy.ops.import_anim.bvh(
        filepath=str(bvh_path),
        global_scale=UNIT_SCALE[source],
        rotate_mode="NATIVE",
        axis_forward="-Z",
        axis_up="Y",
        update_scene_fps=True,
        update_scene_duration=True,
        use_fps_scale=False,
    )
    obj = bpy.context.object
    for stray in [o for o in bpy.data.objects if o != obj]:
        bpy.data.objects.remove(stray)
    obj.name = obj.data.name = name
    action = obj.animation_data.action
    action.name = name
    action["mobility_source"] = bvh_path.name
    if source == "cmu":
        # Hahne's conversion prepends a synthetic T-pose as file frame 0 (Blender frame 1).
        for fc in fcurves(obj):
            fc.keyframe_points.remove(fc.keyframe_points[0])
    scene = bpy.context.scene
    # The importer keeps the file's rounded frame time (fps_base 0.999999): snap to whole fps.
    scene.render.fps = round(scene.render.fps / scene.render.fps_base)
    scene.render.fps_base = 1.0
    scene.frame_start, scene.frame_end = key_range(obj)
    return obj


def save(path):
    path.unlink(missing_ok=True)  # else Blender keeps the old file as a .blend1 backup
    bpy.ops.wm.save_as_mainfile(filepath=str(path), compress=True)
    print(f"wrote {path} ({path.stat().st_size // 1024} KB)")


def posed_joints(src):
    """World pose matrices, heads and tails of the source joints at the current frame."""
    return {
        pb.name: (
            src.matrix_world @ pb.matrix,
            src.matrix_world @ pb.head,
            src.matrix_world @ pb.tail,
        )
        for pb in src.pose.bones
    }


def build_rig(joints):
    """Create Retarget_Rig whose world-space rest geometry is the given posed joints."""
    rig = bpy.data.objects.new("Retarget_Rig", bpy.data.armatures.new("Retarget_Rig"))
    bpy.context.scene.collection.objects.link(rig)
    rig.matrix_world = RIG_MATRIX
    to_local = RIG_MATRIX.inverted()
    set_mode(rig, "EDIT")
    bones = rig.data.edit_bones
    for name, (joint, parent, tail_joint) in RIG_BONES.items():
        eb = bones.new(name)
        eb.head = to_local @ joints[joint][1]
        eb.tail = to_local @ (joints[tail_joint][1] if tail_joint else joints[joint][2])
        eb.align_roll(to_local.to_3x3() @ joints[joint][0].col[2].xyz)
        eb.roll += ROLL_OFFSET
        if parent:
            eb.parent = bones[parent]
            eb.use_connect = (eb.head - eb.parent.tail).length < 1e-6
    set_mode(rig, "OBJECT")
    for pb in rig.pose.bones:
        pb.rotation_mode = ROTATION_MODES.get(pb.name.split(".")[0], "QUATERNION")
    return rig


def add_helper_bones(src, rig, joints):
    """Give each target bone a helper "RT_<bone>" in the source that carries its orientation.

    The helper is parented to the source bone and keeps, relative to it, the offset between the
    source bone as posed at REST_FRAME and the target bone at rest. So at REST_FRAME the helper
    sits exactly on the target's rest bone, and at every other frame it moves with the source.
    """
    helpers = {}
    for name, (joint, _parent, _tail) in RIG_BONES.items():
        target_rest = without_scale(rig.matrix_world @ rig.data.bones[name].matrix_local)
        offset = joints[joint][0].inverted() @ target_rest
        helpers[name] = (joint, src.data.bones[joint].matrix_local @ offset)
    set_mode(src, "EDIT")
    for name, (joint, matrix) in helpers.items():
        eb = src.data.edit_bones.new(f"RT_{name}")
        eb.tail = (0.0, 0.1, 0.0)  # the matrix setter keeps this length
        eb.matrix = matrix
        eb.parent = src.data.edit_bones[joint]
        eb.use_deform = False
    set_mode(src, "OBJECT")


def bake_retarget(src, rig):
    for pb in rig.pose.bones:
        # Not Copy Transforms: it would also copy the scale, undoing the rig object's scale.
        kinds = ("COPY_ROTATION", "COPY_LOCATION") if pb.parent is None else ("COPY_ROTATION",)
        for kind in kinds:
            con = pb.constraints.new(kind)
            con.target, con.subtarget = src, f"RT_{pb.name}"
            con.owner_space = con.target_space = "WORLD"
    # With only_selected=False the bake takes every selected object: select the rig alone.
    for obj in bpy.context.scene.objects:
        obj.select_set(obj == rig)
    set_mode(rig, "POSE")
    scene = bpy.context.scene
    bpy.ops.nla.bake(
        frame_start=scene.frame_start,
        frame_end=scene.frame_end,
        only_selected=False,
        visual_keying=True,
        clear_constraints=True,
        use_current_action=False,
        bake_types={"POSE"},
    )
    set_mode(rig, "OBJECT")
    action = rig.animation_data.action
    action.name = RETARGET_NAME
    action["mobility_source"] = src.animation_data.action["mobility_source"]


def check_retarget(src, rig):
    """Check the baked rotation channels; return the max bone head distance (m) to the source."""
    paths = {fc.data_path for fc in fcurves(rig)}
    for pb in rig.pose.bones:
        expected = ROTATION_PATHS.get(pb.rotation_mode, "rotation_euler")
        written = {p for p in paths if p.startswith(f'pose.bones["{pb.name}"].rotation')}
        if written != {f'pose.bones["{pb.name}"].{expected}'}:
            sys.exit(f"{pb.name} ({pb.rotation_mode}): bake wrote {sorted(written)}")
    max_error = 0.0
    for frame in CHECK_FRAMES:
        bpy.context.scene.frame_set(frame)
        for name, (joint, _parent, _tail) in RIG_BONES.items():
            target = rig.matrix_world @ rig.pose.bones[name].head
            source = src.matrix_world @ src.pose.bones[joint].head
            max_error = max(max_error, (target - source).length)
    return max_error


def make_retarget(bvh_path, out_dir):
    src = import_clip(bvh_path, CLIPS[bvh_path.name])
    scene = bpy.context.scene
    scene.frame_set(REST_FRAME)
    joints = posed_joints(src)
    rig = build_rig(joints)
    add_helper_bones(src, rig, joints)
    bake_retarget(src, rig)
    max_error = check_retarget(src, rig)
    print(f"retarget: max bone head error {max_error * 1000:.4f} mm over frames {CHECK_FRAMES}")
    if max_error > TOLERANCE:
        sys.exit(f"retarget error {max_error:.6f} m exceeds {TOLERANCE} m")
    action, armature = src.animation_data.action, src.data
    bpy.data.objects.remove(src)
    bpy.data.armatures.remove(armature)
    bpy.data.actions.remove(action)
    scene.frame_start, scene.frame_end = key_range(rig)
    scene.frame_set(scene.frame_start)  # save at the first frame, not the last one checked
    save(out_dir / f"{snake_case(RETARGET_NAME)}.blend")


# The door scene, laid out in the walker's start frame (x right, y forward, metres): the ground
# frame where the character stands on the clip's first frame, where Open Door's walk starts
# (its cycle, clip frames 189-226, carried there).
DOOR_CLIP = "accad_f1_b03_walk.bvh"
DOORWAY = (0.6, 3.2, math.radians(-25.0))  # opening centre and the wall's turn: not square
OPENING = (1.0, 2.1)  # width, height
WALL = (7.0, 2.5, 0.12)  # length, height, thickness
DOOR_PANEL = (0.98, 2.08, 0.04)  # width, height, thickness
HANDLE = (0.07, 0.06, 1.2)  # from the free edge, off the approach face, height
GOAL = (0.3, 2.5)  # beyond the doorway, in its frame


def box(verts, faces, lo, hi):
    """Append the 8 corners and 6 outward quads of an axis-aligned box."""
    base = len(verts)
    verts += [(x, y, z) for z in (lo[2], hi[2]) for y in (lo[1], hi[1]) for x in (lo[0], hi[0])]
    quads = ((0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5))
    faces += [tuple(base + i for i in q) for q in quads]


def mesh_object(name, boxes):
    verts, faces = [], []
    for lo, hi in boxes:
        box(verts, faces, lo, hi)
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def walker_start_frame(obj, frame):
    """World matrix of the walker's ground frame at `frame`: the hips on the floor, facing
    Z x (right hip - left hip)."""
    bpy.context.scene.frame_set(frame)
    head = {
        n: obj.matrix_world @ obj.pose.bones[n].head for n in ("Hips", "LeftUpLeg", "RightUpLeg")
    }
    across = head["RightUpLeg"] - head["LeftUpLeg"]
    yaw = math.atan2(across.x, -across.y)  # angle of forward = (-across.y, across.x) from +x
    return Matrix.LocRotScale(
        (head["Hips"].x, head["Hips"].y, 0.0), Euler((0, 0, yaw - math.pi / 2)), None
    )


def make_door(bvh_path, out_dir):
    """The walk in front of a wall with a doorway and a push door hinged at its left jamb (the
    door's origin on the hinge, its swing its Z rotation), a handle empty on the door and a goal
    empty beyond it."""
    walker = import_clip(bvh_path, CLIPS[bvh_path.name])
    first = key_range(walker)[0]
    start = walker_start_frame(walker, first)
    x, y, turn = DOORWAY
    doorway = start @ Matrix.LocRotScale((x, y, 0.0), Euler((0.0, 0.0, turn)), None)
    (length, height, thick), (width, top) = WALL, OPENING
    wall = mesh_object(
        "Wall",
        [
            ((-length / 2, -thick / 2, 0.0), (-width / 2, thick / 2, height)),
            ((width / 2, -thick / 2, 0.0), (length / 2, thick / 2, height)),
            ((-width / 2, -thick / 2, top), (width / 2, thick / 2, height)),
        ],
    )
    wall.matrix_world = doorway
    panel_width, panel_height, panel_thick = DOOR_PANEL
    # the hinge on the far face of the wall at the left jamb, so the door swings away (+Z)
    door = mesh_object("Door", [((0.0, -panel_thick, 0.01), (panel_width, 0.0, panel_height))])
    door.matrix_world = doorway @ Matrix.Translation((-width / 2, thick / 2, 0.0))
    handle = bpy.data.objects.new("Handle", None)
    handle.empty_display_type, handle.empty_display_size = "SPHERE", 0.04
    bpy.context.scene.collection.objects.link(handle)
    handle.parent = door
    edge, off, handle_height = HANDLE
    handle.location = (panel_width - edge, -panel_thick - off, handle_height)
    goal = bpy.data.objects.new("Goal", None)
    goal.empty_display_type, goal.empty_display_size = "SINGLE_ARROW", 0.5
    bpy.context.scene.collection.objects.link(goal)
    goal.matrix_world = doorway @ Matrix.Translation((*GOAL, 0.0))
    scene = bpy.context.scene
    scene.frame_set(first)  # the file opens with the walker where it starts
    save(out_dir / "door.blend")


def main():
    ensure_writer()
    args = parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    wanted = set(args.only or ())

    def make(stem):
        return not wanted or stem in wanted

    for file_name, name in CLIPS.items():
        if make(snake_case(name)):
            import_clip(args.mocap / file_name, name)
            save(args.out / f"{snake_case(name)}.blend")
    if make(snake_case(RETARGET_NAME)):
        make_retarget(args.mocap / RETARGET_CLIP, args.out)
    if make("door"):
        make_door(args.mocap / DOOR_CLIP, args.out)


if __name__ == "__main__":
    main()
