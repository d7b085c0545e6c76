"""Mobility Controllers from the command line, in Blender or with the bpy wheel.

    blender -b FILE.blend -P scripts/mobility_cli.py -- SUBCOMMAND [options]
    python scripts/mobility_cli.py SUBCOMMAND --blend FILE.blend [options]

Subcommands: analyze, deform, step-to, plan-to, follow, door, root-motion, steps, coverage, steer,
batch (a folder of clips, see scripts/batch.py) (see --help of each). Common options: --object
NAME, --action NAME_OR_GLOB (the clip), --range START END (its cycle's frames), --controller
cycle|start|stop|step, --contact-height M,
--contact-speed M/S, --root-motion object|hips|root-bone (in-place clips), --json OUT.json (the
result), --save OUT.blend (the file with the new data).

Errors exit 1 with one line on stderr. A bake whose leg IK falls short of the feet's targets
(beyond the IK tolerance) is kept and saved, and exits 3 with a 'mobility: warning:' line.
"""

from __future__ import annotations

import argparse
import contextlib
import fnmatch
import glob
import importlib
import io
import json
import logging
import math
import sys
from contextlib import contextmanager
from pathlib import Path

import bpy

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT / "scripts") not in sys.path:  # `blender -P` leaves the script's folder out
    sys.path.insert(0, str(ROOT / "scripts"))
import batch  # noqa: E402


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


def prepared_armature(args, package):
    """The armature, with the clip and analysis settings the command line gives."""
    obj = pick_armature(args.object)
    if obj.type != "ARMATURE":
        raise LookupError("'%s' is a %s, not an armature" % (obj.name, obj.type.lower()))
    if args.action:
        obj.mobility.action = named_action(package, args.action)
    for name in ("contact_height", "contact_speed"):
        value = getattr(args, name)
        if value is not None:
            if not math.isfinite(value) or value < 0:
                raise ValueError("--%s must be a number >= 0" % name.replace("_", "-"))
            setattr(obj.mobility, name, value)
    if args.root_motion:
        obj.mobility.root_motion = args.root_motion.upper().replace("-", "_")
    if args.controller:
        obj.mobility.controller = args.controller.upper()
    return obj


def named_action(package, pattern: str):
    """The action called `pattern`, else the one action whose name matches it as a glob
    (``*``, ``?``, ``[...]``, case-sensitive), leaving out our results."""
    found = bpy.data.actions.get(pattern)
    if found is not None:
        return found
    result = _module(package, "blender.results").RESULT_TAG  # our results are not clips
    clips = sorted(a.name for a in bpy.data.actions if result not in a)
    matches = fnmatch.filter(clips, pattern) if glob.has_magic(pattern) else []
    if len(matches) == 1:
        return bpy.data.actions[matches[0]]
    if matches:
        raise LookupError(
            "%d actions match '%s' (%s); give one name or a narrower pattern"
            % (len(matches), pattern, ", ".join(matches))
        )
    raise LookupError(
        "no action named '%s'; the file has %s" % (pattern, ", ".join(clips) or "none")
    )


def set_range(package, obj, first: float, last: float) -> None:
    """The cycle's frames, as the user sets them in the panel: the clip's manual frame range."""
    if not all(math.isfinite(f) and f == int(f) for f in (first, last)):
        raise ValueError("--range takes two whole frame numbers")
    action = _module(package, "blender.analysis").source_action(obj)[0]
    keyed = action.curve_frame_range
    if not keyed[0] <= first < last <= keyed[1]:
        raise ValueError(
            "--range %g %g is not within '%s''s keyed frames %d-%d (START < END)"
            % (first, last, action.name, round(keyed[0]), round(keyed[1]))
        )
    action.use_frame_range = True
    for _ in range(2):  # each setter clamps against the other's current value
        action.frame_start, action.frame_end = first, last
    markers = _module(package, "blender.markers")
    if markers.AUTO_RANGE in action:  # the user's range now, not the one analysis set
        del action[markers.AUTO_RANGE]


