"""Benchmark the deformation + feet IK against Blender's own IK constraints, on one clip.

    .venv/bin/python scripts/bench_deform.py [--blend sample_blends/accad_walk.blend]
        [--samples 4096] [--chunk 256] [--blender-samples 8] [--bake-only] [--json OUT.json]

Measures, on the analysed cycle: one full deform + IK + bake, the first on the clip (the
controller built), a second one with other parameters (the controller kept) and one with the
same parameters again (their quality counts kept), each split into controller build, pose,
judging its quality, bake (goal: a second one under 15 ms); the batched cost per parameter
sample of the full pose and of the legs-only route that coverage maps use; and Blender's route
(root F-curves rewritten, IK constraints evaluated frame by frame) on a subset of the same
samples. With numba
importable the compiled kernels judge the result's quality (compiled once into the per-user
cache the batch uses, before anything is timed); the first line says which route ran.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
import tracemalloc
from dataclasses import replace
from pathlib import Path

import bpy
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import batch  # noqa: E402 (the kernels' start, as the batch workers do)

import mobility_addon  # noqa: E402 (this repo's package, registered below)
from mobility_addon.blender import compat, keys, rig  # noqa: E402
from mobility_addon.blender.analysis import build_controller, forget_controllers  # noqa: E402
from mobility_addon.blender.deform import DeformSettings, deform_object, quality_counts  # noqa: E402
from mobility_addon.core import kernels  # noqa: E402
from mobility_addon.core.legs import enforce_leg  # noqa: E402

DEG = np.pi / 180
BAKE_SETTINGS = DeformSettings(stretch=0.2, turn=30 * DEG, orientation=-15 * DEG, fix_feet=True)
GOAL_MS = 15.0  # a second Deform on the same clip (issue 29)
REACHED = 1e-6  # m; below this shortfall our target is reachable, so Blender's IK must hit it


def median_seconds(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bake_timings(obj, repeats: int) -> dict:
    """The median deform + IK + bake of a first Deform on the clip (the controller built, as
    after an edit of the clip), of a second one with other parameters (the controller kept,
    ``analysis.build_controller``: the slider moved) and of one with the same parameters again
    (their quality counts kept too: an option toggled, the redo panel), each split into
    controller build, pose, judging the pose's quality (``deform.quality_counts``, which keeps
    the counts) and bake (then a deform from the built controller minus the pose alone, so the
    split follows deform_object as is). Every timed Deform but "again"
    has parameters of its own, so nothing judged before is reused."""
    fresh = iter(range(1, 10**6))

    def moved():  # the bench's settings with a stretch no Deform has had yet
        return replace(BAKE_SETTINGS, stretch=BAKE_SETTINGS.stretch + 1e-4 * next(fresh))

    out = {}
    for label in ("first", "second", "again"):
        total, cpu, split = [], [], {"build": [], "pose": [], "judge": [], "bake": []}
        for _ in range(repeats):
            if label == "first":
                forget_controllers()
            s = moved()
            if label != "first":
                deform_object(obj, s if label == "again" else moved())  # the controller kept
            t0, c0 = time.perf_counter(), time.thread_time()
            deform_object(obj, s)
            total.append(time.perf_counter() - t0)
            cpu.append(time.thread_time() - c0)
            if label == "first":
                forget_controllers()
            elif label == "second":
                s = moved()
            t0 = time.perf_counter()
            built = build_controller(obj)
            t1 = time.perf_counter()
            pose = built.controller.pose(s.stretch, s.turn, s.orientation, fix_feet=s.fix_feet)
            t2 = time.perf_counter()
            quality_counts(built.controller, s, pose)
            t3 = time.perf_counter()
            deform_object(obj, s, built=built)  # its counts kept by the line before
            t4 = time.perf_counter()
            for key, dt in zip(split, (t1 - t0, t2 - t1, t3 - t2, t4 - t3 - (t2 - t1))):
                split[key].append(dt)
        out[label] = {
            "total_s": statistics.median(total),
            "cpu_s": statistics.median(cpu),  # this thread's: what a busy machine leaves out
            **{key + "_s": statistics.median(v) for key, v in split.items()},
        }
    return out


def sample_parameters(controller, count: int, seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    stretch = rng.uniform(-0.3, 0.3, count) * controller.path_length
    turn, orientation = rng.uniform(-45 * DEG, 45 * DEG, (2, count))
    return stretch, turn, orientation


def enforce_legs(controller, delta) -> list:
    return [
        enforce_leg(
            controller.world,
            delta,
            ch,
            controller.anchors[ch.side],
            controller.phases.weights[ch.side],
        )
        for ch in controller.chains
    ]


def full_pose_route(controller, params, chunk: int) -> np.ndarray:
    """Every bone's deformed pose with the feet fixed; only the shortfalls are kept, as a
    coverage map would, so memory stays at one chunk's working set."""
    shortfall = np.empty((len(params[0]), controller.frame_count, 2))
    for a in range(0, len(params[0]), chunk):
        part = slice(a, a + chunk)
        shortfall[part] = controller.pose(*(p[part] for p in params)).shortfall
    return shortfall


