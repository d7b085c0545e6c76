"""The main job on a sample, as a user would run it: build the extension, install and enable
it, open a sample blend headless, then analyse the clip, deform and bake it, chain steps, and
paint the planar and orientation coverage maps; everything goes to one output folder.

    python scripts/demo.py [--blend sample_blends/accad_walk.blend] [--out out/]
    python3 scripts/dev.py demo [--lts] [...]    # the same in .venv (5.0) or .venv45 (4.5 LTS)

Besides the files a user looks at, <clip>_results.json holds the numbers to compare between
Blender versions: the Blender version, each baked action's end placement as computed and as
Blender evaluates the baked keys, and each map's class counts. ``--steps N``, ``--maps KIND...``
and ``--no-render`` make a shorter job (the tests use them).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
from pathlib import Path

import build_extension
import install_extension  # sets Blender's user folder aside before bpy loads
import render_map
from install_extension import bpy

ROOT = Path(__file__).resolve().parent.parent
STOP_STEP = ROOT / "sample_blends" / "accad_walk_to_stand.blend"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--blend", type=Path, default=ROOT / "sample_blends" / "accad_walk.blend")
    parser.add_argument("--out", type=Path, default=ROOT / "out", help="output folder")
    parser.add_argument("--dist", type=Path, default=ROOT / "dist", help="where the zip goes")
    parser.add_argument("--steps", type=int, default=6, help="turning cycles to chain")
    parser.add_argument(
        "--maps",
        nargs="+",
        default=["planar", "orientation"],
        choices=["planar", "orientation"],
        help="coverage maps to paint",
    )
    parser.add_argument("--no-render", action="store_true", help="skip the Workbench renders")
    args = parser.parse_args(argv)
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)

    zip_path = build_extension.build(args.dist)
    with render_map.quiet_blender():
        package = install_extension.install(zip_path)
    print("installed and enabled %s from %s" % (package.__name__, zip_path.name))
    try:
        run(package, args.blend, out, args.steps, args.maps, not args.no_render)
    finally:
        install_extension.disable(package)
    return 0


def baked_end(armature, action, bone: str) -> dict:
    """Where Blender's own evaluation of the baked keys puts `bone` at the action's last frame:
    world location (m) and world rotation matrix."""
    scene = bpy.context.scene
    armature.animation_data.action = action
    scene.frame_set(round(action.frame_range[1]))
    world = armature.matrix_world @ armature.pose.bones[bone].matrix
    return {
        "action": action.name,
        "frame": scene.frame_current,
        "location_m": list(world.translation),
        "rotation": [list(row) for row in world.to_3x3()],
    }


def run(package, blend: Path, out: Path, steps=6, maps=("planar", "orientation"), render=True):
    def module(name):
        return importlib.import_module(package.__name__ + "." + name)

    def say(_kind, text):
        print(text)

    with render_map.quiet_blender():
        bpy.ops.wm.open_mainfile(filepath=str(blend))
    armature = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    bpy.context.view_layer.objects.active = armature
    name = blend.stem

    analysis = module("blender.analysis").analyze_object(armature, report=say)
    (out / (name + "_analysis.json")).write_text(json.dumps(analysis.to_dict(), indent=2))
    results = {"blender": bpy.app.version_string, "blend": blend.name}

    deform = module("blender.deform")
    settings = deform.DeformSettings(
        stretch=0.15, turn=math.radians(30), orientation=math.radians(-10)
    )
    deformed = deform.deform_object(armature, settings, report=say)
    chained = module("blender.steps").generate_steps(
        armature, [(0.0, math.radians(20), 0.0)] * steps, report=say
    )
    x, y, theta = (float(v) for v in deformed.placement)
    results["deform"] = {
        "placement": {"right_m": x, "forward_m": y, "facing_deg": math.degrees(theta)},
        "max_shortfall_m": deformed.max_shortfall,
        "baked_end": baked_end(armature, deformed.action, analysis.carrier_bone),
    }
    results["steps"] = {
        "cycles": chained.cycles,
        "frames": chained.frames,
        "max_shortfall_m": chained.max_shortfall,
        "baked_end": baked_end(armature, chained.action, analysis.carrier_bone),
    }
    bpy.context.scene.frame_set(bpy.context.scene.frame_start)

    coverage = module("blender.coverage")
    results["maps"] = {}
    for kind in (k.upper() for k in maps):
        map_obj, cmap, paths = coverage.coverage_map(
            armature, bpy.context.scene, kind, out, report=say
        )
        results["maps"][kind.lower()] = {
            "summary": cmap.summary(),
            "files": {ext: path.name for ext, path in paths.items()},
        }
        written = list(paths.values())
        if render:
            written.append(out / ("%s_%s_scene.png" % (name, kind.lower())))
            render_map.render_map(bpy.context.scene, map_obj, written[-1])
        for path in written:
            print("wrote " + str(path))

    result = out / (name + "_mobility.blend")
    with render_map.quiet_blender():
        bpy.ops.wm.save_as_mainfile(filepath=str(result), copy=True)
    print("wrote " + str(result))
    if "orientation" in maps and STOP_STEP.exists():
        # beside the walk's: a stop step, whose final orientation is what it is for (issue 24)
        results["stop_step_orientation"] = stop_step_orientation(module, out, render, say)
    (out / (name + "_results.json")).write_text(json.dumps(results, indent=2))
    print("all results are in %s" % out)


def stop_step_orientation(module, out: Path, render: bool, say) -> dict:
    """The orientation map of the sample walk's stop step (a walk to a stand), files and a
    render as the walk's."""
    with render_map.quiet_blender():
        bpy.ops.wm.open_mainfile(filepath=str(STOP_STEP))
    armature = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    bpy.context.view_layer.objects.active = armature
    armature.mobility.controller = "STOP"
    module("blender.analysis").analyze_object(armature, report=say)
    map_obj, cmap, paths = module("blender.coverage").coverage_map(
        armature, bpy.context.scene, "ORIENTATION", out, report=say
    )
    written = list(paths.values())
    if render:
        written.append(out / (STOP_STEP.stem + "_stop_orientation_scene.png"))
        render_map.render_map(bpy.context.scene, map_obj, written[-1])
    for path in written:
        print("wrote " + str(path))
    return {"summary": cmap.summary(), "files": {ext: p.name for ext, p in paths.items()}}


if __name__ == "__main__":
    sys.exit(main())
