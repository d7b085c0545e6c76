"""Live steering (paper, Figure 7): key presses change the amount of deformation, applied from
the next frame on. A plain session fed ``(frame, key)`` events: the modal operator drives it
from the keyboard and the clock, the CLI from a key script; both bake the same frames.

``frame`` is the index of the last frame produced (0 is the first). A press at frame F leaves
frames 0..F as they were and acts from F + 1, eased by the stream's parameter ease. The
parameters stay inside the controller's limits (``ParameterLimits``) and, with a planar map and
"Stay Valid", inside its dark-blue cells: a key that would leave them is refused.

The stream plans ``SteerSettings.lookahead`` frames ahead of the one shown, so that each whole-
cycle solve of the legs (on every press and at every cycle start) is spread over the frames
before it is needed and no tick is slow: a key pressed live after frame F acts after frame
F + lookahead, and is recorded there (the key script that bakes the same frames). A key script
is known ahead: its presses act exactly after their frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .clip import rest_offsets
from .deform import ParameterLimits
from .errors import MobilityError
from .grid import MapGrid
from .quality import VALID
from .rotations import affine_inverse
from .stream import ChainSettings, FramePose, StreamingController, chain_contacts

# key -> (parameter index: stretch, turn, orientation; direction)
NUDGES = {
    "LEFT": (1, 1.0),
    "RIGHT": (1, -1.0),
    "UP": (0, 1.0),
    "DOWN": (0, -1.0),
    "A": (2, 1.0),
    "D": (2, -1.0),
}
PAUSE = "SPACE"
# Frames a headless session may steer, per bone: a steered take is held in memory until it is
# baked, about 710 bytes per bone and frame (100,000 frames of a 22-bone walk: 1.56 GB), so
# this bounds it near 1 GB, as the maps' cell budget does.
MAX_BONE_FRAMES = 1_400_000
KEY_HELP = "Left/Right turn, Up/Down stride, A/D orientation, Space pause, Enter bake, Esc cancel"


@dataclass(frozen=True, kw_only=True)  # by keyword: a new setting cannot shift the others
class SteerSettings:
    turn_step: float = np.radians(10.0)  # rad per cycle, per press
    stretch_step: float = 0.1  # m per cycle, per press
    orientation_step: float = np.radians(10.0)  # rad per cycle, per press
    stay_valid: bool = True  # with a planar map: keep the end inside its dark-blue cells
    # frames planned ahead of the one shown (``StreamingController``): a live key acts this
    # many frames later (0.4 s at 30 fps) and no tick waits for a whole-cycle solve of the legs
    lookahead: int = 12
    limits: ParameterLimits = field(default_factory=ParameterLimits)

    def step(self, index: int) -> float:
        return (self.stretch_step, self.turn_step, self.orientation_step)[index]


@dataclass(frozen=True)
class ValidRegion:
    """The dark-blue cells of a planar map (orientation 0): where one cycle may end, in the
    cycle's start frame."""

    grid: MapGrid
    valid: np.ndarray  # (rows, cols) bool

    @classmethod
    def of(cls, grid: MapGrid, classes) -> ValidRegion:
        """From a planar map's grid and cell classes (rows, cols)."""
        return cls(grid, np.asarray(classes).reshape(grid.shape) == VALID)

    def contains(self, xy) -> bool:
        row, col, inside = self.grid.locate(np.asarray(xy, dtype=float))
        return bool(inside and self.valid[row, col])

    def outline(self) -> np.ndarray:
        """(K, 2, 2) the edges between valid cells and the rest, start frame coordinates."""
        g = self.grid
        padded = np.pad(self.valid, 1)
        segments = []
        # a horizontal edge below row r where the valid state changes between r - 1 and r
        rows, cols = np.nonzero(padded[1:, 1:-1] != padded[:-1, 1:-1])
        for r, c in zip(rows, cols):
            y = g.y0 + r * g.cell
            segments.append(((g.x0 + c * g.cell, y), (g.x0 + (c + 1) * g.cell, y)))
        rows, cols = np.nonzero(padded[1:-1, 1:] != padded[1:-1, :-1])
        for r, c in zip(rows, cols):
            x = g.x0 + c * g.cell
            segments.append(((x, g.y0 + r * g.cell), (x, g.y0 + (r + 1) * g.cell)))
        return np.array(segments, dtype=float).reshape(-1, 2, 2)


