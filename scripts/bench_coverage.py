"""Benchmark the coverage-quality maps against Blender's own route, on the ACCAD walk cycle.

    .venv/bin/python scripts/bench_coverage.py [--blend sample_blends/accad_walk.blend]
        [--samples 64] [--cells 32] [--blender-samples 4] [--repeats 3] [--blender-repeats 3]
        [--json OUT.json] [--per-sample-only]

Measures, on the analysed cycle: a planar map of 64 x 64 (stretch, turn) samples; an orientation
map of 32 x 32 cells x 151 orientations (-75..75 degrees); a volume of 9 planar layers (-60..60
degrees); the cost per sample of the metrics by the legs-only route; peak Python memory
(tracemalloc, a separate pass); and Blender's route on a few of the same samples: the
root F-curves rewritten, IK constraints on the shins (chain of 2, influence keyed to the IK
weights) with target empties keyed to our plant targets, every cycle frame evaluated by the
depsgraph (scene.frame_set), then the IK shortfalls and the same capsule tests on Blender's
evaluated bone positions.

Per sample on one thread: the CPU time of this thread (``time.thread_time``) of
``QualityModel.measure`` (and ``measure_classes``, what orientation maps take) over the planar
map's samples in the model's chunks, the least of ``--repeats`` (at least 5) runs, per route:
no threads, no rasterising, no other process's time, so it moves least with the machine's
load. ``--per-sample-only`` prints just that (no maps, no Blender route).

Every time is the least over its repeats, in wall time and in the process's CPU time (all its
threads: the maps' two and Blender's own), so the ratio to Blender's route (both measured in
this run) moves little with the machine's load; the goals are printed on both.

Each map is timed twice when numba is importable (run it with .venv-numba/bin/python): on the
numpy route (the default, and the reference) and with the compiled kernels (core.kernels,
compiled before the timings into build/numba_cache); their classes are compared too.

``--json PATH`` writes {planar_s, orientation_s, volume_s, per_sample_us,
blender_per_sample_us, blender_per_sample_cpu_us, ratio, ratio_cpu, peak_mb} of the numpy
route, the same per route (with the maps' CPU seconds) under "routes", and the details.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import tracemalloc
from pathlib import Path

import bpy
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import mobility_addon  # noqa: E402 (this repo's package, registered below)
from mobility_addon.blender import compat, keys, rig  # noqa: E402
from mobility_addon.blender.analysis import build_controller  # noqa: E402
from mobility_addon.blender.deform import DeformSettings, deform_object  # noqa: E402
from mobility_addon.core import grid, kernels, maps, quality, sampling  # noqa: E402
from mobility_addon.core.legs import enforce_leg  # noqa: E402

GOALS = {"planar_s": 0.1, "orientation_s": 2.0, "volume_s": 2.0, "peak_mb": 2048.0, "ratio": 1000.0}
ROUTES = ("numpy", "kernels")


def timed(fn, repeats: int):
    """(least wall seconds, least CPU seconds of the process (all its threads), last result)
    over `repeats` runs: the least is what the machine's load disturbs least."""
    walls, cpus, out = [], [], None
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        cpus.append(time.process_time() - c0)
        walls.append(time.perf_counter() - w0)
    return min(walls), min(cpus), out


def one_thread(model, stretch, turn, repeats: int) -> dict:
    """Least CPU time of this thread per sample (us) of ``model.measure`` and
    ``model.measure_classes`` over the flat samples (stretch, turn), orientation 0, in the
    model's chunks, over `repeats` runs."""
    chunk = model.settings.chunk
    flat = [np.ascontiguousarray(p, dtype=float).reshape(-1) for p in (stretch, turn)]
    flat.append(np.zeros_like(flat[0]))
    count = flat[0].size
    out = {"samples": count, "runs": repeats}
    for name, fn in (("measure_us", model.measure), ("classes_us", model.measure_classes)):
        best = np.inf
        for _ in range(repeats):
            t0 = time.thread_time()
            for a in range(0, count, chunk):
                fn(*(p[a : a + chunk] for p in flat))
            best = min(best, time.thread_time() - t0)
        out[name] = 1e6 * best / count
    return out


