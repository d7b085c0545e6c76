"""Project tasks on a fresh machine with only Python 3.11: creates or reuses the environments.

    python3 scripts/dev.py demo    # build + install the extension, run the main job on a sample
    python3 scripts/dev.py demo --lts   # the same on Blender 4.5 LTS (.venv45)
    python3 scripts/dev.py test    # the whole suite on bpy 5.0.1 (every core at once), what can
                                   # differ on 4.5 LTS again there, then core with numpy alone,
                                   # then the compiled kernels against the numpy route
    python3 scripts/dev.py build   # build and validate the extension zip (numpy only)
    python3 scripts/dev.py build --platforms   # one zip per platform bundling numba (kernels)
    python3 scripts/dev.py lint    # ruff, and pyright on core

Environments: ``.venv`` (pyproject's ``dev`` pins), ``.venv45`` (``lts`` pins), ``.venv-core``
(``core`` pins: numpy and pytest, no Blender) and ``.venv-numba`` (``kernels`` pins: Blender
with numba, for tests/test_kernels.py), remade when the pins change. Extra arguments
after the task go to the script or to pytest.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import tomllib
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ENVS = {
    "dev": ROOT / ".venv",
    "lts": ROOT / ".venv45",
    "core": ROOT / ".venv-core",
    "kernels": ROOT / ".venv-numba",
}


def env_python(group: str) -> Path:
    """The interpreter of an environment holding exactly the group's pinned packages."""
    pins = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"][
        group
    ]
    env = ENVS[group]
    python = env / "bin" / "python"
    stamp = env / ".pins"
    digest = hashlib.sha256("\n".join(pins).encode()).hexdigest()
    if not (python.exists() and stamp.exists() and stamp.read_text() == digest):
        print("dev: preparing %s with %s" % (env.name, ", ".join(pins)), flush=True)
        venv.create(env, with_pip=True, clear=True)
        subprocess.run(
            [str(python), "-m", "pip", "install", "--quiet", "--disable-pip-version-check", *pins],
            check=True,
        )
        stamp.write_text(digest)
    return python


def run(python: Path, *args: str) -> int:
    return subprocess.run(
        [str(python), *args], cwd=ROOT, env={**os.environ, "PYTHONNOUSERSITE": "1"}
    ).returncode


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in ("demo", "test", "build", "lint"):
        print(__doc__)
        return 2
    task, extra = argv[0], argv[1:]
    if task == "demo":
        group = "lts" if "--lts" in extra else "dev"
        return run(env_python(group), "scripts/demo.py", *[a for a in extra if a != "--lts"])
    if task == "build":
        return run(env_python("dev"), "scripts/build_extension.py", *extra)
    if task == "lint":
        python = env_python("dev")
        return run(python, "-m", "ruff", "check", ".") or run(python, "-m", "pyright")
    # Every environment first: the main suite compares the demo on 4.5 with 5.0's.
    dev, lts, core, kernels = (env_python(g) for g in ("dev", "lts", "core", "kernels"))
    parallel = ("-n", "auto")  # pytest-xdist: a worker per core, each with its own Blender
    code = run(dev, "-m", "pytest", *parallel, *extra)
    if code != 0:
        return code
    print("dev: what can differ on Blender 4.5 LTS, again there (-m lts)", flush=True)
    code = run(lts, "-m", "pytest", *parallel, "-m", "lts", *extra)
    if code != 0:
        return code
    print("dev: core tests again with numpy alone (no Blender)", flush=True)
    code = run(core, "-m", "pytest", *parallel, "-m", "not blender", *extra)
    if code != 0:
        return code
    print("dev: the compiled kernels (numba) against the numpy route", flush=True)
    compiled = ("tests/test_kernels.py", "tests/test_vecmath.py")  # vecmath compiled too
    return run(kernels, "-m", "pytest", *parallel, *compiled, *extra)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
