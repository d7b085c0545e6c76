"""Build and validate the extension zip with Blender's own extension tool.

Stages ``blender_manifest.toml`` beside the package contents, runs ``extension build``, then
``extension validate`` on the zip. Uses ``blender`` on PATH when there is one, else the same CLI
shipped inside the bpy wheel. Usage: ``python scripts/build_extension.py [--out-dir DIR]``.

``--platforms`` builds instead one zip per platform that bundles numba and llvmlite (the
optional compiled kernels, ``core.kernels``): their wheels, at the ``kernels`` pins of
pyproject.toml, are downloaded for each platform into ``build/wheels`` (``pip download
--only-binary=:all:``, no dependencies: Blender brings numpy), listed in the staged manifest's
``wheels`` with its ``platforms``, and Blender's ``extension build --split-platforms`` puts
each platform's wheels in its own zip, e.g. ``mobility_addon-0.1.0-windows_x64.zip``.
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
WHEELS = ROOT / "build" / "wheels"
BUNDLED = ("numba", "llvmlite")  # the kernels' packages, at their pyproject pins
# Blender's platform -> the wheel platform tags pip may take for it (numba and llvmlite publish
# these for CPython 3.11; none for Windows on ARM)
PLATFORMS = {
    "windows-x64": ("win_amd64",),
    "macos-x64": ("macosx_10_14_x86_64", "macosx_10_15_x86_64"),
    "macos-arm64": ("macosx_11_0_arm64",),
    "linux-x64": ("manylinux2014_x86_64", "manylinux_2_17_x86_64"),
    "linux-arm64": ("manylinux_2_28_aarch64", "manylinux2014_aarch64"),
}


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


def stage_package(tmp: str, manifest: dict) -> Path:
    stage = Path(tmp) / manifest["id"]
    shutil.copytree(PACKAGE, stage, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    shutil.copy2(MANIFEST, stage / MANIFEST.name)
    return stage


def build(out_dir: Path) -> Path:
    manifest = tomllib.loads(MANIFEST.read_text(encoding="utf-8"))
    zip_path = out_dir / ("%s-%s.zip" % (manifest["id"], manifest["version"]))
    out_dir.mkdir(parents=True, exist_ok=True)
    cmd = extension_command()
    with tempfile.TemporaryDirectory() as tmp:
        stage = stage_package(tmp, manifest)
        zip_path.unlink(missing_ok=True)
        run(cmd + ["build", "--source-dir", str(stage), "--output-filepath", str(zip_path)])
    run(cmd + ["validate", str(zip_path)])
    return zip_path


def bundled_pins() -> list[str]:
    """The pins of the bundled packages, from pyproject's ``kernels`` group."""
    groups = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    pins = groups["optional-dependencies"]["kernels"]
    return [p for p in pins if p.split("==")[0] in BUNDLED]


def platform_wheels(platform: str, pins: list[str]) -> list[Path]:
    """The bundled packages' wheels for one Blender platform, downloaded once into WHEELS."""
    folder = WHEELS / platform
    names = {p.replace("==", "-") for p in pins}  # numba-0.61.2: the start of the file name
    have = [w for w in sorted(folder.glob("*.whl")) if any(w.name.startswith(n) for n in names)]
    if len(have) < len(pins):
        tags = [a for tag in PLATFORMS[platform] for a in ("--platform", tag)]
        proc = subprocess.run(
            [sys.executable, "-m", "pip", "download", "--quiet", "--disable-pip-version-check"]
            + ["--no-deps", "--only-binary=:all:", "--implementation", "cp"]
            + ["--python-version", "3.11", *tags, "--dest", str(folder), *pins],
            capture_output=True,
            text=True,
        )
        if proc.returncode != 0:
            sys.stderr.write(proc.stderr)
            sys.exit("build_extension: no %s wheels of %s" % (platform, ", ".join(pins)))
        have = [w for w in sorted(folder.glob("*.whl")) if any(w.name.startswith(n) for n in names)]
    return have


def with_wheels(text: str, wheels: list[str], platforms: list[str]) -> str:
    """The manifest with top-level ``wheels`` and ``platforms`` before its first table."""
    lines = "wheels = %s\nplatforms = %s\n\n" % (
        "[%s]" % ", ".join('"%s"' % w for w in wheels),
        "[%s]" % ", ".join('"%s"' % p for p in platforms),
    )
    at = text.find("\n[")
    return text + "\n" + lines if at < 0 else text[: at + 1] + lines + text[at + 1 :]


def build_platforms(out_dir: Path) -> list[Path]:
    """One validated zip per platform of PLATFORMS, each bundling that platform's wheels."""
    manifest = tomllib.loads(MANIFEST.read_text(encoding="utf-8"))
    pins = bundled_pins()
    wheels = {p: platform_wheels(p, pins) for p in PLATFORMS}
    out_dir.mkdir(parents=True, exist_ok=True)
    cmd = extension_command()
    prefix = "%s-%s-" % (manifest["id"], manifest["version"])
    for old in out_dir.glob(prefix + "*.zip"):
        old.unlink()
    with tempfile.TemporaryDirectory() as tmp:
        stage = stage_package(tmp, manifest)
        (stage / "wheels").mkdir()
        listed = []
        for files in wheels.values():
            for wheel in files:
                shutil.copy2(wheel, stage / "wheels" / wheel.name)
                listed.append("./wheels/" + wheel.name)
        text = with_wheels(MANIFEST.read_text(encoding="utf-8"), listed, list(PLATFORMS))
        (stage / MANIFEST.name).write_text(text, encoding="utf-8")
        run(
            cmd
            + ["build", "--split-platforms", "--source-dir", str(stage)]
            + ["--output-dir", str(out_dir)]
        )
    zips = [out_dir / ("%s%s.zip" % (prefix, p.replace("-", "_"))) for p in PLATFORMS]
    for zip_path in zips:
        run(cmd + ["validate", str(zip_path)])
    return zips


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out-dir", type=Path, default=ROOT / "dist", help="where the zip goes")
    parser.add_argument(
        "--platforms",
        action="store_true",
        help="one zip per platform bundling numba and llvmlite (the compiled kernels)",
    )
    args = parser.parse_args(argv)
    if args.platforms:
        for zip_path in build_platforms(args.out_dir):
            print("%s  %.1f MB" % (zip_path, zip_path.stat().st_size / 2**20))
        return 0
    print(build(args.out_dir))
    return 0


if __name__ == "__main__":
    sys.exit(main())