def per_sample_routes(controller, settings, samples: tuple, repeats: int) -> dict:
    """``one_thread`` of the planar map's samples on each route (the kernels where ready)."""
    model = sampling.QualityModel(controller, settings)
    stretch, turn = grid.parameter_grid(*_ranges(controller), samples)
    routes = {}
    for route in ROUTES if kernels.ready() else ROUTES[:1]:
        kernels.enable(route == "kernels")
        routes[route] = one_thread(model, stretch, turn, max(repeats, 5))
    kernels.enable(True)
    return routes


def print_per_sample(routes: dict) -> None:
    for route, x in routes.items():
        print(
            "%-8s one thread: %.1f us CPU a planar sample (measure), %.1f classes only (%d"
            " samples, least of %d)"
            % (route, x["measure_us"], x["classes_us"], x["samples"], x["runs"])
        )


def peak_mb(fn) -> float:
    tracemalloc.start()  # a separate pass: tracing slows allocations down
    fn()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 2**20


def key_buffer(frames: np.ndarray, values: np.ndarray) -> np.ndarray:
    co = np.empty(2 * len(frames), dtype=np.float32)
    co[0::2], co[1::2] = frames, values
    return co


def influence_path(shin) -> str:
    return 'pose.bones["%s"].constraints["bench_ik"].influence' % bpy.utils.escape_identifier(
        shin.name
    )


class BlenderRoute:
    """IK constraints on the shins (chain of 2) toward keyed target empties, the constraint
    influence keyed to our IK weights, and the leg bones read back after ``frame_set``."""

    def __init__(self, obj, controller, model, subset):
        self.obj, self.controller, self.model = obj, controller, model
        self.scene = bpy.context.scene
        names = controller.clip.skeleton.names
        self.frames = controller.clip.frames
        delta, _ = controller.deltas(*subset)
        self.targets = [  # world (count, N, 3) per leg: our plant targets
            enforce_leg(
                controller.world,
                delta,
                ch,
                controller.anchors[ch.side],
                controller.phases.weights[ch.side],
            ).target
            for ch in controller.chains
        ]
        self.weights = [controller.phases.weights[ch.side] for ch in controller.chains]
        self.empties, self.shins, self.legs = [], [], []
        for chain, target in zip(controller.chains, self.targets):
            empty = bpy.data.objects.new("bench_ik_target_" + chain.side, None)
            self.scene.collection.objects.link(empty)
            action, slot = compat.new_action_for(empty, empty.name)
            bag = compat.ensure_channelbag(action, slot)
            self.empties.append(
                [
                    keys.write_fcurve(bag, "location", k, self.frames, target[0, :, k])
                    for k in range(3)
                ]
            )
            shin = obj.pose.bones[names[chain.shin]]
            ik = shin.constraints.new("IK")
            ik.name = "bench_ik"
            ik.target, ik.chain_count = empty, 2
            self.shins.append(shin)
            toe = chain.toe if chain.toe >= 0 else chain.foot
            self.legs.append(
                [obj.pose.bones[names[i]] for i in (chain.thigh, chain.shin, chain.foot, toe)]
            )

    def key_influence(self, bag):
        for shin, weight in zip(self.shins, self.weights):
            keys.write_fcurve(bag, influence_path(shin), 0, self.frames, weight)

    def retarget(self, j: int):
        for curves, target in zip(self.empties, self.targets):
            for k, fc in enumerate(curves):
                fc.keyframe_points.foreach_set("co", key_buffer(self.frames, target[j, :, k]))
                fc.update()

    def evaluate(self, j: int) -> tuple[int, int, float]:
        """frame_set over the cycle, then IK frames, collision frames and clearance."""
        points = np.empty((len(self.frames), 2, 5, 3))  # hip, knee, ankle, ball, toe tip
        for i, f in enumerate(self.frames):
            self.scene.frame_set(int(f), subframe=float(f) % 1.0)
            mw = np.array(self.obj.matrix_world)
            for k, (thigh, shin, foot, toe) in enumerate(self.legs):
                local = np.array([thigh.head, shin.head, foot.head, toe.head, toe.tail])
                points[i, k] = local @ mw[:3, :3].T + mw[:3, 3]
        st = self.model.settings
        shortfall = np.stack(
            [
                w * np.linalg.norm(points[:, k, 2] - self.targets[k][j], axis=-1)
                for k, w in enumerate(self.weights)
            ],
            axis=-1,
        )
        soa = np.moveaxis(points, -1, 0)[:, None]  # (3, 1, N, 2, 5)
        segments = [
            {
                "thigh": (soa[..., k, 0], soa[..., k, 1]),
                "shin": (soa[..., k, 1], soa[..., k, 2]),
                "foot": (soa[..., k, 2], soa[..., k, 4]),
            }
            for k in range(2)
        ]
        collide, clearance = quality.collisions(*segments, self.model.radii, st.collision_pairs)
        ik = int((shortfall > st.ik_tolerance).any(axis=-1).sum())
        return ik, int(collide.sum()), float(clearance[0])