def _module(package, name):
    return importlib.import_module(package.__name__ + "." + name)


def cmd_analyze(args, package, obj) -> dict:
    glue = _module(package, "blender.analysis")
    result = glue.analyze_object(obj, redetect=args.redetect)
    print(_module(package, "core.analysis").format_report(result))
    return result.to_dict()


def _deform_report(result) -> dict:
    x, y, theta = (float(v) for v in result.placement)
    s = result.settings
    print(result.describe())
    return {
        "action": result.action.name,
        "parameters": {
            "stretch_m": s.stretch,
            "turn_deg": math.degrees(s.turn),
            "orientation_deg": math.degrees(s.orientation),
            "keep_speed": s.keep_speed,
            "fix_feet": s.fix_feet,
            "lock_plants": s.lock_plants,
            "pivot_feet": s.pivot_feet,
            "lean": s.lean,
        },
        "end_placement": {"right_m": x, "forward_m": y, "facing_deg": math.degrees(theta)},
        "max_shortfall_m": result.max_shortfall,
        "shortfall_frames": result.shortfall_frames,
        "quality": result.quality,  # the deformation's counts (issue 24)
    }


def cmd_deform(args, package, obj) -> dict:
    deform = _module(package, "blender.deform")
    settings = deform.DeformSettings(
        stretch=args.stretch,
        turn=math.radians(args.turn),
        orientation=math.radians(args.orientation),
        keep_speed=args.keep_speed,
        fix_feet=not args.no_fix_feet,
        lock_plants=args.lock_plants,
        lean=args.lean,
        pivot_feet=not args.no_pivot_feet,
    )
    return _deform_report(deform.deform_object(obj, settings))


def target_object(name: str):
    target = bpy.data.objects.get(name)
    if target is None:
        raise LookupError("no target object named '%s'" % name)
    return target


def cmd_plan_to(args, package, obj) -> dict:
    plan = _module(package, "blender.plan")
    if args.library:
        _module(package, "blender.library").import_library(bpy.context.scene, args.library)
    if args.target:
        target = target_object(args.target)
        result = plan.plan_to_target(obj, target)
    else:
        forward, right, facing = args.placement
        result = plan.plan_to_placement(obj, (right, forward, math.radians(facing)))
    print(result.describe())
    return {
        "action": result.action.name,
        "steps": [
            {
                "controller": s.controller,
                "stretch_m": s.params[0],
                "turn_deg": math.degrees(s.params[1]),
                "orientation_deg": math.degrees(s.params[2]),
            }
            for s in result.plan.steps
        ],
        "planning_s": result.plan.seconds,
        "library_controllers": result.library_size,
        "miss_m": result.miss[0],
        "miss_deg": math.degrees(result.miss[1]),
        "max_shortfall_m": result.max_shortfall,
        "shortfall_frames": result.shortfall_frames,
    }


def cmd_follow(args, package, obj) -> dict:
    follow = _module(package, "blender.follow")
    curve = bpy.data.objects.get(args.curve)
    if curve is None:
        raise LookupError("no curve object named '%s'" % args.curve)
    result = follow.follow_curve(obj, curve)
    print(result.describe())
    print(follow.describe_bound(result.sharpest_radius))
    return {
        "action": result.action.name,
        "curve": result.curve,
        "curve_length_m": result.follow.length,
        "cycles": [
            {
                "stretch_m": s,
                "turn_deg": math.degrees(t),
                "orientation_deg": math.degrees(o),
            }
            for s, t, o in result.follow.schedule
        ],
        "planning_s": result.follow.seconds,
        "sharpest_radius_m": result.sharpest_radius,
        "mean_gap_m": result.mean_gap,
        "max_gap_m": result.max_gap,
        "departures": [follow.departure_dict(d) for d in result.departures],
        "max_shortfall_m": result.max_shortfall,
        "shortfall_frames": result.shortfall_frames,
    }