def parse_keys(text: str) -> list[tuple[int, str]]:
    """``"0:LEFT,0:LEFT,90:UP"`` -> [(0, 'LEFT'), (0, 'LEFT'), (90, 'UP')], in frame order."""
    events = []
    for item in filter(None, (part.strip() for part in text.split(","))):
        frame, _, key = item.partition(":")
        key = key.strip().upper()
        if key not in NUDGES:
            raise MobilityError(
                "unknown key %r in %r; use %s (a script has no pause: its frames are the "
                "frames produced)" % (key, item, ", ".join(NUDGES))
            )
        try:
            at = int(frame)
        except ValueError:
            raise MobilityError("%r: the frame before ':' must be a whole number" % item) from None
        if at < 0:
            raise MobilityError("%r: frames start at 0" % item)
        events.append((at, key))
    return sorted(events, key=lambda e: e[0])


def _check_steps(settings: SteerSettings, path_length: float) -> None:
    """MobilityError unless every press step is above 0 and within the controller's limits (a
    step beyond them is refused at every press)."""
    lim = settings.limits
    lo, hi = lim.stretch_range(path_length)
    for label, step, most, unit, name in (
        ("stride", settings.stretch_step, max(hi, -lo), 1.0, "m"),
        ("turn", settings.turn_step, lim.turn, np.pi / 180, "deg"),
        ("orientation", settings.orientation_step, lim.orientation, np.pi / 180, "deg"),
    ):
        if not (np.isfinite(step) and 0 < step <= most * (1 + 1e-6)):
            raise MobilityError(
                "a %s step of %.4g %s per press is outside this clip's range: give a step above "
                "0 and at most %.4g %s" % (label, step / unit, name, most / unit, name)
            )


class PoseBasis:
    """Every bone's ``matrix_basis`` (B, 4, 4) from world matrices (B, 4, 4), as one frame's
    pose write needs it (the rest offsets inverted once)."""

    def __init__(self, skeleton):
        parents = skeleton.parents
        # each bone's parent's row among the world matrices and, last, the object matrix
        self.parent_rows = np.where(parents >= 0, parents, len(parents))
        self.offsets_inv = affine_inverse(rest_offsets(skeleton))

    def __call__(self, world: np.ndarray, object_matrix: np.ndarray) -> np.ndarray:
        parent = np.concatenate([world, object_matrix[None]])[self.parent_rows]
        return self.offsets_inv @ affine_inverse(parent) @ world


@dataclass(frozen=True)
class OverlayGeometry:
    """What the viewport overlay draws, world coordinates."""

    footprints: np.ndarray  # (K, 3) balls of the feet where they were planted
    footholds: np.ndarray  # (F, 3) predicted next plants of the feet in the air
    hips: np.ndarray  # (T, 3) the path of the hips
    reach: np.ndarray  # (S, 2, 3) outline of where the current cycle may end
    end: np.ndarray  # (3,) where the current cycle ends with the current parameters


