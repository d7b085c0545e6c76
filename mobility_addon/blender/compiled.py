"""The optional compiled kernels (``core.kernels``): started in the background when the
extension registers and numba is importable (a per-platform build bundles it), their compile
cache in the extension's user directory, so only the first session compiles."""

from __future__ import annotations

import bpy

from ..core import kernels


def cache_dir() -> str | None:
    """The extension's user directory for the kernels' cache; None when run from a source
    tree (not installed as an extension): the kernels then compile without a cache."""
    package = __package__.rsplit(".", 1)[0]  # the extension's package, above blender/
    try:
        return bpy.utils.extension_path_user(package, path="numba_cache", create=True)
    except ValueError:
        return None


def register():
    if kernels.available():
        kernels.start(cache_dir())


def unregister():
    pass  # compiled kernels stay for the process; a background compile finishes on its own
