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


def move_travel_to(bpy, obj, carrier: str) -> None:
    """Move the hips' floor travel of the ACCAD walk onto a new ground root bone ('ROOT_BONE')
    or the armature object ('OBJECT'); the world motion stays the same."""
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