def cmd_door(args, package, obj) -> dict:
    if args.seed < 0:
        raise ValueError("--seed must be a whole number >= 0 (got %d)" % args.seed)
    objects = []
    for label in ("door", "handle", "goal"):
        name = getattr(args, label)
        found = bpy.data.objects.get(name)
        if found is None:
            raise LookupError("no %s object named '%s'" % (label, name))
        objects.append(found)
    result = _module(package, "blender.door").plan_door(obj, *objects, seed=args.seed)
    print(result.describe())
    grab, release = (result.first_frame + k for k in result.plan.hold.held)
    return {
        "action": result.action.name,
        "door_action": result.door_action.name,
        "hand": "left" if result.plan.side == "l" else "right",
        "held_frames": [grab, release],
        "cycles": [
            {"stretch_m": s, "turn_deg": math.degrees(t), "orientation_deg": math.degrees(o)}
            for s, t, o in result.plan.schedule
        ],
        "tries": result.tries,
        "walked": result.walked,
        "rejections": result.rejections,
        "preparing_s": result.prepare_seconds,
        "planning_s": result.seconds,
        "check_s": result.verify_seconds,
        "deepest_penetration_m": result.plan.depth,
    }


def cmd_root_motion(args, package, obj) -> dict:
    action = _module(package, "blender.deform").add_root_motion(obj, print_report)
    return {"action": action.name, "frames": list(action.frame_range)}


def print_report(_kind, message):
    print(message)


def cmd_step_to(args, package, obj) -> dict:
    deform = _module(package, "blender.deform")
    if args.target:
        target = target_object(args.target)
        result = deform.step_to_target(obj, target, args.keep_speed, args.go_nearest)
    else:
        forward, right, facing = args.placement
        result = deform.step_to_placement(
            obj,
            (right, forward, math.radians(facing)),
            keep_speed=args.keep_speed,
            go_nearest=args.go_nearest,
        )
    return _deform_report(result)


def cmd_steps(args, package, obj) -> dict:
    steps = _module(package, "blender.steps")
    if args.cycles is not None:
        if not args.cycles.strip():
            raise ValueError("--cycles is empty; give 'stretch,turn,orientation;...' per cycle")
        try:
            schedule = [
                tuple(float(v) for v in cycle.split(",")) for cycle in args.cycles.split(";")
            ]
        except ValueError:
            raise ValueError("--cycles wants 'stretch,turn,orientation;...' numbers") from None
        if any(len(c) != 3 for c in schedule):
            raise ValueError("--cycles wants three numbers per cycle: stretch,turn,orientation")
    else:
        schedule = [(args.stretch, args.turn, args.orientation)] * args.count
    schedule = [(s, math.radians(t), math.radians(o)) for s, t, o in schedule]
    chain = _module(package, "core.stream").ChainSettings(
        lock_plants=args.lock_plants, lean=args.lean
    )
    result = steps.generate_steps(obj, schedule, chain)
    print(result.describe())
    return {
        "action": result.action.name,
        "cycles": result.cycles,
        "frames": result.frames,
        "max_shortfall_m": result.max_shortfall,
        "shortfall_frames": result.shortfall_frames,
    }


def cmd_coverage(args, package, obj) -> dict:
    coverage = _module(package, "blender.coverage")
    request = coverage.map_request(args.cell, args.lean)
    out = {}
    for kind in args.kind:
        map_obj, cmap, paths = coverage.coverage_map(
            obj, bpy.context.scene, kind.upper(), args.out, request
        )
        print("%s: %s" % (map_obj.name, cmap.summary()))
        for path in paths.values():
            print("wrote " + str(path))
        out[kind] = {
            "object": map_obj.name,
            "files": [str(p) for p in paths.values()],
            "summary": cmap.summary(),
        }
    return out


