"""A mobility controller: one analysed cycle (or step) that deforms to reach placements.

It carries the ground-frame deltas ``D_i = G'_i G_i^-1`` of a deformation onto the bones below
the trajectory's carrier (the root keeps its bob, sway and tilt: ``H' = G' R``), then keeps the
feet planted with the leg IK. Everything is vectorised over parameter samples.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .analysis import ClipAnalysis
from .clip import Clip, forward_kinematics, rest_offsets, subclip
from .contacts import FootContacts
from .cycles import CYCLE, contacts_inside
from .deform import ParameterLimits, PlacementSolution, TrajectoryShape, deform_trajectory
from .deform import end_placement as _end_placement
from .deform import solve_placement as _solve_placement
from .lean import banked_deltas, check_lean, cycle_neighbours
from .legs import (
    FootTiming,
    LegChain,
    SolvedLeg,
    carry_riders,
    enforce_leg,
    joint_rates,
    leg_chains,
    leg_riders,
    lock_offsets,
    plant_anchors,
)
from .phases import ClipPhases, PhaseSettings, clip_phases
from .rotations import affine_inverse, decompose, matrix_to_channels
from .trajectory import GroundTrajectory


@dataclass(frozen=True)
class DeformedPose:
    world: np.ndarray  # (..., N, B, 4, 4) every bone's world matrix
    object_matrix: np.ndarray  # (..., N, 4, 4) the armature object's (moves for OBJECT carriers)
    shortfall: np.ndarray  # (..., N, 2) metres, left and right ankle IK shortfall
    trajectory: GroundTrajectory  # the deformed ground trajectory
    time_scale: np.ndarray  # (...,) frame-time factor: (L + s) / L with keep_speed, else 1
    # with fix_feet, the legs (left, right) in each frame's body frame, as the IK solved them
    # (``legs.enforce_leg``): what the quality model measures (``sampling.QualityModel``)
    legs: tuple[SolvedLeg, ...] = ()


class Controller:
    """Built once from an analysis; deforms its cycle for any number of parameter samples."""

    def __init__(
        self,
        analysis: ClipAnalysis,
        weighting: str = "DISPLACEMENT",
        phase_settings: PhaseSettings = PhaseSettings(),
    ):
        c = analysis.cycle
        self.analysis = analysis
        self.clip: Clip = subclip(analysis.clip, c.start, c.end)
        self.world = forward_kinematics(self.clip)
        n = self.clip.frame_count
        full = analysis.trajectory
        self.trajectory = GroundTrajectory(
            full.xy[c.start : c.end + 1], full.theta[c.start : c.end + 1]
        )
        self.shape = TrajectoryShape.of(self.trajectory, weighting)
        self.ground_inverse = affine_inverse(self.trajectory.matrices())
        self.contacts = FootContacts(
            fps=self.clip.fps,
            frame_count=n,
            floor=analysis.contacts.floor,
            cyclic=False,
            intervals={
                side: tuple((a - c.start, b - c.start) for a, b in found)
                for side, found in contacts_inside(analysis.contacts, c.start, c.end).items()
            },
        )
        self.phases: ClipPhases = clip_phases(self.contacts, phase_settings)
        sk = self.clip.skeleton
        self.chains: tuple[LegChain, LegChain] = leg_chains(sk, analysis.bone_map)
        self.riders = leg_riders(sk, self.chains)
        self.anchors = {
            ch.side: plant_anchors(list(self.contacts.intervals[ch.side]), n) for ch in self.chains
        }
        self.moved = self._carried_bones()
        # how fast the IK's corrections may change, from the capture's own joint speeds
        rates = joint_rates(self.world, self.chains, sk.parents)
        self.timing = {
            ch.side: FootTiming.of(
                self.world,
                ch,
                sk.parents,
                self.phases.codes[ch.side],
                self.phases.weights[ch.side],
                rates,
                facing=self.trajectory.theta,
                anchors=self.anchors[ch.side],
                cyclic=analysis.cycle.kind == CYCLE,
            )
            for ch in self.chains
        }
        self.locks = {
            ch.side: lock_offsets(self._balls(ch), self.phases.codes[ch.side]) for ch in self.chains
        }

    def foot_timing(self, side: str, pivot_feet: bool = True) -> FootTiming:
        timing = self.timing[side]
        return timing if pivot_feet else timing.without_pivot()

    def _balls(self, chain: LegChain) -> np.ndarray:
        """(N, 3) the captured ball of the foot (the toe's head; the ankle without a toe)."""
        return self.world[:, chain.toe if chain.toe >= 0 else chain.foot, :3, 3]

    def plant_balls(self, chain: LegChain, lock_plants: bool) -> np.ndarray:
        """(N, 3) the ball the plants carry: the captured one, pinned with Lock Plants."""
        return self._balls(chain) + (self.locks[chain.side] if lock_plants else 0.0)

    def _carried_bones(self) -> np.ndarray:
        sk = self.clip.skeleton
        if self.analysis.carrier == "OBJECT":
            return np.ones(len(sk.names), dtype=bool)
        top = sk.index(self.analysis.carrier_bone)
        return np.array([i == top or sk.is_ancestor(top, i) for i in range(len(sk.names))])

    @property
    def frame_count(self) -> int:
        return self.clip.frame_count

    @property
    def first_frame(self) -> float:
        """The source clip's first frame (the cycle may start later): where walks start."""
        return float(self.analysis.clip.frames[0])

    @property
    def first_ground(self) -> np.ndarray:
        """(4, 4) the ground frame where the character stands on the source clip's first
        frame: a result that walks somewhere starts there, its cycle carried by ``F G^-1``."""
        return self.analysis.trajectory.matrices()[0]

    @property
    def path_length(self) -> float:
        return self.shape.path_length

    def end_placement(self, stretch, turn, orientation) -> np.ndarray:
        return _end_placement(self.shape, stretch, turn, orientation)

    def solve_placement(
        self, target, limits: ParameterLimits = ParameterLimits()
    ) -> PlacementSolution:
        return _solve_placement(self.shape, target, limits)

    def deltas(self, stretch, turn, orientation) -> tuple[np.ndarray, GroundTrajectory]:
        deformed = deform_trajectory(self.shape, stretch, turn, orientation)
        return deformed.matrices() @ self.ground_inverse, deformed

    def pose(
        self,
        stretch: float | np.ndarray = 0.0,
        turn: float | np.ndarray = 0.0,
        orientation: float | np.ndarray = 0.0,
        fix_feet: bool = True,
        keep_speed: bool = False,
        lock_plants: bool = False,
        lean: float = 0.0,
        pivot_feet: bool = True,
    ) -> DeformedPose:
        """The deformed pose of every bone for parameter arrays of a common shape (...,).
        `lock_plants` pins the ball of each planted foot during support (``legs.lock_offsets``);
        `pivot_feet` swivels a planted foot on its ball where the body turns over it beyond the
        capture (``legs.FootTiming``);
        `lean` banks the body into the turns (``lean``: 0 keeps the capture, 1 is physical)."""
        stretch, turn, orientation = np.broadcast_arrays(
            *(np.asarray(p, dtype=float) for p in (stretch, turn, orientation))
        )
        lean = check_lean(lean)
        delta, deformed = self.deltas(stretch, turn, orientation)
        scale = (
            (self.path_length + stretch) / self.path_length if keep_speed else np.ones_like(stretch)
        )
        body = self.banked(delta, deformed, lean, scale, lock_plants) if lean else delta
        world = np.where(
            self.moved[:, None, None], body[..., :, None, :, :] @ self.world, self.world
        )
        obj = self.clip.object_matrix
        if self.analysis.carrier == "OBJECT":
            obj = body @ obj
        shortfall = np.zeros(stretch.shape + (self.frame_count, 2))
        legs = []
        if fix_feet:
            for k, chain in enumerate(self.chains):
                leg = enforce_leg(
                    self.world,
                    body,
                    chain,
                    self.anchors[chain.side],
                    self.phases.weights[chain.side],
                    self.foot_timing(chain.side, pivot_feet),
                    self.locks[chain.side] if lock_plants else None,
                    plant_delta=delta,  # the plants stay on the unbanked ground
                )
                world[..., list(chain.bones), :, :] = leg.world
                shortfall[..., k] = leg.shortfall
                legs.append(leg.body)
            carry_riders(world, self.world, self.riders)
        return DeformedPose(
            world=world,
            object_matrix=np.broadcast_to(obj, world.shape[:-3] + (4, 4)),
            shortfall=shortfall,
            trajectory=deformed,
            time_scale=scale,
            legs=tuple(legs),
        )

    def banked(self, delta, deformed: GroundTrajectory, lean: float, time_scale, lock_plants):
        """The deltas (..., N, 4, 4) with the lean into turns on their left (``lean``): a gait
        cycle continued by itself, a step between rests; `time_scale` (...,) the frame-time
        factor."""
        before, after = cycle_neighbours(
            deformed.xy, deformed.theta, self.analysis.cycle.kind == CYCLE
        )
        feet = [
            (
                delta[..., self.anchors[ch.side], :, :],
                self.plant_balls(ch, lock_plants),
                self.phases.weights[ch.side],
            )
            for ch in self.chains
        ]
        span = (self.frame_count - 1) * np.asarray(time_scale) / self.clip.fps
        return banked_deltas(
            lean, delta, deformed.xy, before, after, span, self.contacts.floor, feet
        )

    def written_bones(self) -> list[int]:
        """Bones whose keys a deformation rewrites: the carrier bone and the legs."""
        sk = self.clip.skeleton
        bones = [b for ch in self.chains for b in ch.bones]
        if self.analysis.carrier_bone:
            bones.insert(0, sk.index(self.analysis.carrier_bone))
        return bones

    def bone_channels(
        self, world: np.ndarray, object_matrix: np.ndarray, bones: list[int]
    ) -> dict[int, dict]:
        """Local channels (location, rotation in the bone's mode, scale) of world matrices
        (T, B, 4, 4): bone index -> {'location': (T, 3), 'rotation': (T, 4), 'scale': (T, 3)}."""
        sk = self.clip.skeleton
        if not bones:
            return {}
        parents = sk.parents[bones]
        parent = np.where(
            (parents >= 0)[:, None, None],
            world[:, np.maximum(parents, 0)],
            object_matrix[:, None],
        )
        offsets = self.rest_offsets[bones]
        # all the bones at once: (T, k, 4, 4), their rotations by mode
        basis = affine_inverse(parent @ offsets) @ world[:, bones]
        location, rotation, scale = decompose(basis)
        channels = np.empty(rotation.shape[:-2] + (4,))
        modes = [sk.rotation_modes[b] for b in bones]
        for mode in set(modes):
            of = [k for k, m in enumerate(modes) if m == mode]
            reference = self.clip.rotation[0, [bones[k] for k in of]]
            channels[:, of] = matrix_to_channels(rotation[:, of], mode, reference)
        return {
            b: {"location": location[:, k], "rotation": channels[:, k], "scale": scale[:, k]}
            for k, b in enumerate(bones)
        }

    @functools.cached_property
    def rest_offsets(self) -> np.ndarray:
        """(B, 4, 4) each bone's rest relative to its parent's (``clip.rest_offsets``)."""
        return rest_offsets(self.clip.skeleton)
