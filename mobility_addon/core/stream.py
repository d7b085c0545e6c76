"""Continuous cycles: a streaming controller that produces the pose frame by frame.

Cycle k + 1 starts at cycle k's deformed end ground frame, so the root trajectory is continuous.
The deformation is integrated frame by frame (``v'_i = R(A_i) (v_i + s w_i u_i)`` with the turn
accumulated as ``A_i = A_{i-1} + phi / M``), which equals the batch deformation for constant
parameters and lets parameters change at any frame, taking effect from the next one.

At every join the captured cycle does not concatenate perfectly: the body eases from the end
pose of cycle k into cycle k + 1 over a window (each bone's local rotation offset and the root's
residual offset fade out), and every foot plant carried across the join is corrected by
``F G^-1``: the foot's matrix F at the end of cycle k over the same foot's G at the start of
k + 1, so the support foot neither slides nor twists. A foot in the air aims at its next
contact's plant, predicted from the current parameters at every frame (paper, Transitioning).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .clip import basis_matrices, rest_offsets
from .controller import Controller
from .ik import partial_rotation
from .legs import similarity_inverse, solve_leg
from .phases import smoothstep
from .rotations import decompose
from .trajectory import ground_matrices


@dataclass(frozen=True)
class ChainSettings:
    join_blend: float = 0.3  # s over which the body eases from one cycle's end into the next
    # A captured cycle turns a little on its own (a walker's drift); chained, that would make a
    # "straight" walk a wide circle, so each chained cycle is turned back by its own heading
    # change unless this is off. Turns given as parameters come on top.
    close_heading: bool = True
    # A new parameter set is reached over this time, starting on the next frame: an instant
    # jump of the turn would throw the predicted plants of the feet in the air (and so the
    # legs) by centimetres in one frame. 0 applies it at once.
    parameter_ease: float = 0.2  # s


@dataclass(frozen=True)
class FramePose:
    world: np.ndarray  # (B, 4, 4) every bone's world matrix
    object_matrix: np.ndarray  # (4, 4)
    shortfall: np.ndarray  # (2,) left and right IK shortfall, metres
    ground: np.ndarray  # (4, 4) the deformed ground frame
    cycle: int
    frame: int  # index inside the cycle


def _partial_transform(m: np.ndarray, weight: float) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = partial_rotation(m[:3, :3], np.asarray(weight))
    out[:3, 3] = weight * m[:3, 3]
    return out


def _rotate(v: np.ndarray, angle) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


class _FootSchedule:
    """Per cycle frame: in contact, which contact, and in the air whether the foot answers to
    its last plant or to its next contact (which may be in the next cycle)."""

    def __init__(self, intervals, weights, n: int, cyclic: bool):
        self.weight = weights
        starts = np.array([a for a, _ in intervals])
        ends = np.array([b for _, b in intervals])
        frames = np.arange(n)
        self.contact = np.full(n, -1)
        for a, b in intervals:
            self.contact[a : b + 1] = a
        first_next = starts[0] + (n - 1) if cyclic else np.inf  # next cycle's first contact
        nxt = np.array(
            [starts[starts > f].min() if np.any(starts > f) else first_next for f in frames]
        )
        prev_release = np.array(
            [ends[ends < f].max() if np.any(ends < f) else -np.inf for f in frames]
        )
        self.next_contact = nxt  # cycle-local; >= n - 1 means in the next cycle
        self.aim_next = (self.contact < 0) & (nxt - frames < frames - prev_release)


class StreamingController:
    """Chained cycles of one controller, produced one frame at a time (see the module doc)."""

    def __init__(self, controller: Controller, settings: ChainSettings = ChainSettings()):
        c = self.controller = controller
        self.settings = settings
        clip, sk = c.clip, c.clip.skeleton
        self.n = c.frame_count
        self.m = self.n - 1
        self.world = c.world
        self.ground = c.trajectory.matrices()
        self.ground_inv = c.ground_inverse
        self.hips = sk.index(c.analysis.bone_map["hips"])
        self.order = list(range(len(sk.names)))
        self.parents = sk.parents
        self.offsets = rest_offsets(sk)
        basis = basis_matrices(clip)
        self.basis_loc, self.basis_rot, self.basis_scale = decompose(basis)
        self.residual = self.ground_inv @ self.world[:, self.hips]
        self.join_rot = self.basis_rot[-1] @ np.swapaxes(self.basis_rot[0], -1, -2)
        self.join_residual = self.residual[-1] @ np.linalg.inv(self.residual[0])
        self.blend_frames = max(1, round(settings.join_blend * clip.fps))
        self.below_hips = np.array(
            [b == self.hips or sk.is_ancestor(self.hips, b) for b in self.order]
        )
        # the body of a new cycle's first frames, eased from the last cycle's end pose
        self.eased = np.array(
            [
                self._body(i, 1.0 - smoothstep(i / self.blend_frames))
                for i in range(min(self.blend_frames, self.n))
            ]
        )
        shape = c.shape
        self.steps = shape.displacements  # (M, 2)
        self.push = shape.weights[:, None] * shape.units  # stretch direction per metre
        self.theta = shape.theta
        self.start_xy = shape.start_xy
        theta = c.trajectory.theta
        self.closure = -(theta[-1] - theta[0]) if settings.close_heading else 0.0
        cyclic = c.analysis.cycle.kind == "CYCLE"
        self.feet = {
            ch.side: _FootSchedule(
                c.contacts.intervals[ch.side], c.phases.weights[ch.side], self.n, cyclic
            )
            for ch in c.chains
        }
        self.reset()

    def reset(self, start_ground: np.ndarray | None = None) -> None:
        """Back to the first frame of cycle 0, starting at `start_ground` (default: the clip's)."""
        self.start = self.ground[0].copy() if start_ground is None else np.array(start_ground)
        self.cycle, self.frame = 0, -1
        self.params = self.pending = np.zeros(3)
        self._ramp = (self.params, self.params, 0)  # from, to, frames left
        self.xy, self.turned, self.oriented = self.start_xy.copy(), 0.0, 0.0
        self.plants: dict[str, np.ndarray | None] = dict.fromkeys(self.feet)

    def set_parameters(
        self, stretch: float, turn: float, orientation: float, at_once: bool = False
    ) -> None:
        """Whole-cycle stretch (m), turn and orientation (rad): reached from the next frame on
        over the parameter ease (`at_once` skips it, as for the very first frame)."""
        values = np.array([stretch, turn, orientation], dtype=float)
        if not np.all(np.isfinite(values)):
            raise ValueError("parameters must be finite")
        frames = 0 if at_once else round(self.settings.parameter_ease * self.controller.clip.fps)
        self._ramp = (self.pending.copy(), values, frames)
        if frames == 0:
            self.pending = values

    def _ease_parameters(self) -> None:
        start, goal, left = self._ramp
        if left > 0:
            total = max(1, round(self.settings.parameter_ease * self.controller.clip.fps))
            self.pending = goal + (start - goal) * (left - 1) / total
            self._ramp = (start, goal, left - 1)

    # --- trajectory -------------------------------------------------------------------------
    def _advance(self, xy, turned, oriented, first, last, params):
        """State after integrating frames first..last (indices of displacements + 1)."""
        if last < first:
            return xy, turned, oriented
        s, phi, psi = params
        phi = phi + self.closure
        k = np.arange(1, last - first + 2)
        angles = turned + k * phi / self.m
        v = _rotate(self.steps[first - 1 : last] + s * self.push[first - 1 : last], angles)
        return xy + v.sum(axis=0), angles[-1], oriented + len(k) * psi / self.m

    def _world_ground(self, start, xy, frame, turned, oriented):
        local = ground_matrices(np.asarray(xy), np.asarray(self.theta[frame] + turned + oriented))
        return start @ self.ground_inv[0] @ local

    def _predicted_delta(self, target: float) -> np.ndarray:
        """D at a future frame of this cycle, or of the next (target >= n - 1), if the current
        parameters hold until then."""
        params = self.pending
        if target <= self.m:
            t = int(target)
            xy, turned, oriented = self._advance(
                self.xy, self.turned, self.oriented, self.frame + 1, t, params
            )
            return self._world_ground(self.start, xy, t, turned, oriented) @ self.ground_inv[t]
        xy, turned, oriented = self._advance(
            self.xy, self.turned, self.oriented, self.frame + 1, self.m, params
        )
        start = self._world_ground(self.start, xy, self.m, turned, oriented)
        t = int(target - self.m)
        xy, turned, oriented = self._advance(self.start_xy, 0.0, 0.0, 1, t, params)
        # the next cycle's delta acts on its own frames; ours are one cycle ahead of them
        wrap = self.ground[0] @ self.ground_inv[self.m]
        return self._world_ground(start, xy, t, turned, oriented) @ self.ground_inv[t] @ wrap

    # --- pose -------------------------------------------------------------------------------
    def _body(self, i: int, blend: float) -> np.ndarray:
        """Original-placement world matrices of frame i, eased from the last cycle's end."""
        rot = partial_rotation(self.join_rot, np.full(len(self.order), blend)) @ self.basis_rot[i]
        basis = np.zeros((len(self.order), 4, 4))
        basis[:, :3, :3] = rot * self.basis_scale[i][:, None, :]
        basis[:, :3, 3] = self.basis_loc[i]
        basis[:, 3, 3] = 1.0
        local = self.offsets @ basis
        world = self.world[i].copy()
        for b in self.order:
            if not self.below_hips[b]:
                continue
            if b == self.hips:
                residual = _partial_transform(self.join_residual, blend) @ self.residual[i]
                world[b] = self.ground[i] @ residual
            else:
                world[b] = world[self.parents[b]] @ local[b]
        return world

    def _start_next_cycle(self) -> None:
        end = self._world_ground(self.start, self.xy, self.m, self.turned, self.oriented)
        for ch in self.controller.chains:
            if self.plants[ch.side] is not None:  # F G^-1: the plant carries across the join
                foot = self.world[:, ch.foot]
                self.plants[ch.side] = (
                    self.plants[ch.side] @ foot[self.m] @ similarity_inverse(foot[0])
                )
        self.start, self.cycle, self.frame = end, self.cycle + 1, 0
        self.xy, self.turned, self.oriented = self.start_xy.copy(), 0.0, 0.0

    def step(self) -> FramePose:
        """The next frame (the first call gives frame 0 of cycle 0)."""
        if self.frame == self.m:
            self._start_next_cycle()
        self._ease_parameters()
        params = self.params = self.pending
        i = self.frame + 1  # -1 + 1 = 0 on the first call; a new cycle resumes at frame 1
        if i > 0:
            self.xy, self.turned, self.oriented = self._advance(
                self.xy, self.turned, self.oriented, i, i, params
            )
        self.frame = i
        ground = self._world_ground(self.start, self.xy, i, self.turned, self.oriented)
        delta = ground @ self.ground_inv[i]
        body = self.eased[i] if self.cycle > 0 and i < len(self.eased) else self.world[i]
        c = self.controller
        world = np.where(c.moved[:, None, None], delta @ body, body)
        obj = c.clip.object_matrix[i]
        if c.analysis.carrier == "OBJECT":
            obj = delta @ obj
        shortfall = np.zeros(2)
        legs = []  # (index, chain, plant matrix of the foot, weight)
        for k, chain in enumerate(c.chains):
            foot = self.feet[chain.side]
            if foot.contact[i] == i or (foot.contact[i] >= 0 and self.plants[chain.side] is None):
                self.plants[chain.side] = delta  # touch-down: the plant is this frame's D
            if foot.aim_next[i]:
                plant = self._predicted_delta(foot.next_contact[i])
            else:
                plant = self.plants[chain.side]
            if plant is not None:  # before any plant, the leg stays as carried
                legs.append((k, chain, plant @ self.world[i, chain.foot], foot.weight[i]))
        if legs and len({len(chain.bones) for _, chain, _, _ in legs}) == 1:
            # both legs in one vectorised solve: per-call overhead dominates a single frame
            bones = np.array([list(chain.bones) for _, chain, _, _ in legs])
            solved = solve_leg(
                legs[0][1],
                world[bones],
                np.array([p for *_, p, _ in legs]),
                np.array([w for *_, w in legs]),
            )
            world[bones] = solved.world
            shortfall[[k for k, *_ in legs]] = solved.shortfall
        else:
            for k, chain, plant, weight in legs:
                bones = list(chain.bones)
                solved = solve_leg(chain, world[bones], plant, np.asarray(weight))
                world[bones] = solved.world
                shortfall[k] = solved.shortfall
        return FramePose(
            world=world,
            object_matrix=obj,
            shortfall=shortfall,
            ground=ground,
            cycle=self.cycle,
            frame=i,
        )

    def run(self, schedule) -> list[FramePose]:
        """Frames for whole cycles: `schedule` is a list of (stretch, turn, orientation), one per
        cycle, each set on the cycle's first frame (frame 0 of cycle 0 is included)."""
        self.reset()
        out = []
        for k, params in enumerate(schedule):
            self.set_parameters(*params, at_once=k == 0)
            count = self.n if k == 0 else self.m
            out.extend(self.step() for _ in range(count))
        return out


def chain_contacts(intervals, n: int, cycles: int) -> list[tuple[int, int]]:
    """One foot's contact intervals (cycle indices) over `cycles` chained cycles of n frames
    sharing their join frames; contacts that meet at a join become one."""
    out: list[tuple[int, int]] = []
    for k in range(cycles):
        for a, b in intervals:
            a, b = a + k * (n - 1), b + k * (n - 1)
            if out and a <= out[-1][1] + 1:
                out[-1] = (out[-1][0], max(b, out[-1][1]))
            else:
                out.append((a, b))
    return out