def legs_only_route(controller, params, chunk: int) -> np.ndarray:
    """Ground deltas and the two leg IKs only: what quality and coverage maps need."""
    shortfall = np.empty((len(params[0]), controller.frame_count, 2))
    for a in range(0, len(params[0]), chunk):
        part = slice(a, a + chunk)
        delta, _ = controller.deltas(*(p[part] for p in params))
        for k, leg in enumerate(enforce_legs(controller, delta)):
            shortfall[part, :, k] = leg.shortfall
    return shortfall


def batch_timings(route, controller, params, chunk: int, repeats: int) -> dict:
    seconds = median_seconds(lambda: route(controller, params, chunk), repeats)
    tracemalloc.start()  # a separate pass: tracing slows allocations down
    route(controller, params, chunk)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    per_sample = 1e6 * seconds / len(params[0])
    return {
        "total_s": seconds,
        "per_sample_us": per_sample,
        "per_sample_frame_us": per_sample / controller.frame_count,
        "peak_mb": peak / 2**20,
        "chunk": chunk,
    }


def key_buffer(frames: np.ndarray, values: np.ndarray) -> np.ndarray:
    co = np.empty(2 * len(frames), dtype=np.float32)
    co[0::2], co[1::2] = frames, values
    return co


def blender_route(obj, controller, params, count: int) -> dict:
    """Blender's route per sample: the deformed carrier keys written into the action, IK target
    empties keyed to our plant targets, every cycle frame evaluated with two IK constraints
    (chain_count=2 on each shin), the hips and feet read in world space.

    Timed per sample: rewriting the carrier's and the targets' F-curves, frame_set of each frame
    (the depsgraph solves the constraints), reading the bones. Not timed: building the controller,
    computing the deformed carrier channels and plant targets (our numpy code, batched above),
    and the one-off setup (the result action, the empties, the constraints). The median over
    samples is kept.
    """
    scene = bpy.context.scene
    names = controller.clip.skeleton.names
    frames = controller.clip.frames
    subset = tuple(p[:count] for p in params)
    delta, _ = controller.deltas(*subset)
    targets = [leg.target for leg in enforce_legs(controller, delta)]  # (count, N, 3) per leg
    # frames where our IK fully holds the foot (weight 1) on a target it reaches
    held = np.stack([controller.phases.weights[ch.side] == 1.0 for ch in controller.chains], -1)
    reached = (controller.pose(*subset).shortfall < REACHED) & held  # (count, N, 2)

    # a result action with the carrier keyed on every cycle frame, the other channels copied
    deform_object(obj, DeformSettings(fix_feet=False))
    bag = compat.ensure_channelbag(obj.animation_data.action, obj.animation_data.action_slot)
    carrier = controller.analysis.carrier_bone
    if not carrier:
        raise SystemExit("bench_deform: Blender's route needs a bone carrier, not the object")
    b = names.index(carrier)
    base = 'pose.bones["%s"].' % bpy.utils.escape_identifier(carrier)
    rot_prop = rig.rotation_property(obj.pose.bones[carrier].rotation_mode)
    carrier_curves = [  # (F-curve, channel of Controller.bone_channels, index)
        (fc, channel, k)
        for prop, channel in (("location", "location"), (rot_prop, "rotation"))
        for k in range(4)
        if (fc := bag.fcurves.find(base + prop, index=k)) is not None
    ]

    empties = []
    for chain, target in zip(controller.chains, targets):
        empty = bpy.data.objects.new("bench_ik_target_" + chain.side, None)
        scene.collection.objects.link(empty)
        action, slot = compat.new_action_for(empty, empty.name)
        target_bag = compat.ensure_channelbag(action, slot)
        empties.append(
            [
                keys.write_fcurve(target_bag, "location", k, frames, target[0, :, k])
                for k in range(3)
            ]
        )
        ik = obj.pose.bones[names[chain.shin]].constraints.new("IK")
        ik.target, ik.chain_count = empty, 2

    writes = []  # per sample: (F-curve, key buffer) pairs, prepared outside the timing
    hips = np.empty((count, len(frames), 3))
    for j in range(count):
        pose = controller.pose(*(p[j] for p in subset), fix_feet=False)
        channels = controller.bone_channels(pose.world, pose.object_matrix, [b])[b]
        hips[j] = pose.world[:, b, :3, 3]
        sample = [
            (fc, key_buffer(frames, channels[channel][:, k])) for fc, channel, k in carrier_curves
        ]
        for curves, target in zip(empties, targets):
            sample += [(fc, key_buffer(frames, target[j, :, k])) for k, fc in enumerate(curves)]
        writes.append(sample)

    bones = [obj.pose.bones[carrier]] + [obj.pose.bones[names[ch.foot]] for ch in controller.chains]
    read = np.empty((count, len(frames), len(bones), 3))
    seconds = []
    for j, sample in enumerate(writes):
        t0 = time.perf_counter()
        for fc, co in sample:
            fc.keyframe_points.foreach_set("co", co)
            fc.update()
        for i, f in enumerate(frames):
            scene.frame_set(int(f), subframe=float(f) % 1.0)
            mw = obj.matrix_world
            read[j, i] = [mw @ pb.head for pb in bones]
        seconds.append(time.perf_counter() - t0)

    # the checks that Blender really evaluated the rewritten keys and solved the constraints
    feet = read[:, :, 1:]
    ankle_error = np.linalg.norm(feet - np.stack(targets, axis=2), axis=-1)[reached]
    return {
        "samples": count,
        "per_sample_us": 1e6 * statistics.median(seconds),
        "hips_error_mm": 1000 * float(np.linalg.norm(read[:, :, 0] - hips, axis=-1).max()),
        "ankle_error_mm": 1000 * float(ankle_error.max()),
        "reached_share": float(reached.mean()),
    }


