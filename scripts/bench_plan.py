"""Benchmark the step planner: planning time to placements 1-8 m away at any facing, on the
clip's own controller and on the sample library (every controller the ACCAD clips hold: walk,
sidesteps, walk back, turns, start and stop steps); the dark-blue step sets are found once,
timed apart.

    .venv/bin/python scripts/bench_plan.py [--targets 40] [--seed 1] [--save-plans F | --same-as F]
    .venv/bin/python scripts/bench_plan.py --door [--seeds 5] [--save-plans F | --same-as F]

Prints the time to find the step sets, then per case the planning time (median, 90th
percentile, worst) and the step counts, then the time to plan the walk along a 10 m
S-curve (core.follow, 3 m radius) and along a right-angle corner it departs from; the goal
is under 0.1 s a plan. With --door: the Open Door planner on sample_blends/door.blend and
with its doorway moved 1 m and turned 30 deg, over several seeds: tries, walks, planning
time (the search) and the check of the found walk.

Then the same plans with their joins checked (``blender.plan.JoinCheck``, its build timed: a
``CyclePlan.of`` per controller; as Plan does: each plan found chained as the bake chains it, a
plan whose heel lifts beyond its capture's after a join refused and the search going on; the
bake then takes the accepted chain, so the check costs the operator nothing over the bake; a
plan found after a refused one goes on from its chain where they part, within one placement's
search only, as Plan makes a check per plan).
``--save-plans F`` writes every plan and walk found (cycles, parameters, ends; with --door,
each seed's cycles, hand, hold, the door's swing and the baked frames' bones) to F;
``--same-as F`` says whether they are the same as F's (the same cycles, parameters within
1e-9, the same landing): a speed-up must not change them.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import bpy
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import mobility_addon  # noqa: E402 (this repo's package, registered below)
from mobility_addon.blender import analysis, door, library  # noqa: E402
from mobility_addon.blender.plan import JoinCheck  # noqa: E402
from mobility_addon.core import stepsets  # noqa: E402
from mobility_addon.core.errors import MobilityError  # noqa: E402
from mobility_addon.core.follow import follow_path  # noqa: E402
from mobility_addon.core.library import REST  # noqa: E402
from mobility_addon.core.planner import GAIT_CHANGE, MID_STRIDE, RESTART, plan_to  # noqa: E402

GOAL_S = 0.1
SAMPLES = ROOT / "sample_blends"
LIBRARY = (
    "accad_sidestep_left",
    "accad_sidestep_right",
    "accad_stand_to_walk",
    "accad_stand_to_walk_back",
    "accad_turn_left_90",
    "accad_turn_right_90",
    "accad_walk_back_to_stand",
    "accad_walk_to_stand",
)


def append_armature(name: str):
    with bpy.data.libraries.load(str(SAMPLES / (name + ".blend")), link=False) as (src, dst):
        dst.objects = list(src.objects)
    obj = next(o for o in dst.objects if o.type == "ARMATURE")
    bpy.context.scene.collection.objects.link(obj)
    return obj


def add_every_controller(obj) -> None:
    """Every controller the clip holds into the scene's library."""
    bpy.context.view_layer.objects.active = obj
    for kind in [c.kind for c in analysis.analyze_object(obj).controllers]:
        obj.mobility.controller = kind
        analysis.analyze_object(obj)
        library.add_entry(bpy.context.scene, obj)


def plan_cost(plan, sets) -> float:
    """What the planner minimises, from the plan's steps alone: one a step, what a person avoids
    (``GAIT_CHANGE``, ``RESTART``, ``MID_STRIDE``) and a thousandth of the deformation."""
    by_name = {s.name: s for s in sets}
    stops = any(s.last == REST for s in sets)
    cost, previous = 0.0, None
    for step in plan.steps:
        step_set = by_name[step.controller]
        cost += 1.0 + 1e-3 * step_set.cost(np.array(step.params))
        if previous is not None:
            cost += RESTART if previous.last == REST else 0.0
            cost += GAIT_CHANGE if previous.name != step_set.name else 0.0
        previous = step_set
    return cost + (MID_STRIDE if stops and previous is not None and previous.last != REST else 0)