def cmd_steer(args, package, obj) -> dict:
    steering = _module(package, "core.steering")
    settings = steering.SteerSettings(
        turn_step=math.radians(args.turn_step),
        stretch_step=args.stretch_step,
        orientation_step=math.radians(args.orientation_step),
        stay_valid=not args.no_stay_valid,
    )
    chain = _module(package, "core.stream").ChainSettings(lean=args.lean)
    result = _module(package, "blender.steer").steer_headless(
        obj, steering.parse_keys(args.keys), args.frames, settings, chain=chain
    )
    print(result.describe())
    for line in result.refusal_lines():
        print(line)
    return {
        "action": result.action.name,
        "frames": result.frames,
        "keys": result.action["mobility_keys"],
        "refused": [{"frame": f, "key": k, "reason": why} for f, k, why in result.refused],
        "max_shortfall_m": result.max_shortfall,
        "shortfall_frames": result.shortfall_frames,
    }


def placement_arguments(sub) -> None:
    where = sub.add_mutually_exclusive_group(required=True)
    where.add_argument("--target", help="object marking the placement (its +Y is the facing)")
    where.add_argument(
        "--placement",
        type=float,
        nargs=3,
        metavar=("FORWARD", "RIGHT", "FACING"),
        help="metres forward, metres right, degrees left, from where the result starts: the "
        "cycle's first frame for step-to, the character on the clip's first frame for plan-to",
    )


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mobility_cli", description="Mobility Controllers CLI")
    p.add_argument(
        "--verbose",
        action="store_true",
        help="log what the add-on does to stderr (before the command)",
    )
    sub = p.add_subparsers(dest="command", required=True)
    a = sub.add_parser("analyze", help="map the legs, find contacts, phases and the cycle")
    a.add_argument(
        "--redetect",
        action="store_true",
        help="ignore the contact markers and frame range on the action",
    )
    d = sub.add_parser("deform", help="deform the cycle and bake it into a new action")
    d.add_argument("--no-fix-feet", action="store_true", help="skip the feet IK")
    c_lock = "pin the ball of each planted foot during support (Lock Plants)"
    d.add_argument("--lock-plants", action="store_true", help=c_lock)
    d.add_argument(
        "--no-pivot-feet",
        action="store_true",
        help="keep planted feet as the plant has them where the body turns over them",
    )
    t = sub.add_parser("step-to", help="step so that the end placement lands on a target")
    placement_arguments(t)
    t.add_argument(
        "--go-nearest",
        action="store_true",
        help="bake the nearest reachable placement when the target is out of reach",
    )
    pt = sub.add_parser("plan-to", help="the fewest dark-blue steps onto a placement, baked")
    placement_arguments(pt)
    pt.add_argument(
        "--library",
        type=Path,
        help="library.json to plan over (replaces the file's scene library; its clips' "
        "armatures must be in the file); without it the scene's library, if any, else the "
        "clip's own controller",
    )
    fc = sub.add_parser("follow", help="walk along a curve in dark-blue cycles, baked")
    fc.add_argument("--curve", required=True, help="Bezier or poly curve object, from its start")
    dr = sub.add_parser("door", help="open a door and walk through it to a goal, baked")
    dr.add_argument("--door", required=True, help="hinged door mesh (origin on the hinge)")
    dr.add_argument("--handle", required=True, help="object on the door the hand takes")
    dr.add_argument("--goal", required=True, help="object beyond the door where the walk ends")
    dr.add_argument("--seed", type=int, default=1, help="seed of the random candidate paths")
    sub.add_parser("root-motion", help="bake an in-place clip's inferred travel into a new action")
    c = sub.add_parser("steps", help="chain cycles into one new action")
    c.add_argument("--count", type=int, default=4, help="cycles with the constant parameters")
    c.add_argument("--cycles", help="per-cycle 'stretch,turn,orientation;...' (m, deg, deg)")
    c.add_argument("--lock-plants", action="store_true", help=c_lock)
    m = sub.add_parser("coverage", help="coverage-quality maps, in the scene and on disk")
    m.add_argument(
        "--kind",
        nargs="+",
        default=["planar"],
        choices=["planar", "orientation", "volume"],
        help="which maps",
    )
    m.add_argument("--cell", type=float, default=0.0, help="cell size in metres (0: from the clip)")
    m.add_argument("--out", type=Path, help="folder for the .npz, .json and .png of each map")
    m.add_argument(
        "--lean",
        type=float,
        default=0.0,
        help="measure the deformations banked into their turns, 0..2 (as Deform --lean)",
    )
    w = sub.add_parser("steer", help="bake what steering with these key presses gives")
    w.add_argument("--frames", type=int, required=True, help="frames to steer")
    w.add_argument(
        "--keys",
        default="",
        help="'FRAME:KEY,...' presses after that frame; keys LEFT RIGHT UP DOWN A D",
    )
    w.add_argument("--turn-step", type=float, default=10.0, help="degrees per Left/Right press")
    w.add_argument("--stretch-step", type=float, default=0.1, help="metres per Up/Down press")
    w.add_argument("--orientation-step", type=float, default=10.0, help="degrees per A/D press")
    w.add_argument(
        "--no-stay-valid",
        action="store_true",
        help="let keys leave the dark-blue region of the clip's planar map",
    )
    for s in (d, c, w):
        s.add_argument(
            "--lean",
            type=float,
            default=0.0,
            help="bank into turns, 0..2 (0 keeps the capture, 1 is the physical lean)",
        )
    for s in (d, c):
        s.add_argument("--stretch", type=float, default=0.0, help="metres of path length added")
        s.add_argument("--turn", type=float, default=0.0, help="degrees, positive = left")
        s.add_argument("--orientation", type=float, default=0.0, help="degrees, positive = left")
    for s in (d, t):
        s.add_argument(
            "--keep-speed", action="store_true", help="scale the frame times with the path length"
        )
    for s in sub.choices.values():
        s.add_argument("--object", help="armature object (default: the active or only armature)")
        s.add_argument(
            "--action",
            metavar="NAME_OR_GLOB",
            help="the clip to use, by name or a pattern one action matches (default: the "
            "armature's assigned action)",
        )
        s.add_argument(
            "--range",
            type=float,
            nargs=2,
            metavar=("START", "END"),
            help="the cycle's first and last frame (the clip's manual frame range, as the panel "
            "sets it; default: the one Analyse chooses)",
        )
        s.add_argument(
            "--controller",
            choices=["cycle", "start", "stop", "step"],
            help="which controller of the clip to build (default: the armature's choice, else a "
            "step from rest to rest if the clip holds one, else its best gait cycle)",
        )
        s.add_argument(
            "--contact-height",
            type=float,
            help="metres above the floor a ball of the foot makes contact (default: from the leg)",
        )
        s.add_argument(
            "--contact-speed",
            type=float,
            help="m/s below which a ball of the foot makes contact (default: from the leg)",
        )
        s.add_argument(
            "--root-motion",
            choices=["object", "hips", "root-bone"],
            help="what carries an in-place clip's inferred travel (default: object)",
        )
        s.add_argument("--blend", type=Path, help="open this .blend first (bpy wheel mode)")
        s.add_argument("--json", type=Path, help="write the result as JSON here")
        s.add_argument("--save", type=Path, help="save the resulting .blend here")
    b = sub.add_parser("batch", help="analyse every clip under a folder, resumable")
    batch.add_options(b)
    b.add_argument("--jobs", type=int, default=0, help="worker processes (0: one per core)")
    p.subcommands = sub.choices  # for joined_negatives
    return p


