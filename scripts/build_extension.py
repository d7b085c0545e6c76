"""Build and validate the extension zip with Blender's own extension tool.

Stages ``blender_manifest.toml`` beside the package contents, runs ``extension build``, then
``extension validate`` on the zip. Uses ``blender`` on PATH when there is one, else the same CLI
shipped inside the bpy wheel. Usage: ``python scripts/build_extension.py [--out-dir DIR]``.
"""

from __future__ import annotations

import argparse
import importlib.util
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "mobility_addon"
MANIFEST = ROOT / "blender_manifest.toml"


def extension_command() -> list[str]:
    """The command that runs Blender's extension CLI (build/validate subcommands follow)."""
    blender = shutil.which("blender")
    if blender:
        return [blender, "--background", "--factory-startup", "--command", "extension"]
    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        sys.exit(
            "build_extension: neither a 'blender' binary on PATH nor the bpy wheel found; "
            "run it with the project's virtual environment (python scripts/dev.py build)"
        )
    bpy_dir = Path(spec.origin).parent
    for cli in sorted(bpy_dir.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py")):
        return [sys.executable, str(cli)]
    sys.exit("build_extension: the bpy wheel at %s has no blender_ext.py" % bpy_dir)


def run(cmd: list[str]) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    sys.stdout.write(proc.stdout)
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr)
        sys.exit("build_extension: '%s' failed (exit %d)" % (" ".join(cmd[-3:]), proc.returncode))


def build(out_dir: Path) -> Path:
    manifest = tomllib.loads(MANIFEST.read_text(encoding="utf-8"))
    zip_path = out_dir / ("%s-%s.zip" % (manifest["id"], manifest["version"]))
    out_dir.mkdir(parents=True, exist_ok=True)
    cmd = extension_command()
    with tempfile.TemporaryDirectory() as tmp:
        stage = Path(tmp) / manifest["id"]
        shutil.copytree(PACKAGE, stage, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        shutil.copy2(MANIFEST, stage / MANIFEST.name)
        zip_path.unlink(missing_ok=True)
        run(cmd + ["build", "--source-dir", str(stage), "--output-filepath", str(zip_path)])
    run(cmd + ["validate", str(zip_path)])
    return zip_path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out-dir", type=Path, default=ROOT / "dist", help="where the zip goes")
    args = parser.parse_args(argv)
    print(build(args.out_dir))
    return 0


if __name__ == "__main__":
    sys.exit(main())