FOUND: dict[str, list] = {}  # per case, what it found (``--save-plans``, ``--same-as``)


def bench(sets, targets, case: str, accept=None) -> None:
    seconds, cpu, counts, mixed, failed = [], [], [], 0, 0
    costs, expanded, missed, refused = [], [], 0.0, 0
    found = FOUND.setdefault(case, [])
    made, held = 0 if accept is None else accept.made, 0
    for target in targets:
        if accept is not None:  # (Plan checks each plan anew: no chain of another target's)
            accept.chained.clear()
        started = time.process_time()
        try:
            result = plan_to(target, sets, accept=accept)
        except MobilityError:
            failed += 1
            found.append(None)
            continue
        found.append([[s.controller, *s.params, *s.placement] for s in result.steps])
        refused += result.refused
        held += len(result.steps)
        cpu.append(time.process_time() - started)
        seconds.append(result.seconds)
        counts.append(len(result.steps))
        mixed += len({s.controller for s in result.steps}) > 1
        costs.append(plan_cost(result, sets))
        expanded.append(result.expanded)
        missed = max(missed, float(np.abs(result.end - target).max()))
    s = np.array(seconds)
    print(
        "  %d placements 1-8 m away, any facing: planned %d (%d not within the budget), "
        "%d of them mixing controllers" % (len(targets), len(s), failed, mixed)
    )
    print(
        "  planning time: median %.1f ms, p90 %.1f ms, worst %.1f ms (goal %.0f ms: %s)"
        % (
            1000 * np.median(s),
            1000 * np.percentile(s, 90),
            1000 * s.max(),
            1000 * GOAL_S,
            "met by every plan" if s.max() < GOAL_S else
            "met at the median" if np.median(s) < GOAL_S else "not met",
        )
    )  # fmt: skip
    c = np.array(cpu)
    print(
        "  processor time (what the machine's load does not inflate): median %.1f ms, "
        "p90 %.1f ms, worst %.1f ms"
        % (1000 * np.median(c), 1000 * np.percentile(c, 90), 1000 * c.max())
    )
    print("  steps: %d to %d, median %d" % (min(counts), max(counts), np.median(counts)))
    if accept is not None:
        print(
            "  plans refused at a join (a heel lifted beyond its capture's): %d; cycles chained "
            "by the check: %d (the plans found hold %d)" % (refused, accept.made - made, held)
        )
    print(
        "  the planner's cost (steps, what a person avoids, deformation) over the plans: %.4f; "
        "placements expanded: %d in all, median %d (work, as the machine's load does not "
        "change it); the last steps land within %.1g of their targets"
        % (sum(costs), sum(expanded), np.median(expanded), missed)
    )