COMMANDS = {
    "analyze": cmd_analyze,
    "deform": cmd_deform,
    "step-to": cmd_step_to,
    "root-motion": cmd_root_motion,
    "plan-to": cmd_plan_to,
    "follow": cmd_follow,
    "door": cmd_door,
    "steps": cmd_steps,
    "coverage": cmd_coverage,
    "steer": cmd_steer,
}


# Exit status of a bake that succeeded (its result printed and saved) whose legs fell short of
# their targets by more than the IK tolerance: 1 is an error, 0 a clean result.
WARNING_STATUS = 3


def joined_negatives(argv: list[str], p: argparse.ArgumentParser) -> list[str]:
    """Values that start with a minus sign kept as values (argparse takes '-1e9', '-1:UP' or
    '-Rig' for an option): `--stretch -1e9` as `--stretch=-1e9`, and each of the values of an
    option that takes several (`--placement -3 0 180`) with a space before it, which argparse
    leaves to the option and float() ignores."""
    counts = {}  # option -> how many values it takes (0: a flag, or a list of choices)
    # the subcommand: the first argument that is one (the CLI's own options, --verbose, before it)
    command = next((p.subcommands[a] for a in argv if a in p.subcommands), None)
    for action in command._actions if command else ():
        n = action.nargs
        n = 1 if n is None else n if isinstance(n, int) else 0
        counts.update(dict.fromkeys(action.option_strings, n))
    out, i = [], 0
    while i < len(argv):
        out.append(argv[i])
        n = counts.get(argv[i], 0)
        i += 1
        if n == 1 and i < len(argv) and argv[i].startswith("-") and argv[i] not in counts:
            out[-1] += "=" + argv[i]
            i += 1
            continue
        for _ in range(n if n > 1 else 0):
            if i >= len(argv) or argv[i] in counts:
                break
            out.append(" " + argv[i] if argv[i].startswith("-") else argv[i])
            i += 1
    return out