def pick_armature(name: str | None):
    if name:
        return bpy.data.objects[name]
    active = bpy.context.view_layer.objects.active
    if active is not None and active.type == "ARMATURE":
        return active
    return next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")


def run(args) -> dict:
    bpy.ops.wm.open_mainfile(filepath=str(args.blend))
    obj = pick_armature(args.object)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.mobility.analyze_clip()
    controller = build_controller(obj).controller
    params = sample_parameters(controller, args.samples, args.seed)

    bakes = bake_timings(obj, args.repeats)
    if args.bake_only:
        full = legs = blender = None
    else:
        full = batch_timings(full_pose_route, controller, params, args.chunk, args.repeats)
        legs = batch_timings(legs_only_route, controller, params, args.chunk, args.repeats)
        blender = blender_route(obj, controller, params, min(args.blender_samples, args.samples))
    return {
        "machine": {
            "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
            "bpy": bpy.app.version_string,
            "numpy": np.__version__,
            "route": kernels.status(),
        },
        "clip": {
            "blend": str(args.blend),
            "object": obj.name,
            "frames": [float(controller.clip.frames[0]), float(controller.clip.frames[-1])],
            "frame_count": controller.frame_count,
            "bones": len(controller.clip.skeleton.names),
            "path_length_m": controller.path_length,
        },
        "bake": bakes,
        "samples": args.samples,
        "seed": args.seed,
        "full_pose": full,
        "legs_only": legs,
        "blender": blender,
        **(
            {
                "blender_per_sample_us": blender["per_sample_us"],
                "ratio_full_pose": blender["per_sample_us"] / full["per_sample_us"],
                "ratio_legs_only": blender["per_sample_us"] / legs["per_sample_us"],
            }
            if blender
            else {}
        ),
    }