def blender_route(obj, controller, model, params, count: int, rounds: int) -> dict:
    """Blender's route for `count` samples, two ways, timed per sample in wall and CPU time
    (the process's, Blender's own threads included), the least over `rounds` rounds of the
    same samples:

    - full: ``deform_object`` (fix_feet False) rewrites the root F-curves into a new action,
      the IK influence is keyed on it, the target empties re-keyed to our plant targets, every
      cycle frame evaluated with ``frame_set``, the leg bones read, shortfalls and capsules
      tested;
    - keys only (a lower bound): the same, with the root F-curves of one result action
      rewritten in place by ``foreach_set`` (their values computed outside the timing).
    """
    subset = tuple(np.asarray(p[:count], dtype=float) for p in params)
    built = build_controller(obj)
    route = BlenderRoute(obj, controller, model, subset)

    def one(j):
        stretch, turn, orientation = (float(p[j]) for p in subset)
        settings = DeformSettings(
            stretch=stretch, turn=turn, orientation=orientation, fix_feet=False
        )
        deform_object(obj, settings, built=built)
        route.key_influence(compat.ensure_channelbag(*compat.assigned_action(obj)))
        route.retarget(j)
        return route.evaluate(j)

    full = _rounds(lambda: [one(j) for j in range(count)], rounds, count)
    results = full.pop("result")

    # keys only: one result action, its carrier curves rewritten in place
    deform_object(obj, DeformSettings(fix_feet=False), built=built)
    bag = compat.ensure_channelbag(*compat.assigned_action(obj))
    route.key_influence(bag)
    names = controller.clip.skeleton.names
    carrier = controller.analysis.carrier_bone
    if not carrier:
        raise SystemExit("bench_coverage: Blender's route needs a bone carrier, not the object")
    b = names.index(carrier)
    base = 'pose.bones["%s"].' % bpy.utils.escape_identifier(carrier)
    rot_prop = rig.rotation_property(obj.pose.bones[carrier].rotation_mode)
    carrier_curves = [  # (F-curve, channel of Controller.bone_channels, index)
        (fc, channel, k)
        for prop, channel in (("location", "location"), (rot_prop, "rotation"))
        for k in range(4)
        if (fc := bag.fcurves.find(base + prop, index=k)) is not None
    ]
    frames = controller.clip.frames
    buffers = []
    for j in range(count):
        pose = controller.pose(*(p[j] for p in subset), fix_feet=False)
        channels = controller.bone_channels(pose.world, pose.object_matrix, [b])[b]
        buffers.append(
            [(fc, key_buffer(frames, channels[ch][:, k])) for fc, ch, k in carrier_curves]
        )

    def keys_only(j):
        for fc, co in buffers[j]:
            fc.keyframe_points.foreach_set("co", co)
            fc.update()
        route.retarget(j)
        route.evaluate(j)

    lean = _rounds(lambda: [keys_only(j) for j in range(count)], rounds, count)

    ours = model.evaluate(*subset)
    return {
        "samples": count,
        "rounds": rounds,
        "per_sample_us": full["wall_us"],
        "per_sample_cpu_us": full["cpu_us"],
        "per_sample_thread_us": full["thread_us"],
        "per_frame_us": full["wall_us"] / len(frames),
        "keys_only_per_sample_us": lean["wall_us"],
        "keys_only_per_sample_cpu_us": lean["cpu_us"],
        "blender_ik_frames": [r[0] for r in results],
        "ours_ik_frames": ours.ik_frames.astype(int).tolist(),
        "blender_collision_frames": [r[1] for r in results],
        "ours_collision_frames": ours.collision_frames.astype(int).tolist(),
        "blender_clearance_m": [round(r[2], 4) for r in results],
        "ours_clearance_m": np.round(ours.clearance, 4).tolist(),
    }


