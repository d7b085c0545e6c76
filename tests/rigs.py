"""Small synthetic leg rigs, built through bpy, for naming families and carriers."""

from __future__ import annotations

import numpy as np

# role -> (head, tail, parent role); the character faces -Y, its left is +X.
LAYOUT = {
    "root": ((0, 0, 0), (0, 0.3, 0), None),
    "hips": ((0, 0, 1.0), (0, 0, 1.1), "root"),
    "spine": ((0, 0, 1.1), (0, 0, 1.4), "hips"),
    "thigh_l": ((0.1, 0, 0.95), (0.1, -0.02, 0.5), "hips"),
    "shin_l": ((0.1, -0.02, 0.5), (0.1, 0, 0.08), "thigh_l"),
    "foot_l": ((0.1, 0, 0.08), (0.1, -0.12, 0.02), "shin_l"),
    "toe_l": ((0.1, -0.12, 0.02), (0.1, -0.2, 0.02), "foot_l"),
}
for _role in ("thigh", "shin", "foot", "toe"):
    _h, _t, _p = LAYOUT[_role + "_l"]
    LAYOUT[_role + "_r"] = ((-_h[0], *_h[1:]), (-_t[0], *_t[1:]), _p.replace("_l", "_r"))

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
        "root": "root",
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


def build_leg_rig(
    bpy,
    names: dict[str, str],
    carrier: str = "HIPS",
    frames: int = 40,
    speed: float = 1.2,
    twist_bones: bool = False,
):
    """An armature walking along -Y; `carrier` keys the travel on HIPS, ROOT_BONE or OBJECT."""
    arm = bpy.data.armatures.new("TestRig")
    obj = bpy.data.objects.new("TestRig", arm)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    edit = {}
    for role, (head, tail, parent) in LAYOUT.items():
        if role not in names:
            continue
        eb = arm.edit_bones.new(names[role])
        eb.head, eb.tail = head, tail
        eb.parent = edit.get(parent)
        edit[role] = eb
    if twist_bones:  # Rigify-style DEF-thigh.L.001 between thigh and shin
        for s in ("l", "r"):
            thigh, shin = edit["thigh_" + s], edit["shin_" + s]
            twist = arm.edit_bones.new(thigh.name + ".001")
            mid = (thigh.head + thigh.tail) / 2
            twist.head, twist.tail = mid, thigh.tail.copy()
            thigh.tail = mid
            twist.parent = thigh
            shin.parent = twist
    bpy.ops.object.mode_set(mode="OBJECT")

    action = bpy.data.actions.new("TestWalk")
    obj.animation_data_create().action = action
    for f in range(1, frames + 1):
        travel = -speed * (f - 1) / 24.0
        swing = 0.4 * np.sin(2 * np.pi * (f - 1) / 24.0)
        if carrier == "OBJECT":
            obj.location.y = travel
            obj.keyframe_insert("location", index=1, frame=f)
        else:
            pb = obj.pose.bones[names["root" if carrier == "ROOT_BONE" else "hips"]]
            # root points +Y (local y = world y); hips point up (local z = world -y).
            pb.location = (0, travel, 0) if carrier == "ROOT_BONE" else (0, 0, -travel)
            pb.keyframe_insert("location", frame=f)
        for s, sign in (("l", 1), ("r", -1)):
            pb = obj.pose.bones[names["thigh_" + s]]
            pb.rotation_mode = "XYZ"
            pb.rotation_euler = (sign * swing, 0, 0)
            pb.keyframe_insert("rotation_euler", frame=f)
    return obj
