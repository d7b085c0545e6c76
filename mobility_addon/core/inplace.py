"""In-place clips: the hips stay over the origin and the planted feet slide backwards, as most
game and library walks are exported. The travel is inferred from the feet: while a foot is
planted the body moves by minus its slide (with both planted, minus their mean slide; in the air,
at the clip's own pace), so both plants become stationary. The travel goes onto the trajectory's
carrier in the clip model only; the source is never changed."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from .clip import Clip, forward_kinematics, rest_offsets
from .contacts import horizontal_speed, runs, velocity
from .rotations import affine_inverse, decompose, matrix_to_channels


@dataclass(frozen=True)
class InPlaceSettings:
    """When a clip walks in place; lengths for a 0.9 m leg (see size.py).

    A planted foot of a captured walk moves at well under 0.1 m/s; the lower foot of an in-place
    walk slides at the walking speed, 0.8-1.6 m/s. The hips of an in-place export sway by a few
    centimetres; a walk that travels leaves the hips' start by metres.
    """

    LENGTHS: ClassVar[tuple[str, ...]] = ("min_slide_speed", "max_hips_extent")
    min_slide_speed: float = 0.5  # m/s, median speed of the lower foot that marks a slide
    max_hips_extent: float = 0.3  # m the hips may stray from their mean position


def lower_foot_slide(balls: dict, fps: float, window: float) -> np.ndarray:
    """(N, 2) horizontal velocity of whichever ball is lower on each frame."""
    sides = sorted(balls)
    heights = np.stack([balls[s][:, 2] for s in sides])
    lower = np.argmin(heights, axis=0)
    velocities = np.stack([velocity(balls[s][:, :2], fps, window) for s in sides])
    return velocities[lower, np.arange(heights.shape[1])]


def slide_speed(hips: np.ndarray, balls: dict, fps: float, settings: InPlaceSettings) -> float:
    """The planted feet's slide speed (m/s) when the clip walks in place, else 0."""
    extent = np.linalg.norm(hips[:, :2] - hips[:, :2].mean(axis=0), axis=-1).max()
    if extent > settings.max_hips_extent:
        return 0.0
    lower = np.stack([horizontal_speed(b, fps, 1.0 / 15.0) for b in balls.values()])
    heights = np.stack([b[:, 2] for b in balls.values()])
    speed = float(np.median(lower[np.argmin(heights, axis=0), np.arange(heights.shape[1])]))
    return speed if speed >= settings.min_slide_speed else 0.0


def pace_travel(balls: dict, fps: float, window: float = 0.5) -> np.ndarray:
    """(N, 2) a first guess of the travel: minus the lower foot's slide, its running median over
    `window` seconds (a step), so a rest inside the clip stays put. Enough to find the contacts,
    which the foot-by-foot travel then needs."""
    slide = lower_foot_slide(balls, fps, 1.0 / 15.0)
    half = max(1, round(0.5 * window * fps))
    padded = np.concatenate([slide[:1].repeat(half, 0), slide, slide[-1:].repeat(half, 0)])
    pace = np.median(sliding_window_view(padded, 2 * half + 1, axis=0), axis=-1)
    return np.concatenate([np.zeros((1, 2)), -np.cumsum(pace[1:], axis=0) / fps])


def foot_travel(balls: dict, planted: dict, trim: float = 0.3) -> np.ndarray:
    """(N, 2) travel that holds each planted ball still. Only the middle of each plant is used
    (`trim` of it dropped at each end): a landing ball still rolls and a departing one already
    lifts, so their steps would shorten the travel. Per frame the body moves by minus the mean
    step of the balls held there; elsewhere its steps are interpolated between those."""
    steps, weights = [], []
    for side, ball in balls.items():
        core = np.zeros(len(ball), dtype=bool)
        for start, end in zip(*runs(np.asarray(planted[side], dtype=bool))):
            cut = int(trim * (end - start + 1))
            core[start + cut : end - cut + 1] = True
        steps.append(np.diff(ball[:, :2], axis=0))
        weights.append((core[1:] & core[:-1]).astype(float))
    steps, weights = np.stack(steps), np.stack(weights)[..., None]
    total = weights.sum(axis=0)[:, 0]
    held = np.flatnonzero(total > 0)
    step = np.zeros(steps.shape[1:])
    if len(held):
        mean = -(weights * steps).sum(axis=0)[held] / total[held, None]
        index = np.arange(len(step))
        step = np.stack([np.interp(index, held, mean[:, k]) for k in range(2)], axis=-1)
    return np.concatenate([np.zeros((1, 2)), np.cumsum(step, axis=0)])


def travel_matrices(travel: np.ndarray) -> np.ndarray:
    """(N, 4, 4) world translations on the floor."""
    out = np.tile(np.eye(4), (len(travel), 1, 1))
    out[:, :2, 3] = travel
    return out


def with_root_motion(clip: Clip, travel: np.ndarray, carrier_bone: str = "") -> Clip:
    """The clip with world translations `travel` (N, 4, 4) put onto its carrier: the armature
    object (`carrier_bone` empty) or that bone, whose channels then hold the travel."""
    if not carrier_bone:
        return replace(clip, object_matrix=travel @ clip.object_matrix)
    sk = clip.skeleton
    b, p = sk.index(carrier_bone), int(sk.parents[sk.index(carrier_bone)])
    world = forward_kinematics(clip)
    parent = world[:, p] if p >= 0 else clip.object_matrix
    offset = rest_offsets(sk)[b]
    # basis' = offset^-1 parent^-1 T world_b, so FK puts the bone (and all below) at T world_b.
    basis = affine_inverse(offset) @ affine_inverse(parent) @ travel @ world[:, b]
    location, rotation, scale = decompose(basis)
    channels = matrix_to_channels(rotation, sk.rotation_modes[b], clip.rotation[0, b])
    new_location, new_rotation, new_scale = (
        clip.location.copy(),
        clip.rotation.copy(),
        clip.scale.copy(),
    )
    new_location[:, b], new_rotation[:, b], new_scale[:, b] = location, channels, scale
    return replace(clip, location=new_location, rotation=new_rotation, scale=new_scale)