def _rounds(fn, rounds: int, count: int) -> dict:
    """`fn` (a round over `count` samples) timed `rounds` times: the least wall, CPU (the
    process's) and main-thread CPU time per sample, us, and the last round's result. Blender's
    worker threads may spin while they wait, which the process's CPU time counts."""
    threads = []

    def round_():
        t0 = time.thread_time()
        out = fn()
        threads.append(time.thread_time() - t0)
        return out

    wall, cpu, out = timed(round_, rounds)
    return {
        "wall_us": 1e6 * wall / count,
        "cpu_us": 1e6 * cpu / count,
        "thread_us": 1e6 * min(threads) / count,
        "result": out,
    }


def pick_armature(name: str | None):
    if name:
        return bpy.data.objects[name]
    active = bpy.context.view_layer.objects.active
    if active is not None and active.type == "ARMATURE":
        return active
    return next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")


def open_clip(args):
    """The armature of `args.blend`, analysed, and its controller."""
    bpy.ops.wm.open_mainfile(filepath=str(args.blend))
    obj = pick_armature(args.object)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.mobility.analyze_clip()
    return obj, build_controller(obj).controller


def run(args) -> dict:
    obj, controller = open_clip(args)
    settings = quality.QualitySettings()
    samples = (args.samples, args.samples)
    one = per_sample_routes(controller, settings, samples, args.repeats)

    def planar():
        return maps.planar_map(controller, grid.MapRequest(samples=samples, settings=settings))

    def orientation():
        return maps.orientation_map(
            controller, grid.MapRequest(cells=args.cells, settings=settings)
        )

    def volume():
        return maps.volume_map(controller, grid.MapRequest(settings=settings))

    routes = {}
    for route in ROUTES if kernels.ready() else ROUTES[:1]:
        kernels.enable(route == "kernels")
        planar_s, planar_cpu, pmap = timed(planar, args.repeats)
        orientation_s, orientation_cpu, omap = timed(orientation, max(1, args.repeats // 2))
        volume_s, volume_cpu, vmap = timed(volume, max(1, args.repeats // 2))
        orientation_count = int(omap.covered.sum()) * len(omap.orientations)
        volume_count = len(vmap.layers) * (int(np.prod(vmap.layers[0].samples)) + 1)
        routes[route] = {
            "planar_s": planar_s,
            "orientation_s": orientation_s,
            "volume_s": volume_s,
            "planar_cpu_s": planar_cpu,
            "orientation_cpu_s": orientation_cpu,
            "volume_cpu_s": volume_cpu,
            "per_sample_us": 1e6 * planar_s / (args.samples**2 + 1),
            "per_sample_cpu_us": 1e6 * planar_cpu / (args.samples**2 + 1),
            "peak_mb": max(peak_mb(planar), peak_mb(orientation)),
            "planar": {
                "samples": args.samples**2 + 1,
                "grid": list(pmap.grid.shape),
                "cell_m": pmap.grid.cell,
                "class_counts": pmap.class_counts().tolist(),
            },
            "orientation": {
                "cells": list(omap.grid.shape),
                "covered_cells": int(omap.covered.sum()),
                "orientations": len(omap.orientations),
                "samples": orientation_count,
                "per_sample_us": 1e6 * orientation_s / max(orientation_count, 1),
                "bin_counts": omap.bin_counts().tolist(),
            },
            "volume": {
                "layers": len(vmap.layers),
                "layer_samples": int(np.prod(vmap.layers[0].samples)) + 1,
                "samples": volume_count,
                "per_sample_us": 1e6 * volume_s / max(volume_count, 1),
                "class_counts": [layer.class_counts().tolist() for layer in vmap.layers],
            },
            "maps": (pmap, omap, vmap),
        }
    kernels.enable(True)
    if len(routes) == 2:  # the same maps both ways
        (p0, o0, v0), (p1, o1, v1) = (r.pop("maps") for r in routes.values())
        same = np.array_equal(p0.classes, p1.classes) and np.array_equal(o0.sweep, o1.sweep)
        same = same and np.array_equal(v0.classes, v1.classes)
    else:
        routes["numpy"].pop("maps")
        same = None

    model = sampling.QualityModel(controller, settings)
    stretch, turn = grid.parameter_grid(*_ranges(controller), samples)
    planar_count = args.samples**2 + 1
    pick = np.linspace(0, planar_count - 2, args.blender_samples).astype(int)
    params = (stretch[pick], turn[pick], np.zeros(len(pick)))
    blender = blender_route(obj, controller, model, params, len(pick), args.blender_repeats)

    for route, r in routes.items():
        r["one_thread"] = one[route]
        r["ratio"] = blender["per_sample_us"] / r["per_sample_us"]
        r["ratio_cpu"] = blender["per_sample_cpu_us"] / r["per_sample_cpu_us"]
    base = routes["numpy"]
    return {
        **{k: base[k] for k in ("planar_s", "orientation_s", "volume_s", "per_sample_us")},
        "blender_per_sample_us": blender["per_sample_us"],
        "blender_per_sample_cpu_us": blender["per_sample_cpu_us"],
        "ratio": base["ratio"],
        "ratio_cpu": base["ratio_cpu"],
        "peak_mb": base["peak_mb"],
        "routes": routes,
        "same_classes": same,
        "kernels": kernels.status(),
        "load": os.getloadavg(),
        "machine": {
            "cpu_count": os.cpu_count(),
            "threads": settings.thread_count(),
            "python": platform.python_version(),
            "bpy": bpy.app.version_string,
            "numpy": np.__version__,
        },
        "clip": {
            "blend": str(args.blend),
            "object": obj.name,
            "frame_count": controller.frame_count,
            "path_length_m": controller.path_length,
        },
        "planar": base["planar"],
        "orientation": base["orientation"],
        "blender": blender,
    }


def _ranges(controller):
    """(stretch range, turn range) a default map request samples."""
    return grid.MapRequest().ranges(controller.path_length)


def goal_row(name: str, routes: dict, key: str, unit: str, goal: str, met) -> str:
    values = "  ".join(
        "%s %s" % (route, unit % r[key]) + (" (met)" if met(r[key]) else "")
        for route, r in routes.items()
    )
    return "%-32s %s   goal %s" % (name, values, goal)


def print_table(r: dict) -> None:
    m, c, b, routes = r["machine"], r["clip"], r["blender"], r["routes"]
    p, o = r["planar"], r["orientation"]
    print(
        "bench_coverage: %d CPUs (%d threads used), Python %s, bpy %s, numpy %s, load %s"
        % (
            m["cpu_count"],
            m["threads"],
            m["python"],
            m["bpy"],
            m["numpy"],
            " ".join("%.1f" % v for v in r["load"]),
        )
    )
    print(
        "clip %s (%s): %d cycle frames, path %.3f m; %s"
        % (c["object"], Path(c["blend"]).name, c["frame_count"], c["path_length_m"], r["kernels"])
    )
    print(
        "planar map %d samples -> %dx%d cells of %.3f m; orientation map %dx%d cells, %d covered"
        " x %d orientations = %d samples; volume %d layers of %d samples"
        % (
            p["samples"],
            *p["grid"],
            p["cell_m"],
            *o["cells"],
            o["covered_cells"],
            o["orientations"],
            o["samples"],
            routes["numpy"]["volume"]["layers"],
            routes["numpy"]["volume"]["layer_samples"],
        )
    )
    print(
        "Blender's route %.0f us a sample wall, %.0f us CPU (%.0f on its main thread; %.0f us"
        "/frame, %d samples, least of %d rounds), %.0f us wall / %.0f us CPU with the root keys"
        " rewritten in place"
        % (
            b["per_sample_us"],
            b["per_sample_cpu_us"],
            b["per_sample_thread_us"],
            b["per_frame_us"],
            b["samples"],
            b["rounds"],
            b["keys_only_per_sample_us"],
            b["keys_only_per_sample_cpu_us"],
        )
    )
    for key, what in (("ratio_cpu", "CPU"), ("ratio", "wall")):
        print(
            goal_row(
                "per sample vs Blender's, " + what,
                routes,
                key,
                "%.0fx",
                ">= 1000x",
                lambda v: v >= GOALS["ratio"],
            )
        )
    print(
        goal_row(
            "planar map 64x64",
            routes,
            "planar_s",
            "%.3f s",
            "< 0.1 s",
            lambda v: v < GOALS["planar_s"],
        )
    )
    print(
        goal_row(
            "orientation map 32x32 x 151",
            routes,
            "orientation_s",
            "%.2f s",
            "< 2 s",
            lambda v: v < GOALS["orientation_s"],
        )
    )
    print(
        goal_row(
            "volume map (9 layers)",
            routes,
            "volume_s",
            "%.2f s",
            "< 2 s",
            lambda v: v < GOALS["volume_s"],
        )
    )
    print(
        goal_row(
            "peak memory", routes, "peak_mb", "%.0f MB", "< 2048 MB", lambda v: v < GOALS["peak_mb"]
        )
    )
    for route, x in routes.items():
        print(
            "%-8s CPU s: planar %.3f, orientation %.2f, volume %.2f (%.1f us a planar sample)"
            % (
                route,
                x["planar_cpu_s"],
                x["orientation_cpu_s"],
                x["volume_cpu_s"],
                x["per_sample_cpu_us"],
            )
        )
    for route, x in routes.items():
        print(
            "%-8s us a sample (wall): planar %.1f, orientation %.1f, volume %.1f; planar classes"
            " %s, orientation bins %s"
            % (
                route,
                x["per_sample_us"],
                x["orientation"]["per_sample_us"],
                x["volume"]["per_sample_us"],
                x["planar"]["class_counts"],
                x["orientation"]["bin_counts"],
            )
        )
    print_per_sample({route: x["one_thread"] for route, x in routes.items()})
    if r["same_classes"] is not None:
        print(
            "kernels vs numpy: %s"
            % ("the same classes in every map" if r["same_classes"] else "CLASSES DIFFER")
        )
    print(
        "check           IK frames Blender %s / ours %s; collision frames Blender %s / ours %s"
        % (
            b["blender_ik_frames"],
            b["ours_ik_frames"],
            b["blender_collision_frames"],
            b["ours_collision_frames"],
        )
    )


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="bench_coverage", description=__doc__.splitlines()[0])
    p.add_argument("--blend", type=Path, default=ROOT / "sample_blends" / "accad_walk.blend")
    p.add_argument("--object", help="armature object (default: the active or first armature)")
    p.add_argument("--samples", type=int, default=64, help="planar samples per parameter axis")
    p.add_argument("--cells", type=int, default=32, help="orientation map cells per side")
    p.add_argument("--blender-samples", type=int, default=4, help="samples through Blender")
    p.add_argument("--repeats", type=int, default=3, help="runs per timing; the least is kept")
    p.add_argument(
        "--blender-repeats", type=int, default=3, help="rounds of Blender's route; the least kept"
    )
    p.add_argument("--json", type=Path, help="write the results as JSON here")
    p.add_argument(
        "--per-sample-only",
        action="store_true",
        help="only the CPU time a sample on one thread (no maps, no Blender route)",
    )
    return p.parse_args(argv)


def main(argv: list[str]) -> int:
    args = parse_args(argv)
    # before register(), which would start them without a cache
    kernels.start(str(ROOT / "build" / "numba_cache"), background=False)
    mobility_addon.register()
    try:  # Blender 4.5 as a module hangs at exit on classes left registered
        if args.per_sample_only:
            _, controller = open_clip(args)
            samples = (args.samples, args.samples)
            routes = per_sample_routes(controller, quality.QualitySettings(), samples, args.repeats)
            print("load %s" % " ".join("%.1f" % v for v in os.getloadavg()))
            print_per_sample(routes)
            return 0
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