def bench_door(seeds: int) -> None:
    """Open Door planning time on the sample scene and on its doorway moved and turned (as
    ``measure_door_hand.open_scene`` moves it)."""
    from measure_door_hand import open_scene  # (this script's folder is on sys.path)

    for scene in ("sample", "moved 1 m, turned 30 deg"):
        results = []
        for seed in range(1, seeds + 1):
            obj = open_scene(moved=scene != "sample")
            objects = [bpy.data.objects[n] for n in ("Door", "Handle", "Goal")]
            found = FOUND.setdefault("door " + scene, [])
            try:
                results.append(door.plan_door(obj, *objects, seed=seed))
            except MobilityError as exc:
                print("  seed %d: %s" % (seed, exc))
                found.append(None)
                continue
            plan = results[-1].plan
            found.append(
                [[float(x) for x in cycle] for cycle in plan.schedule]
                + [[plan.side, *plan.hold.held, plan.hold.on_handle, plan.depth, plan.elbow]]
                + [plan.hold.swing.tolist(), plan.world.reshape(-1).tolist()]
            )  # the walk, its hold, the door's swing and the baked frames' bones
        if not results:
            print("door (%s): no seed found a walk" % scene)
            continue
        searched = np.array([r.seconds for r in results])
        processor = np.array([r.processor_seconds for r in results])
        total = searched + [r.verify_seconds for r in results]
        print(
            "door (%s): %d of %d seeds planned; tries median %d (walked %d); planning median "
            "%.0f ms, p90 %.0f ms, worst %.0f ms (goal %.0f ms: %s; processor time median "
            "%.0f ms, worst %.0f ms); with the found walk "
            "checked, median %.0f ms, worst %.0f ms; preparing (the dark-blue steps, the "
            "scene's trees) median %.0f ms"
            % (
                scene,
                len(results),
                seeds,
                np.median([r.tries for r in results]),
                np.median([r.walked for r in results]),
                1000 * np.median(searched),
                1000 * np.percentile(searched, 90),
                1000 * searched.max(),
                1000 * GOAL_S,
                "met" if np.median(searched) < GOAL_S else "not met",
                1000 * np.median(processor),
                1000 * processor.max(),
                1000 * np.median(total),
                1000 * total.max(),
                1000 * np.median([r.prepare_seconds for r in results]),
            )
        )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", type=int, default=40)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--door", action="store_true", help="benchmark Open Door instead")
    parser.add_argument("--seeds", type=int, default=10, help="Open Door seeds per scene")
    parser.add_argument("--save-plans", help="write the plans and walks found to this file")
    parser.add_argument("--same-as", help="compare the plans and walks found with this file's")
    args = parser.parse_args(argv)
    print("load average at the start: %.1f (%d processors)" % (os.getloadavg()[0], os.cpu_count()))
    mobility_addon.register()
    if args.door:
        try:
            bench_door(args.seeds)
            compare_plans(args)
        finally:
            mobility_addon.unregister()
        return 0
    try:
        bpy.ops.wm.open_mainfile(filepath=str(SAMPLES / "accad_walk.blend"))
        walk = next(o for o in bpy.data.objects if o.type == "ARMATURE")
        rng = np.random.default_rng(args.seed)
        targets = []
        for _ in range(args.targets):
            distance, bearing = rng.uniform(1, 8), rng.uniform(-np.pi, np.pi)
            facing = rng.uniform(-np.pi, np.pi)
            targets.append(
                np.array([distance * np.sin(bearing), distance * np.cos(bearing), facing])
            )

        start = time.perf_counter()
        own_built = analysis.build_controller(walk)
        own = stepsets.step_set(own_built.controller)
        print(
            "the walk's own controller: %d dark-blue steps found in %.2f s"
            % (len(own.params), time.perf_counter() - start)
        )
        bench([own], targets, "own")
        start = time.perf_counter()
        walk_check = JoinCheck(own_built.controller, [], [own.name])
        print(
            "the walk's own controller, its joins checked (the check built in %.0f ms):"
            % (1000 * (time.perf_counter() - start))
        )
        bench([own], targets, "own, checked", walk_check)

        start = time.perf_counter()
        add_every_controller(walk)
        for name in LIBRARY:
            add_every_controller(append_armature(name))
        added = time.perf_counter() - start
        start = time.perf_counter()
        found = library.library_steps(bpy.context.scene, walk)
        print(
            "the sample library: %d controllers, %d dark-blue steps (added in %.1f s, "
            "read back for planning, joins measured, in %.1f s)"
            % (
                len(found.sets),
                sum(len(s.params) for s in found.sets),
                added,
                time.perf_counter() - start,
            )
        )
        for s in found.sets:
            print(
                "  %-36s %s -> %-4s %4d steps, %2d refused after it (their join slides)"
                % (s.name, s.first, s.last, len(s.params), len(s.refused))
            )
        bench(found.sets, targets, "library")
        start = time.perf_counter()
        check = JoinCheck(own_built.controller, [b.controller for b in found.built],
                          [s.name for s in found.sets])  # fmt: skip
        print(
            "the sample library, its joins checked (the check built, CyclePlan.of for %d "
            "controllers, in %.0f ms):"
            % (len(check.controllers), 1000 * (time.perf_counter() - start))
        )
        bench(found.sets, targets, "library, checked", check)
        bench_follow(own)
        compare_plans(args)
    finally:
        mobility_addon.unregister()
    return 0


