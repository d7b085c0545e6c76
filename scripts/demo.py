"""The main job on a sample, as a user would run it: build the extension, install and enable it,
open a sample blend headless, analyse its clip and print the report.

    python scripts/demo.py [--blend sample_blends/accad_walk.blend] [--out out/]
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path

import build_extension
import install_extension  # sets Blender's user folder aside before bpy loads
from install_extension import bpy

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--blend", type=Path, default=ROOT / "sample_blends" / "accad_walk.blend")
    parser.add_argument("--out", type=Path, default=ROOT / "out", help="output folder")
    args = parser.parse_args(argv)

    zip_path = build_extension.build(ROOT / "dist")
    package = install_extension.install(zip_path)
    print("installed and enabled %s from %s" % (package.__name__, zip_path.name))

    bpy.ops.wm.open_mainfile(filepath=str(args.blend))
    armature = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    bpy.context.view_layer.objects.active = armature
    analysis = importlib.import_module(package.__name__ + ".blender.analysis")
    result = analysis.analyze_object(armature, report=lambda _kind, text: print(text))

    args.out.mkdir(parents=True, exist_ok=True)
    report = args.out / (args.blend.stem + "_analysis.json")
    report.write_text(json.dumps(result.to_dict(), indent=2))
    print("wrote " + str(report))
    install_extension.disable(package)
    return 0


if __name__ == "__main__":
    sys.exit(main())
