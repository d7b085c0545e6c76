"""The extension's version, read from its manifest (the one source of truth for it)."""

from __future__ import annotations

import tomllib
from pathlib import Path


def addon_version() -> str:
    """The manifest's version: beside the package in the built zip, or in the repository."""
    package = Path(__file__).resolve().parent.parent
    for manifest in (package / "blender_manifest.toml", package.parent / "blender_manifest.toml"):
        if manifest.exists():
            return tomllib.loads(manifest.read_text(encoding="utf-8"))["version"]
    return "unknown"
