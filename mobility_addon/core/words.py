"""Wording of messages."""


def count(n: int, noun: str) -> str:
    """'1 frame', '2 frames'."""
    return "%d %s%s" % (n, noun, "" if n == 1 else "s")


def shortfall_summary(worst: float, frames: int) -> str:
    """How far the leg IK fell short in a bake, for its report line."""
    if not frames:
        return "no IK shortfall"
    return "IK shortfall up to %.1f mm on %s" % (1000 * worst, count(frames, "frame"))
