"""A plan's joins judged on its chain as baked: what the quality model cannot see of one cycle.

The quality model judges each cycle alone, its plants its own. Chained, a foot planted across
a join keeps the plant the cycle before left it (the streamer's ``F G^-1`` carry), so a
stretched, turned cycle followed by another can leave the next one's stance foot where its leg
reaches only by rolling the heel up over the ball (issue 26: a side step turned 60 deg and
stretched -0.85 m into the stop step lifted the heel 79 deg, where the stop step's capture
lifts it 48 at most). ``heel_refused`` finds the first cycle of a chain whose planted heel is
lifted above its capture's own highest on contact frames by more than the quality model's
``heel_margin``: the same measure, on the chain. ``cycle_heel_excess`` judges one cycle of a
chain from its frames, ``solved_heel_excess`` from its legs as soon as they are solved
(``blender.plan.JoinCheck``, the planner's ``accept`` check: ``planner.plan_to`` searches on
past a plan it refuses); ``heel_excess`` and ``heel_refused`` judge a whole chain.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import pairwise

import numpy as np

from .quality import QualitySettings
from .stream import sequence_contacts


def heel_lift(world: np.ndarray, foot: int, toe: int, frames=slice(None)) -> np.ndarray:
    """(T,) how far the heel is lifted (rad) in world bones (T, B, 4, 4), on its `frames` (an
    index, default all): the pitch of the ankle-to-ball line (the foot's head to its toe's)
    below the floor."""
    d = world[frames, toe, :3, 3] - world[frames, foot, :3, 3]
    return np.arctan2(-d[:, 2], np.hypot(d[:, 0], d[:, 1]))


def _highest_lift(controller) -> dict[str, float]:
    """Per side, the capture's highest heel lift on its contact frames (-inf: never planted),
    kept on the controller (its capture does not change)."""
    found = controller.__dict__.get("_highest_heel_lift")
    if found is None:
        found = {}
        for ch in controller.chains:
            on = _planted([(controller.contacts.intervals[ch.side], controller.frame_count)])
            if ch.toe >= 0:
                lift = heel_lift(controller.world, ch.foot, ch.toe)
                found[ch.side] = float(lift[on].max(initial=-np.inf))
        controller.__dict__["_highest_heel_lift"] = found
    return found


def _planted(cycles) -> np.ndarray:
    """(T,) bool: the contact frames of one foot over chained cycles, each (its intervals, its
    frame count), as the bake marks them (``stream.sequence_contacts``)."""
    on = np.zeros(1 + sum(n - 1 for _, n in cycles), dtype=bool)
    for a, b in sequence_contacts(cycles):
        on[max(int(a), 0) : int(b) + 1] = True
    return on


def planted_frames(cycles: Sequence) -> dict[str, np.ndarray]:
    """Per side of chained `cycles` (controllers), its contact frames over the chain (``_planted``):
    what ``cycle_heel_excess`` reads of the cycles, made once for all of a chain's."""
    return {
        ch.side: _planted([(x.contacts.intervals[ch.side], x.frame_count) for x in cycles])
        for ch in cycles[0].chains
    }


def heel_excess(world: np.ndarray, cycles: Sequence) -> np.ndarray:
    """(K,) per chained cycle (its controller, in `cycles`; the chain's frames `world` (T, B, 4,
    4), the cycles sharing their join frames), how far the heel of a planted foot is lifted
    above the cycle's capture's own highest on its contact frames (rad; -inf: no planted frame
    to judge). The chain's contact frames are the bake's; a join frame counts as the earlier
    cycle's, the chain's first frame as none's (the clip's own pose)."""
    starts = np.cumsum([0] + [c.frame_count - 1 for c in cycles])
    planted = planted_frames(cycles)
    return np.array(
        [cycle_heel_excess(world[a + 1 : b + 1], cycles, k, planted)
         for k, (a, b) in enumerate(pairwise(starts))]
    )  # fmt: skip


def cycle_heel_excess(
    world: np.ndarray, cycles: Sequence, k: int, planted: dict | None = None
) -> float:
    """``heel_excess`` of cycle `k` of chained `cycles` from its frames after the join it
    shares with the one before (the first cycle's after its first frame), `world` (n - 1, B,
    4, 4). Of the cycles after it, only the next one's contacts on its first frame (the join,
    which may touch down there) count: a chain is judged cycle by cycle as it is made.
    `planted`: the cycles' ``planted_frames``, when the caller has them."""
    return _excess(cycles, k, planted, lambda ch, judged: heel_lift(world, ch.foot, ch.toe, judged))


def solved_heel_excess(legs: dict, cycles: Sequence, k: int, planted: dict | None = None) -> float:
    """``cycle_heel_excess`` of cycle `k` from its legs as solved (side -> (world (n, b, 4, 4)
    of the chain's bones over the cycle's frames, ...): ``stream.chained_cycles``' `judge`),
    which are its frames' legs: the same lifts, read before its other frames are made."""

    def lift(ch, judged):
        bones = next(x for x in cycles[k].chains if x.side == ch.side).bones
        world = legs[ch.side][0][1:]  # (the frames after the join, as ``cycle_heel_excess``'s)
        return heel_lift(world, bones.index(ch.foot), bones.index(ch.toe), judged)

    return _excess(cycles, k, planted, lift)


def _excess(cycles: Sequence, k: int, planted: dict | None, lift) -> float:
    """``cycle_heel_excess`` with `lift(chain, judged)` the chain's heel lift on the cycle's
    frames after the join that `judged` (a mask of them) picks."""
    out = -np.inf
    c = cycles[k]
    start = sum(x.frame_count - 1 for x in cycles[:k])
    planted = planted_frames(cycles) if planted is None else planted
    for ch in cycles[0].chains:
        highest = _highest_lift(c).get(ch.side, -np.inf)
        if ch.toe < 0 or not np.isfinite(highest):  # (a capture never planting it: no bound)
            continue
        judged = planted[ch.side][start + 1 : start + c.frame_count]
        if judged.any():
            out = max(out, float(lift(ch, judged).max()) - highest)
    return out


def heel_refused(
    world: np.ndarray, cycles: Sequence, settings: QualitySettings = QualitySettings()
) -> int | None:
    """The first cycle of a chain (``heel_excess``) whose planted heel is lifted above its
    capture's highest by more than the quality model's ``heel_margin``, or None."""
    over = np.flatnonzero(heel_excess(world, cycles) > settings.heel_margin)
    return int(over[0]) if len(over) else None
