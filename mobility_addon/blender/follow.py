"""Follow a curve object with the armature's controller and bake the walk (the paper's door
planner: paths walked in the dark-blue region, "closely followed" by turning deformations)."""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass

import bpy
import numpy as np
from mathutils import Vector
from mathutils.geometry import interpolate_bezier

from ..core.errors import MobilityError
from ..core.follow import (
    DEPARTURE,
    Departure,
    FollowResult,
    Gait,
    Polyline,
    departures,
    follow_path,
    sharpest_radius,
    unfollowed,
)
from ..core.stepsets import step_set
from ..core.trajectory import ground_matrices, relative_placement
from ..core.words import bake_report_type, count, shortfall_summary
from .analysis import build_controller
from .steps import MAX_CYCLES, generate_steps, starts

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FollowCurveResult:
    action: object
    curve: str
    follow: FollowResult
    sharpest_radius: float  # m, the tightest circle the controller walks in dark blue
    mean_gap: float  # m, the baked walk's ground path from the curve, on average
    max_gap: float  # and at worst
    departures: tuple[Departure, ...]  # of the baked walk's ground path
    max_shortfall: float = 0.0  # m, the bake's worst leg IK shortfall
    shortfall_frames: int = 0  # frames with a shortfall over the IK tolerance

    def describe(self) -> str:
        parts = [
            "Baked '%s': %s %s, along '%s' (%.2f m), planned in %.0f ms"
            % (
                self.action.name,
                count(len(self.follow.schedule), "cycle"),
                starts(self.action, "on the curve's first point"),
                self.curve,
                self.follow.length,
                1000 * self.follow.seconds,
            ),
            "its path keeps %.1f cm from the curve on average, %.1f cm at worst"
            % (100 * self.mean_gap, 100 * self.max_gap),
        ]
        parts += [describe_departure(d) for d in self.departures]
        if self.shortfall_frames:
            parts.append(shortfall_summary(self.max_shortfall, self.shortfall_frames))
        return "; ".join(parts)


def describe_departure(d: Departure) -> str:
    return "departs %.2f m at %.2f m along the curve (%.2f to %.2f m)" % (
        d.distance,
        d.at,
        d.start,
        d.end,
    )


def describe_bound(radius: float) -> str:
    return "This walk turns down to a %.2g m radius in dark blue" % radius


def _spline_points(spline) -> list[Vector]:
    """Blender's own tessellation of a spline (its Resolution per Bezier segment), object space."""
    if spline.type == "POLY":
        pts = [p.co.xyz for p in spline.points]
        return pts + pts[:1] if spline.use_cyclic_u and len(pts) > 1 else pts
    knots = list(spline.bezier_points)
    pairs = list(itertools.pairwise(knots))
    if spline.use_cyclic_u and len(knots) > 1:
        pairs.append((knots[-1], knots[0]))
    out = [knots[0].co.copy()] if knots else []
    for a, b in pairs:
        out += interpolate_bezier(
            a.co, a.handle_right, b.handle_left, b.co, spline.resolution_u + 1
        )[1:]
    return out