def compare_plans(args) -> None:
    """``--save-plans`` and ``--same-as``: what was found written, or compared."""
    if args.save_plans:
        Path(args.save_plans).write_text(json.dumps(FOUND))
    if args.same_as:
        print(same_as(json.loads(Path(args.same_as).read_text())))


def same_as(before: dict) -> str:
    """Whether the plans and walks found are `before`'s (``--save-plans``): the same cycles,
    parameters and ends within 1e-9."""
    differ = []
    for case, plans in FOUND.items():
        old = before.get(case)
        if old is None or len(old) != len(plans):
            differ.append("%s (not in the file)" % case)
            continue
        for k, (a, b) in enumerate(zip(plans, old)):
            same = (a is None) == (b is None) and (
                a is None or (len(a) == len(b) and all(
                    [x for x in p if isinstance(x, str)] == [x for x in q if isinstance(x, str)]
                    and np.allclose([x for x in p if not isinstance(x, str)],
                                    [x for x in q if not isinstance(x, str)], rtol=0, atol=1e-9)
                    for p, q in zip(a, b)
                ))
            )  # fmt: skip
            if not same:
                differ.append("%s #%d" % (case, k + 1))
    if differ:
        return "plans NOT the same as before: %s" % ", ".join(differ)
    return (
        "plans the same as before: %d cases, the same cycles, parameters and ends within 1e-9"
        % (len(FOUND))
    )


def s_curve(length: float = 10.0, radius: float = 3.0, points: int = 200) -> np.ndarray:
    """(P, 2) an S of two arcs of `radius` (left, then right), `length` metres in all, from
    the character heading forward."""
    turn = length / 2 / radius
    a = np.linspace(0.0, turn, points // 2)
    left = np.stack([radius * np.cos(a) - radius, radius * np.sin(a)], -1)
    # the right arc's centre lies on the other side of the left arc's end
    end, heading = left[-1], turn
    centre = end + radius * np.array([np.cos(heading), np.sin(heading)])
    b = np.pi + heading - a[1:]
    right = np.stack([centre[0] + radius * np.cos(b), centre[1] + radius * np.sin(b)], -1)
    return np.concatenate([left, right])


def bench_follow(steps, repeats: int = 5) -> None:
    """Planning time of the walk along a 10 m S-curve of 3 m radius, which it walks on in dark
    blue, and along a 3 m + 3 m right-angle corner, where it departs (the step set is built)."""
    corner = np.array([[0.0, 0.0], [0.0, 3.0], [-3.0, 3.0]])
    for label, curve in (("a 10 m S-curve (3 m radius)", s_curve()), ("a 6 m corner", corner)):
        runs, processor = [], []
        for _ in range(repeats):
            started = time.process_time()
            runs.append(follow_path(curve, steps))
            processor.append(time.process_time() - started)
        FOUND["follow " + label] = [
            [list(p) for p in r.schedule] + [r.placements[-1].tolist()] for r in runs
        ]
        seconds = np.array([r.seconds for r in runs])
        print(
            "follow %s: %d cycles, %d departures; planning time median %.1f ms, worst %.1f ms "
            "over %d runs (goal %.0f ms: %s); processor time median %.1f ms, worst %.1f ms"
            % (
                label,
                len(runs[0].schedule),
                len(runs[0].departures),
                1000 * np.median(seconds),
                1000 * seconds.max(),
                repeats,
                1000 * GOAL_S,
                "met at the median" if np.median(seconds) < GOAL_S else "not met",
                1000 * np.median(processor),
                1000 * max(processor),
            )
        )


if __name__ == "__main__":
    sys.exit(main())