def one_line(exc: Exception) -> str:
    """The failure as one line: operator errors come as 'Error: ...' with a newline."""
    text = " ".join(str(exc).split())
    return text[len("Error: ") :] if text.startswith("Error: ") else text or type(exc).__name__


def save_results(args, result) -> list[str]:
    lines = []
    if args.save:
        args.save.parent.mkdir(parents=True, exist_ok=True)
        bpy.ops.wm.save_as_mainfile(filepath=str(args.save.resolve()), copy=True)
        lines.append("saved " + str(args.save))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2, allow_nan=False))
        lines.append("wrote " + str(args.json))
    return lines


def main(argv: list[str]) -> int:
    p = parser()
    args = p.parse_args(joined_negatives(argv, p))
    if args.verbose:  # the add-on's loggers are quiet until a handler is configured
        logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="mobility: %(message)s")
    if args.command == "batch":  # no single armature: progress is printed as it goes
        try:
            return batch.run_batch(args)
        except Exception as exc:
            print("mobility: error: %s" % one_line(exc), file=sys.stderr)
            return 1
    shown = io.StringIO()
    try:
        if args.blend:
            if not args.blend.exists():
                raise FileNotFoundError("no such .blend: %s" % args.blend)
            bpy.ops.wm.open_mainfile(filepath=str(args.blend))
        with addon_package() as package, contextlib.redirect_stdout(shown):
            obj = prepared_armature(args, package)
            if args.range:
                set_range(package, obj, *args.range)
            result = COMMANDS[args.command](args, package, obj)
            lines = save_results(args, result)
    except Exception as exc:  # one clear line for any failure, the CLI's contract
        print("mobility: error: %s" % one_line(exc), file=sys.stderr)
        return 1
    print(shown.getvalue(), end="")  # the result only once everything has succeeded
    for line in lines:
        print(line)
    if result.get("shortfall_frames"):  # baked and saved, but the feet miss their targets
        print(
            "mobility: warning: the leg IK falls short of the feet's targets by up to %.1f mm "
            "on %d frame%s; the feet float or slide there"
            % (
                1000 * result["max_shortfall_m"],
                result["shortfall_frames"],
                "" if result["shortfall_frames"] == 1 else "s",
            ),
            file=sys.stderr,
        )
        return WARNING_STATUS
    return 0


def blender_argv() -> list[str]:
    """Arguments after ``--`` inside Blender, else the script's own."""
    return sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]


if __name__ == "__main__":
    sys.exit(main(blender_argv()))
