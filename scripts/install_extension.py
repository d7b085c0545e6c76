"""Install the built extension zip into a throwaway extension repository, as a user would.

Import this before bpy: it points Blender's user resources at a temporary folder so that the
user's real preferences and extensions are never touched.
"""

from __future__ import annotations

import importlib
import os
import tempfile
from pathlib import Path

USER_DIR = Path(
    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="mobility_user_"))
)
REPO = "mobility_local"

import bpy  # noqa: E402  (after the environment is set)


def install(zip_path: Path) -> object:
    """Install and enable the zip; returns the enabled package (``bl_ext.<repo>.<id>``)."""
    prefs = bpy.context.preferences
    prefs.use_preferences_save = False
    if REPO not in {r.module for r in prefs.extensions.repos}:
        prefs.extensions.repos.new(
            name=REPO, module=REPO, custom_directory=str(USER_DIR / REPO), source="USER"
        )
    result = bpy.ops.extensions.package_install_files(
        filepath=str(zip_path), repo=REPO, enable_on_install=True, overwrite=True
    )
    if result != {"FINISHED"}:
        raise RuntimeError("installing %s failed: %s" % (zip_path, result))
    name = "bl_ext.%s.mobility_addon" % REPO
    if name not in prefs.addons:
        raise RuntimeError("the extension installed but is not enabled: " + name)
    return importlib.import_module(name)


def disable(package) -> None:
    """Disable the add-on again (Blender 4.5 as a module hangs at exit while it is enabled)."""
    import addon_utils

    addon_utils.disable(package.__name__)