def print_table(r: dict) -> None:
    m, c, b = r["machine"], r["clip"], r["blender"]
    print(
        "bench_deform: %d CPUs, Python %s, bpy %s, numpy %s; %s"
        % (m["cpu_count"], m["python"], m["bpy"], m["numpy"], m["route"])
    )
    print(
        "clip %s (%s): cycle frames %g-%g (%d), %d bones, path %.3f m"
        % (
            c["object"],
            Path(c["blend"]).name,
            *c["frames"],
            c["frame_count"],
            c["bones"],
            c["path_length_m"],
        )
    )
    print("\n1. deform + IK + bake, median:")
    for label, x in r["bake"].items():
        ms = [1000 * x[k] for k in ("total_s", "cpu_s", "build_s", "pose_s", "judge_s", "bake_s")]
        print(
            "   %-6s Deform on the clip: %5.1f ms (%.1f ms CPU; build %.1f, pose %.1f, judge %.1f, "
            "bake %.1f)%s"
            % (
                label,
                *ms,
                ("; %s the %.0f ms goal" % ("under" if ms[0] < GOAL_MS else "OVER", GOAL_MS))
                if label == "second"
                else "",
            )
        )
    if b is None:
        return
    print(
        "\n2. %d samples, seed %d        total s   us/sample   us/frame   peak MB  chunk"
        % (r["samples"], r["seed"])
    )
    for label, key in (("full pose (all bones)", "full_pose"), ("legs only", "legs_only")):
        x = r[key]
        print(
            "   %-26s %8.3f %11.1f %10.2f %9.1f %6d"
            % (
                label,
                x["total_s"],
                x["per_sample_us"],
                x["per_sample_frame_us"],
                x["peak_mb"],
                x["chunk"],
            )
        )
    print(
        "\n3. Blender IK constraints, %d samples: %.0f us/sample (%.0f us/frame)"
        % (b["samples"], b["per_sample_us"], b["per_sample_us"] / c["frame_count"])
    )
    print(
        "   ratio Blender / ours: %.0fx full pose, %.0fx legs only"
        % (r["ratio_full_pose"], r["ratio_legs_only"])
    )
    print(
        "   check: hips off by %.3f mm; ankles off target by %.3f mm on the %.0f%% held frames"
        % (b["hips_error_mm"], b["ankle_error_mm"], 100 * b["reached_share"])
    )


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="bench_deform", description=__doc__.splitlines()[0])
    p.add_argument("--blend", type=Path, default=ROOT / "sample_blends" / "accad_walk.blend")
    p.add_argument("--object", help="armature object (default: the active or first armature)")
    p.add_argument("--samples", type=int, default=4096, help="parameter samples of the batch")
    p.add_argument("--chunk", type=int, default=256, help="samples per call (bounds memory)")
    p.add_argument("--blender-samples", type=int, default=8, help="samples through Blender's IK")
    p.add_argument("--repeats", type=int, default=5, help="runs per timing; the median is kept")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--bake-only", action="store_true", help="time part 1 only")
    p.add_argument("--json", type=Path, help="write the results as JSON here")
    return p.parse_args(argv)


def main(argv: list[str]) -> int:
    args = parse_args(argv)
    batch.start_kernels()  # compiled (or loaded from the cache) before anything is timed
    mobility_addon.register()
    try:  # Blender 4.5 as a module hangs at exit on classes left registered
        results = run(args)
    finally:
        mobility_addon.unregister()
    print_table(results)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2))
        print("wrote " + str(args.json))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