class SteeringSession:
    """One steering run of a controller; see the module doc."""

    def __init__(
        self,
        controller,
        settings: SteerSettings = SteerSettings(),
        region: ValidRegion | None = None,
        chain: ChainSettings = ChainSettings(),
        start: np.ndarray | None = None,
    ):
        _check_steps(settings, controller.path_length)
        self.controller = controller
        self.settings = settings
        self.region = region
        self.stream = StreamingController(controller, chain, lookahead=settings.lookahead)
        self.stream.reset(start)  # the walk's first ground frame (default: where its cycle is)
        self.stream.set_parameters(0.0, 0.0, 0.0, at_once=True)
        self.parameters = np.zeros(3)  # stretch m, turn rad, orientation rad, per cycle
        self.frames: list[FramePose] = []
        self.presses: list[tuple[int, str]] = []  # every steering key, at its frame
        self.refused: list[tuple[int, str, str]] = []  # (frame, key, why) of refused presses
        self.footprints: list[np.ndarray] = []
        self.hips: list[np.ndarray] = []  # ground point of every frame
        self.paused = False
        self.message = ""  # why the last key was refused, else ""
        self._in_contact = dict.fromkeys(self.stream.plan.feet, False)
        self._reach_local = self._reach_outline()

    @property
    def frame(self) -> int:
        """The last frame produced (-1 before the first)."""
        return len(self.frames) - 1

    def _refusal(self, wanted: np.ndarray) -> str:
        s, phi, psi = wanted
        lim = self.settings.limits
        lo, hi = lim.stretch_range(self.controller.path_length)
        if not lo - 1e-9 <= s <= hi + 1e-9:
            return "stride %+.2f m is outside the controller's %+.2f..%+.2f m" % (s, lo, hi)
        if abs(phi) > lim.turn + 1e-9:
            return "turn %+.0f deg is beyond the controller's %.0f" % (
                np.degrees(phi),
                np.degrees(lim.turn),
            )
        if abs(psi) > lim.orientation + 1e-9:
            return "orientation %+.0f deg is beyond the controller's %.0f" % (
                np.degrees(psi),
                np.degrees(lim.orientation),
            )
        region = self.region
        if (
            region is not None
            and self.settings.stay_valid
            and self._valid(region, self.parameters)
            and not self._valid(region, wanted)
        ):
            return "stride %+.2f m, turn %+.0f deg would leave the map's dark blue" % (
                s,
                np.degrees(phi),
            )
        return ""

    def _valid(self, region: ValidRegion, params) -> bool:
        # a chained cycle is also turned back by its own heading change (ChainSettings)
        end = self.controller.end_placement(params[0], params[1] + self.stream.plan.closure, 0.0)
        return region.contains(end[:2])

    def press(self, key: str, after: int | None = None) -> bool:
        """A key acting after frame `after` (default: the last frame planned, the current one
        without a lookahead); False (and `message` says why) when refused."""
        if key == PAUSE:
            self.paused = not self.paused
            return True
        if key not in NUDGES:
            raise MobilityError("not a steering key: %r" % key)
        at = self.stream.planned if after is None else after
        self.presses.append((at, key))
        index, sign = NUDGES[key]
        wanted = self.parameters.copy()
        wanted[index] += sign * self.settings.step(index)
        self.message = self._refusal(wanted)
        if self.message:
            self.refused.append((at, key, self.message))
            return False
        self.parameters = wanted
        stretch, turn, orientation = (float(v) for v in wanted)
        self.stream.set_parameters(stretch, turn, orientation, after=at)
        return True

    def advance(self, count: int = 1) -> list[FramePose]:
        """The next `count` frames (none while paused)."""
        if self.paused:
            return []
        plan = self.stream.plan
        new = []
        for _ in range(count):
            pose = self.stream.step()
            for ch in plan.chains:
                touching = plan.feet[ch.side].contact[pose.frame] >= 0
                if touching and not self._in_contact[ch.side]:
                    self.footprints.append(pose.world[_ball(ch), :3, 3].copy())
                self._in_contact[ch.side] = touching
            new.append(pose)
            self.hips.append(pose.ground[:3, 3].copy())
        self.frames.extend(new)
        return new

    def run(self, events, frames: int) -> SteeringSession:
        """Headless: produce `frames` frames, pressing each (frame, key) after its frame."""
        events = sorted(events, key=lambda e: e[0])
        if frames < 2:
            raise MobilityError("steer at least 2 frames (got %d)" % frames)
        bones = len(self.controller.clip.skeleton.names)
        most = MAX_BONE_FRAMES // bones
        if frames > most:
            raise MobilityError(
                "steer at most %d frames with this %d-bone rig (got %d): a steered take is "
                "held in memory until it is baked, about 1 GB at that length; steer in parts"
                % (most, bones, frames)
            )
        late = [e for e in events if e[0] >= frames]
        if late:
            raise MobilityError(
                "a key at frame %d is past the last frame %d" % (late[0][0], frames - 1)
            )
        pending = list(events)
        for _ in range(frames):
            # pressed before the stream plans past their frame
            while pending and pending[0][0] <= self.frame + self.stream.lookahead:
                at, key = pending.pop(0)
                self.press(key, after=at)
            self.advance(1)
        for at, key in pending:  # after the last frame: recorded, acting on none
            self.press(key, after=at)
        return self

    def motion(self) -> dict:
        """The frames so far as bake input: world, object_matrix, shortfall (T, ...), contacts
        (side -> intervals, indices into the T frames)."""
        t = len(self.frames)
        if t < 2:
            raise MobilityError("nothing steered yet: let at least two frames play before baking")
        n = self.controller.frame_count
        cycles = -(-(t - 1) // (n - 1)) + 1
        contacts = {
            side: [(a, min(b, t - 1)) for a, b in chain_contacts(found, n, cycles) if a <= t - 1]
            for side, found in self.controller.contacts.intervals.items()
        }
        return {
            "world": np.array([f.world for f in self.frames]),
            "object_matrix": np.array([f.object_matrix for f in self.frames]),
            "shortfall": np.array([f.shortfall for f in self.frames]),
            "contacts": contacts,
        }

    def status(self) -> str:
        s, phi, psi = self.parameters
        text = "Steer: stride %+.2f m, turn %+.0f deg, orientation %+.0f deg per cycle" % (
            s,
            np.degrees(phi),
            np.degrees(psi),
        )
        if self.paused:
            text += " (paused)"
        if self.message:
            text += " | refused: " + self.message
        return text

    def _reach_outline(self) -> np.ndarray:
        """(S, 2, 2) in the start frame: the map's dark-blue outline, else the border of the
        end positions the limits allow."""
        if self.region is not None:
            return self.region.outline()
        lim = self.settings.limits
        lo, hi = lim.stretch_range(self.controller.path_length)
        s = np.linspace(lo, hi, 16)
        phi = np.linspace(-lim.turn, lim.turn, 24)
        border = np.concatenate(
            [
                np.stack([s, np.full_like(s, -lim.turn)], -1),
                np.stack([np.full_like(phi, hi), phi], -1),
                np.stack([s[::-1], np.full_like(s, lim.turn)], -1),
                np.stack([np.full_like(phi, lo), phi[::-1]], -1),
            ]
        )
        ends = self.controller.end_placement(border[:, 0], border[:, 1], 0.0)[:, :2]
        return np.stack([ends, np.roll(ends, -1, axis=0)], axis=1)

    def overlay(self) -> OverlayGeometry:
        """The overlay's geometry now (see OverlayGeometry)."""
        plan, shown = self.stream.plan, self.stream.shown
        st = self.stream.state if shown is None else shown  # as on the frame shown
        start = st.start.copy()  # the map's start frame, carried to the current cycle
        start[2, 3] = 0.0  # on the floor, as the maps are

        def placed(xy):
            shape = xy.shape[:-1] + (1,)
            pts = np.concatenate([xy, np.zeros(shape), np.ones(shape)], -1)
            return (pts @ start.T)[..., :3]

        footholds = []
        if self.frames:
            m = plan.last
            for ch in plan.chains:
                foot = plan.feet[ch.side]
                if not foot.aim_next[st.frame]:
                    continue
                target = foot.next_contact[st.frame]
                delta = self.stream.predicted_delta(target, st)
                if target <= m:
                    ball = plan.world[int(target), _ball(ch)]
                else:  # the delta acts on this cycle's frames: carry the next one's back
                    t = int(target - m)
                    ball = plan.ground[m] @ plan.ground_inv[0] @ plan.world[t, _ball(ch)]
                footholds.append((delta @ ball)[:3, 3])
        end = self.controller.end_placement(
            self.parameters[0], self.parameters[1] + plan.closure, 0.0
        )
        return OverlayGeometry(
            footprints=np.array(self.footprints).reshape(-1, 3),
            footholds=np.array(footholds).reshape(-1, 3),
            hips=np.array(self.hips).reshape(-1, 3),
            reach=placed(self._reach_local),
            end=placed(end[:2]),
        )


def _ball(chain) -> int:
    return chain.toe if chain.toe >= 0 else chain.foot
