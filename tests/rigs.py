"""Rigs for the tests, made from the real ACCAD walk: its bones renamed after a naming family,
or its travel moved onto another carrier (a ground root bone, the armature object)."""

from __future__ import annotations

import numpy as np

ACCAD_ROLES = {
    "hips": "Hips",
    "spine": "Spine",
    "thigh_l": "LeftUpLeg",
    "shin_l": "LeftLeg",
    "foot_l": "LeftFoot",
    "toe_l": "LeftToeBase",
    "thigh_r": "RightUpLeg",
    "shin_r": "RightLeg",
    "foot_r": "RightFoot",
    "toe_r": "RightToeBase",
}

FAMILIES = {
    "mixamo": {
        "hips": "mixamorig:Hips",
        "spine": "mixamorig:Spine",
        "thigh": "mixamorig:{Side}UpLeg",
        "shin": "mixamorig:{Side}Leg",
        "foot": "mixamorig:{Side}Foot",
        "toe": "mixamorig:{Side}ToeBase",
    },
    "rigify_def": {
        "hips": "DEF-spine",
        "spine": "DEF-spine.001",
        "thigh": "DEF-thigh.{S}",
        "shin": "DEF-shin.{S}",
        "foot": "DEF-foot.{S}",
        "toe": "DEF-toe.{S}",
    },
    "rigify_org": {
        "hips": "ORG-spine",
        "spine": "ORG-spine.001",
        "thigh": "ORG-thigh.{S}",
        "shin": "ORG-shin.{S}",
        "foot": "ORG-foot.{S}",
        "toe": "ORG-toe.{S}",
    },
    "unreal": {
        "hips": "pelvis",
        "spine": "spine_01",
        "thigh": "thigh_{s}",
        "shin": "calf_{s}",
        "foot": "foot_{s}",
        "toe": "ball_{s}",
    },
    "dot_lr": {
        "hips": "hips",
        "spine": "spine",
        "thigh": "thigh.{S}",
        "shin": "shin.{S}",
        "foot": "foot.{S}",
        "toe": "toe.{S}",
    },
    "underscore_lr": {
        "hips": "Pelvis",
        "spine": "Spine",
        "thigh": "UpperLeg_{s}",
        "shin": "LowerLeg_{s}",
        "foot": "Foot_{s}",
        "toe": "Toe_{s}",
    },
    "left_right": {
        "hips": "Hips",
        "spine": "Chest",
        "thigh": "{Side}Thigh",
        "shin": "{Side}Shin",
        "foot": "{Side}Foot",
        "toe": "{Side}Toes",
    },
}
UNRELATED = {
    "hips": "bone_a",
    "spine": "bone_s",
    "thigh": "bone_b{S}",
    "shin": "bone_c{S}",
    "foot": "bone_d{S}",
    "toe": "bone_e{S}",
}


def family_names(family: dict) -> dict[str, str]:
    """role -> bone name for a naming family."""
    out = {}
    for role, pattern in family.items():
        if role in ("thigh", "shin", "foot", "toe"):
            for s, side in (("l", "Left"), ("r", "Right")):
                out[role + "_" + s] = pattern.format(S=s.upper(), s=s, Side=side)
        else:
            out[role] = pattern
    return out


def rename_bones(obj, names: dict[str, str]) -> None:
    """Rename the ACCAD walk's role bones to `names` (role -> name), the others to neutral
    names; Blender renames the animation channels with them."""
    bones = obj.data.bones
    originals = [b.name for b in bones]
    for i, bone in enumerate(bones):
        bone.name = "tmp_%d" % i  # frees every name first, so that swaps do not collide
    roles = {orig: role for role, orig in ACCAD_ROLES.items()}
    for i, orig in enumerate(originals):
        role = roles.get(orig)
        bones["tmp_%d" % i].name = names[role] if role in names else "extra_%02d" % i


def _fcurve(bag, path, index):
    return next(fc for fc in bag.fcurves if fc.data_path == path and fc.array_index == index)


