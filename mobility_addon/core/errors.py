"""The one error type of the add-on: input that cannot be used, with a message naming the problem
and the fix (clips, doors, curves, libraries, map files alike)."""


class MobilityError(ValueError):
    """Input the add-on cannot use; the message names the problem and the fix."""


ClipError = MobilityError  # the former name, kept for scripts written against it