def in_frame(origin: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """World floor points (Q, 2) in the ground frame `origin` (4, 4): x right, y forward."""
    theta = np.arctan2(origin[1, 0], origin[0, 0])
    return relative_placement(origin[:2, 3], theta, xy, np.zeros(len(xy)))[:, :2]


def curve_points(curve_obj) -> np.ndarray:
    """(P, 2) the curve object's evaluated points in world space, projected on the floor."""
    if curve_obj is None:
        raise MobilityError("No curve to follow: pick a Bezier or poly curve object (Follow Curve)")
    if curve_obj.type != "CURVE":
        raise MobilityError(
            "'%s' is not a curve (it is a %s object): pick a Bezier or poly curve (Add > Curve)"
            % (curve_obj.name, curve_obj.type.lower())
        )
    evaluated = curve_obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    splines = list(evaluated.data.splines)
    if not splines:
        raise MobilityError("'%s' has no spline: draw the path in its Edit Mode" % curve_obj.name)
    if len(splines) > 1:
        raise MobilityError(
            "'%s' has %d splines; a walk follows one: keep one (Edit Mode, select one "
            "spline's points, P > Selection to separate the others)"
            % (curve_obj.name, len(splines))
        )
    if splines[0].type not in ("BEZIER", "POLY"):
        raise MobilityError(
            "'%s' is a %s spline: set it to Bezier or Poly (Edit Mode > Curve > Set Spline Type)"
            % (curve_obj.name, splines[0].type.capitalize())
        )
    local = np.array([tuple(v) + (1.0,) for v in _spline_points(splines[0])]).reshape(-1, 4)
    world = (np.array(curve_obj.matrix_world) @ local.T).T
    try:
        return Polyline(world[:, :2]).points
    except MobilityError:
        raise MobilityError(
            "'%s' has fewer than two distinct points on the floor: draw the path along the "
            "floor" % curve_obj.name
        ) from None


def curve_start(points: np.ndarray, gait: Gait) -> np.ndarray:
    """(4, 4) the ground frame a walk along world floor points (P, 2) starts in: on the first
    point, travelling along the curve (facing along it for a forward walk), as Follow Path
    starts an object on its curve."""
    heading = Polyline(points).heading(0.0) - gait.travel
    return ground_matrices(points[0], np.asarray(heading))


def _check_length(curve_name: str, points: np.ndarray, gait: Gait) -> None:
    """Before any work: a curve longer than one walk's MAX_CYCLES cycles is refused (the
    fewest cycles the walk takes along it, as if it were straight)."""
    length = Polyline(points).length
    fewest = max(int(np.ceil(length / gait.longest)), round(length / gait.stride), 1)
    if fewest > MAX_CYCLES:
        raise MobilityError(
            "'%s' is %.0f m long, too long for one walk: it takes at least %d cycles and a walk "
            "has at most %d (about %.0f m at this walk's %.2f m stride); shorten the curve or "
            "split it into parts" % (
                curve_name, length, fewest, MAX_CYCLES, MAX_CYCLES * gait.stride, gait.stride
            )
        )  # fmt: skip


def follow_curve(obj, curve_obj, report=None) -> FollowCurveResult:
    """Walk the armature's controller along a curve object in dark-blue cycles and bake
    `<action> [follow]`, from the clip's first frame at the curve's first point travelling
    along it; the walk's departures from the curve are measured on the bake."""
    built = build_controller(obj)
    controller = built.controller
    world = curve_points(curve_obj)
    steps = step_set(controller)
    if not len(steps.params):
        raise MobilityError(
            "'%s' has no fully valid (dark-blue) deformation to walk a curve with"
            % controller.analysis.clip.name
        )
    gait = Gait.of(steps)
    start = curve_start(world, gait)
    points = in_frame(start, world)
    _check_length(curve_obj.name, points, gait)
    followed = follow_path(points, steps)
    if not followed.schedule:
        raise MobilityError(
            "'%s' is %.2f m long, shorter than half the shortest dark-blue stride (%.2f m): "
            "draw a longer curve" % (curve_obj.name, followed.length, gait.shortest)
        )
    wanders = unfollowed(followed, points, steps)
    if wanders:  # nothing is baked: a walk that wanders off is not what was asked for
        raise MobilityError("'%s' cannot be walked in dark blue: %s" % (curve_obj.name, wanders))
    baked = generate_steps(
        obj, followed.schedule, kind="follow", at_once=True, built=built, start=start
    )
    path = in_frame(start, baked.ground_path)
    curve = Polyline(points)
    _, gaps, found = departures(curve, path, DEPARTURE * gait.stride, gait.stride)
    done = FollowCurveResult(
        action=baked.action,
        curve=curve_obj.name,
        follow=followed,
        sharpest_radius=sharpest_radius(steps),
        mean_gap=float(gaps.mean()),
        max_gap=float(gaps.max()),
        departures=found,
        max_shortfall=baked.max_shortfall,
        shortfall_frames=baked.shortfall_frames,
    )
    done.action["mobility_follow"] = {
        "curve": curve_obj.name,
        "sharpest_radius_m": done.sharpest_radius,
        "departures": [departure_dict(d) for d in found],
    }
    store_follow(obj.mobility.follow, done)
    log.info("%s", done.describe())
    if report is not None:
        report(bake_report_type(done.shortfall_frames), done.describe())
    return done


def departure_dict(d: Departure) -> dict:
    return {
        "start_m": d.start,
        "end_m": d.end,
        "at_m": d.at,
        "point": list(d.point),
        "distance_m": d.distance,
    }


def store_follow(settings, done: FollowCurveResult) -> None:
    """The last run's bound and departures, for the panel."""
    settings.sharpest_radius = done.sharpest_radius
    settings.last_curve = done.curve
    settings.mean_gap, settings.max_gap = done.mean_gap, done.max_gap
    settings.departures.clear()
    for d in done.departures:
        item = settings.departures.add()
        item.start, item.end, item.at, item.distance = d.start, d.end, d.at, d.distance