def move_travel_to(bpy, obj, carrier: str | None) -> None:
    """Move the hips' floor travel of the ACCAD walk onto a new ground root bone ('ROOT_BONE')
    or the armature object ('OBJECT'); the world motion stays the same. None drops it: the
    walk in place."""
    from bpy_extras import anim_utils

    action = obj.animation_data.action
    bag = anim_utils.action_get_channelbag_for_slot(action, obj.animation_data.action_slot)
    hips = obj.data.bones["Hips"]
    rest = np.array(hips.matrix_local)[:3, :3]
    curves = [_fcurve(bag, 'pose.bones["Hips"].location', k) for k in range(3)]
    n = len(curves[0].keyframe_points)
    co = np.empty((3, 2 * n))
    for k, fc in enumerate(curves):
        fc.keyframe_points.foreach_get("co", co[k])
    frames, local = co[0, 0::2], co[:, 1::2].T  # (n,), (n, 3)
    world = local @ rest.T  # the hips offset in armature (= world) axes
    travel = np.zeros_like(world)
    travel[:, :2] = world[:, :2] - world[0, :2]
    new_local = (world - travel) @ rest  # rest is orthonormal: inverse = transpose
    for k, fc in enumerate(curves):
        co[k, 1::2] = new_local[:, k]
        fc.keyframe_points.foreach_set("co", co[k])
        fc.update()
    if carrier is None:
        return
    if carrier == "ROOT_BONE":
        bpy.context.view_layer.objects.active = obj
        bpy.ops.object.mode_set(mode="EDIT")
        root = obj.data.edit_bones.new("root")
        root.head, root.tail = (0, 0, 0), (0, 0.3, 0)  # along +Y: its axes are the world's
        obj.data.edit_bones["Hips"].parent = root
        bpy.ops.object.mode_set(mode="OBJECT")
        path = 'pose.bones["root"].location'
    else:
        path = "location"
    for k in range(3):
        fc = bag.fcurves.new(path, index=k)
        fc.keyframe_points.add(n)
        values = np.empty(2 * n)
        values[0::2], values[1::2] = frames, travel[:, k]
        fc.keyframe_points.foreach_set("co", values)
        fc.update()


# Rigify controls retargeted from the ACCAD walk, as a user does it: each follows an empty
# parented to a mocap bone (placed on the control with both in rest pose), then Bake Action
# with Visual Keying onto the controls, constraints cleared.
RIGIFY_TARGETS = {
    "torso": ("Hips", "COPY_TRANSFORMS"),
    "foot_ik.L": ("LeftFoot", "COPY_TRANSFORMS"),
    "foot_ik.R": ("RightFoot", "COPY_TRANSFORMS"),
    "thigh_ik.L": ("LeftUpLeg", "COPY_ROTATION"),
    "thigh_ik.R": ("RightUpLeg", "COPY_ROTATION"),
}

# The left leg in FK (IK/FK switch at 1): its FK controls follow the mocap's leg.
RIGIFY_FK_LEFT_TARGETS = {
    **{k: v for k, v in RIGIFY_TARGETS.items() if not k.endswith(".L")},
    "thigh_fk.L": ("LeftUpLeg", "COPY_ROTATION"),
    "shin_fk.L": ("LeftLeg", "COPY_ROTATION"),
    "foot_fk.L": ("LeftFoot", "COPY_ROTATION"),
}

# With Rigify's Pole Vector on, the knees follow pole controls, placed off the mocap knees.
RIGIFY_POLE_TARGETS = {
    **{k: v for k, v in RIGIFY_TARGETS.items() if not k.startswith("thigh_ik")},
    "thigh_ik_target.L": ("LeftLeg", "COPY_LOCATION"),
    "thigh_ik_target.R": ("RightLeg", "COPY_LOCATION"),
}


def _rest_world(obj, name):
    return np.array(obj.matrix_world) @ np.array(obj.data.bones[name].matrix_local)


def _facing(obj, left, right):
    across = _rest_world(obj, right)[:3, 3] - _rest_world(obj, left)[:3, 3]
    forward = np.cross([0.0, 0.0, 1.0], across)
    return np.arctan2(forward[1], forward[0])


def make_rigify(bpy):
    """A Rigify human generated from the human metarig (the metarig removed); returns the rig."""
    import addon_utils

    addon_utils.enable("rigify", default_set=True)
    bpy.ops.object.armature_human_metarig_add()
    metarig = bpy.context.active_object
    bpy.ops.pose.rigify_generate()
    rig = bpy.data.objects["rig"]
    bpy.data.objects.remove(metarig)
    for side in "LR":  # the arms swing with the body (their IK hands would stay behind)
        rig.pose.bones["upper_arm_parent." + side]["IK_FK"] = 1.0
    return rig


