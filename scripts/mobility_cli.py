"""Mobility Controllers from the command line, in Blender or with the bpy wheel.

    blender -b FILE.blend -P scripts/mobility_cli.py -- analyze [--object NAME] [--json OUT]
    python scripts/mobility_cli.py analyze --blend FILE.blend [--object NAME] [--json OUT]

Errors exit non-zero with one line on stderr.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from contextlib import contextmanager
from pathlib import Path

import bpy

ROOT = Path(__file__).resolve().parent.parent


@contextmanager
def addon_package():
    """The enabled Mobility package (an installed extension wins), else this repo's, registered
    for the duration (Blender 4.5 as a module hangs at exit on classes left registered)."""
    for name in bpy.context.preferences.addons.keys():  # noqa: SIM118 (bpy collection)
        if name.split(".")[-1] == "mobility_addon":
            yield importlib.import_module(name)
            return
    sys.path.insert(0, str(ROOT))
    package = importlib.import_module("mobility_addon")
    package.register()
    try:
        yield package
    finally:
        package.unregister()


def pick_armature(name: str | None):
    if name:
        obj = bpy.data.objects.get(name)
        if obj is None:
            raise LookupError(
                "no object named '%s' in %s" % (name, bpy.data.filepath or "the file")
            )
        return obj
    active = bpy.context.view_layer.objects.active
    if active is not None and active.type == "ARMATURE":
        return active
    armatures = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"]
    if len(armatures) != 1:
        raise LookupError("%d armatures in the scene; choose one with --object" % len(armatures))
    return armatures[0]


def cmd_analyze(args, package) -> dict:
    glue = importlib.import_module(package.__name__ + ".blender.analysis")
    core = importlib.import_module(package.__name__ + ".core.analysis")
    result = glue.analyze_object(pick_armature(args.object))
    print(core.format_report(result))
    return result.to_dict()


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mobility_cli", description="Mobility Controllers CLI")
    sub = p.add_subparsers(dest="command", required=True)
    a = sub.add_parser("analyze", help="map the legs and analyse the clip's ground trajectory")
    a.add_argument("--object", help="armature object (default: the active or only armature)")
    for s in sub.choices.values():
        s.add_argument("--blend", type=Path, help="open this .blend first (bpy wheel mode)")
        s.add_argument("--json", type=Path, help="write the result as JSON here")
    return p


COMMANDS = {"analyze": cmd_analyze}


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    try:
        if args.blend:
            if not args.blend.exists():
                raise FileNotFoundError("no such .blend: %s" % args.blend)
            bpy.ops.wm.open_mainfile(filepath=str(args.blend))
        with addon_package() as package:
            result = COMMANDS[args.command](args, package)
    except Exception as exc:  # one clear line for any failure, the CLI's contract
        print("mobility: error: %s" % exc, file=sys.stderr)
        return 1
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2))
        print("wrote " + str(args.json))
    return 0


def blender_argv() -> list[str]:
    """Arguments after ``--`` inside Blender, else the script's own."""
    return sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]


if __name__ == "__main__":
    sys.exit(main(blender_argv()))
