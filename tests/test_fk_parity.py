"""FK in core reproduces Blender's evaluated pose on every bone, every frame, every sample."""

import numpy as np
import pytest
from helpers import SAMPLE_BLENDS, obj_action, submodule

MOVED = ((1.5, -2.0, 0.3), (0.2, -0.1, 2.4), 1.7)  # location, Euler XYZ, uniform scale


def blender_world(bpy, obj, frames, names):
    out = np.empty((len(frames), len(names), 4, 4))
    for k, f in enumerate(frames):
        bpy.context.scene.frame_set(int(f))
        mw = obj.matrix_world
        for b, n in enumerate(names):
            out[k, b] = np.array(mw @ obj.pose.bones[n].matrix)
    return out


def unit_columns(m):
    return m[..., :3, :3] / np.linalg.norm(m[..., :3, :3], axis=-2, keepdims=True)


@pytest.mark.parametrize("moved", [False, True], ids=["as-is", "moved-rotated-scaled"])
@pytest.mark.parametrize("blend", SAMPLE_BLENDS)
def test_fk_matches_blender(addon, sample, bpy, blend, moved):
    rig = submodule(addon, "blender.rig")
    clip_mod = submodule(addon, "core.clip")
    rotations = submodule(addon, "core.rotations")
    obj = sample(blend)
    if moved:
        obj.location, obj.rotation_euler, obj.scale = MOVED[0], MOVED[1], (MOVED[2],) * 3
        bpy.context.view_layer.update()
    clip = rig.read_clip(obj, *obj_action(obj))
    world = clip_mod.forward_kinematics(clip)
    expected = blender_world(bpy, obj, clip.frames, clip.skeleton.names)

    pos_err = np.abs(world[..., :3, 3] - expected[..., :3, 3]).max()
    rot_err = rotations.rotation_angle_between(unit_columns(world), unit_columns(expected)).max()
    scale_err = np.abs(
        np.linalg.norm(world[..., :3, :3], axis=-2) - np.linalg.norm(expected[..., :3, :3], axis=-2)
    ).max()
    assert pos_err < 1e-5, "max position error %.3g m" % pos_err
    assert rot_err < 1e-4, "max rotation error %.3g rad" % rot_err
    assert scale_err < 1e-5
