"""Wording of messages."""


def count(n: int, noun: str) -> str:
    """'1 frame', '2 frames'."""
    return "%d %s%s" % (n, noun, "" if n == 1 else "s")
