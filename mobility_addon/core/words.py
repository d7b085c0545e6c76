"""Wording of messages."""

import math


def count(n: int, noun: str) -> str:
    """'1 frame', '2 frames'."""
    return "%d %s%s" % (n, noun, "" if n == 1 else "s")


def shortfall_summary(worst: float, frames: int) -> str:
    """How far the leg IK fell short in a bake, for its report line."""
    if not frames:
        return "no IK shortfall"
    return "IK shortfall up to %.1f mm on %s" % (1000 * worst, count(frames, "frame"))


def placement_words(right: float, forward: float, turn: float) -> str:
    """'1.43 m forward, 0.33 m left, facing 24.9 deg left' (metres, radians positive left)."""
    deg = math.degrees(turn)
    return "%.2f m %s, %.2f m %s, facing %s" % (
        abs(forward),
        "forward" if forward >= 0 else "back",
        abs(right),
        "right" if right >= 0 else "left",
        "straight on"
        if abs(deg) < 0.05
        else "%.1f deg %s" % (abs(deg), "left" if deg > 0 else "right"),
    )


def bake_report_type(shortfall_frames: int) -> set:
    """A bake's report type: a WARNING the user sees when the legs missed their targets by more
    than the IK tolerance on some frame (the feet do not stand where they should), else INFO."""
    return {"WARNING"} if shortfall_frames else {"INFO"}
