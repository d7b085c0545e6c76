"""The main job on a sample, as a user would run it: build the extension, install and enable
it, open a sample blend headless, then analyse the clip, deform and bake it, chain steps, and
paint the planar and orientation coverage maps; everything goes to one output folder.

    python scripts/demo.py [--blend sample_blends/accad_walk.blend] [--out out/]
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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--blend", type=Path, default=ROOT / "sample_blends" / "accad_walk.blend")
    parser.add_argument("--out", type=Path, default=ROOT / "out", help="output folder")
    args = parser.parse_args(argv)
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)

    zip_path = build_extension.build(ROOT / "dist")
    package = install_extension.install(zip_path)
    print("installed and enabled %s from %s" % (package.__name__, zip_path.name))
    try:
        run(package, args.blend, out)
    finally:
        install_extension.disable(package)
    return 0


def run(package, blend: Path, out: Path) -> None:
    def module(name):
        return importlib.import_module(package.__name__ + "." + name)

    def say(_kind, text):
        print(text)

    bpy.ops.wm.open_mainfile(filepath=str(blend))
    armature = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    bpy.context.view_layer.objects.active = armature
    name = blend.stem

    analysis = module("blender.analysis").analyze_object(armature, report=say)
    (out / (name + "_analysis.json")).write_text(json.dumps(analysis.to_dict(), indent=2))

    deform = module("blender.deform")
    settings = deform.DeformSettings(
        stretch=0.15, turn=math.radians(30), orientation=math.radians(-10)
    )
    deform.deform_object(armature, settings, report=say)
    module("blender.steps").generate_steps(armature, [(0.0, math.radians(20), 0.0)] * 6, report=say)

    coverage = module("blender.coverage")
    for kind in ("PLANAR", "ORIENTATION"):
        map_obj, _, paths = coverage.coverage_map(
            armature, bpy.context.scene, kind, out, report=say
        )
        render = out / ("%s_%s_scene.png" % (name, kind.lower()))
        render_map.render_map(bpy.context.scene, map_obj, render)
        for path in (*paths.values(), render):
            print("wrote " + str(path))

    result = out / (name + "_mobility.blend")
    bpy.ops.wm.save_as_mainfile(filepath=str(result), copy=True)
    print("wrote %s\nall results are in %s" % (result, out))


if __name__ == "__main__":
    sys.exit(main())