def retarget_walk(
    bpy, rig, mocap_blend, targets, rig_legs, mocap_legs=("LeftUpLeg", "RightUpLeg"), in_place=False
):
    """Bake the mocap clip of `mocap_blend` onto `rig`'s controls through constraints (Bake
    Action, Visual Keying, Clear Constraints); the mocap armature and empties are removed.
    `targets`: control -> (mocap bone, constraint type). The mocap is first turned and moved
    so that its rest pose (thighs `mocap_legs`) stands where the rig's (`rig_legs`) does;
    `in_place` takes its travel away first (the ACCAD walk's hips)."""
    from mathutils import Matrix

    with bpy.data.libraries.load(str(mocap_blend), link=False) as (source, loaded):
        loaded.objects = list(source.objects)
    mocap = next(o for o in loaded.objects if o.type == "ARMATURE")
    scene = bpy.context.scene
    scene.collection.objects.link(mocap)
    if in_place:
        move_travel_to(bpy, mocap, None)
    scene.render.fps = 30  # the capture's rate
    bones = dict(targets)
    turn = _facing(rig, *rig_legs) - _facing(mocap, *mocap_legs)
    mocap.matrix_world = Matrix.Rotation(turn, 4, "Z") @ mocap.matrix_world
    bpy.context.view_layer.update()
    middle = [(_rest_world(o, a)[:3, 3] + _rest_world(o, b)[:3, 3]) / 2 for o, (a, b) in (
        (rig, rig_legs), (mocap, mocap_legs))]  # fmt: skip
    shift = middle[0] - middle[1]
    mocap.matrix_world = Matrix.Translation((shift[0], shift[1], 0.0)) @ mocap.matrix_world
    mocap.data.pose_position = "REST"
    bpy.context.view_layer.update()
    empties = []
    for control, (bone, kind) in bones.items():
        empty = bpy.data.objects.new("target " + control, None)
        scene.collection.objects.link(empty)
        empty.parent, empty.parent_type, empty.parent_bone = mocap, "BONE", bone
        bpy.context.view_layer.update()
        empty.matrix_world = Matrix(_rest_world(rig, control).tolist())
        rig.pose.bones[control].constraints.new(kind).target = empty
        empties.append(empty)
    mocap.data.pose_position = "POSE"
    start, end = (int(v) for v in mocap.animation_data.action.frame_range)
    for o in scene.objects:
        o.select_set(o == rig)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="POSE")
    for pb in rig.pose.bones:
        selected = pb.name in bones
        if hasattr(pb, "select"):
            pb.select = selected
        else:
            rig.data.bones[pb.name].select = selected
    bpy.ops.nla.bake(
        frame_start=start,
        frame_end=end,
        only_selected=True,
        visual_keying=True,
        clear_constraints=True,
        bake_types={"POSE"},
    )
    bpy.ops.object.mode_set(mode="OBJECT")
    rig.animation_data.action.name = "walk"
    for o in empties + [mocap]:
        bpy.data.objects.remove(o)
    scene.frame_set(start)
    return rig.animation_data.action


IK_RIG_TARGETS = {
    "Hips": ("Hips", "COPY_TRANSFORMS"),
    "foot_ik.L": ("LeftFoot", "COPY_TRANSFORMS"),
    "foot_ik.R": ("RightFoot", "COPY_TRANSFORMS"),
    "LeftUpLeg": ("LeftUpLeg", "COPY_ROTATION"),
    "RightUpLeg": ("RightUpLeg", "COPY_ROTATION"),
}


def make_ik_rig(bpy, blend):
    """The ACCAD skeleton of `blend` made into a hand-made IK rig: a root above the hips, IK
    constraints on the shins toward unparented foot controls (at the ankles, along the feet),
    the feet turned by their controls (Copy Rotation); no animation."""
    with bpy.data.libraries.load(str(blend), link=False) as (source, loaded):
        loaded.objects = list(source.objects)
    rig = next(o for o in loaded.objects if o.type == "ARMATURE")
    bpy.context.scene.collection.objects.link(rig)
    rig.name = rig.data.name = "ik_rig"
    rig.animation_data_clear()
    for pb in rig.pose.bones:
        pb.matrix_basis.identity()
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    edit = rig.data.edit_bones
    root = edit.new("root")
    root.head, root.tail = (0.0, 0.0, 0.0), (0.0, 0.3, 0.0)
    root.use_deform = False
    edit["Hips"].parent = root
    for side in ("Left", "Right"):
        foot = edit[side + "Foot"]
        control = edit.new("foot_ik." + side[0])
        control.head, control.tail, control.roll = foot.head, foot.tail, foot.roll
        control.use_deform = False
    bpy.ops.object.mode_set(mode="OBJECT")
    for side in ("Left", "Right"):
        ik = rig.pose.bones[side + "Leg"].constraints.new("IK")
        ik.target, ik.subtarget, ik.chain_count = rig, "foot_ik." + side[0], 2
        turn = rig.pose.bones[side + "Foot"].constraints.new("COPY_ROTATION")
        turn.target, turn.subtarget = rig, "foot_ik." + side[0]
    return rig
