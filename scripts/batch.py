"""Analyse a folder of clips: every .bvh, .fbx, .glb/.gltf and .blend (each armature action of a
.blend, FBX or glTF is a clip; --action NAME_OR_GLOB keeps those it matches), with worker
processes, resumable, one clip's failure never stopping the rest.

    python scripts/mobility_cli.py batch DIR --out OUT [--maps planar,...] [--jobs N] [--action G]
    python scripts/batch.py manifest DIR --out OUT [...]   list the clips (OUT/manifest.json)
    python scripts/batch.py clips --out OUT [--indices 1-10] [--jobs N]   run (some of) them
    python scripts/batch.py merge --out OUT                OUT/library.json and OUT/report.html

The three steps are what ``mobility_cli.py batch`` runs, and the farm template's steps
(farm/mobility_batch.yaml). Results of a clip: OUT/<clip id>/ with analysis.json, the maps'
.npz/.json/.png and <map>_valid.npz (dark-blue parameter sets) in a subfolder per controller
the clip holds (cycle/, start/, stop/, step/), clip.blend (--save-blends) and done.json, the done
record. A clip is written under a temporary name and renamed when complete;
a rerun skips clips whose record says ok or refused with the same input hash, settings and
add-on version, and redoes the rest (failed, changed, never finished). OUT/batch.log has a line
per clip processed (a rerun adds the lines a killed batch could not write, marked 'recovered').

Only the worker imports bpy (and the manifest step, to list a .blend's actions): the process
that runs the workers is plain Python. A worker is one Blender-as-module process (or
``blender -b`` when the batch runs inside Blender) reused for many clips; it reads a clip per
line on stdin and answers on its own stdout, everything Blender prints going to
OUT/.batch/worker-N.log.
"""

from __future__ import annotations

import argparse
import contextlib
import fnmatch
import hashlib
import json
import math
import os
import re
import selectors
import shutil
import subprocess
import sys
import time
import traceback
from collections import deque
from dataclasses import asdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = Path(__file__).resolve()
SUFFIXES = (".bvh", ".fbx", ".glb", ".gltf", ".blend")
MAP_KINDS = ("planar", "orientation", "volume")
MANIFEST, DONE, RESULT, LOG = "manifest.json", "done.json", "analysis.json", "batch.log"
LOCK = ".batch.lock"  # held by the batch writing to OUT (out_lock)
FINISHED = ("ok", "refused")  # records a rerun keeps; "failed" is tried again
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
TAG = "@mobility "  # marks the worker's answers on its channel
KERNEL_CACHE = "mobility_controllers/numba_cache"  # under Blender's user data files
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
from mobility_addon.core.version import addon_version  # noqa: E402


def file_hash(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "_"


def clip_id(rel: str, action: str | None) -> str:
    name = "__".join(slug(part) for part in Path(rel).parts)
    return name + ("--" + slug(action) if action else "")


# --- manifest ------------------------------------------------------------------------------


def input_files(folder: Path, out: Path) -> list[Path]:
    """The clip files under `folder`, sorted, leaving out the batch's own results."""
    out = out.resolve()
    return sorted(
        p
        for p in folder.rglob("*")
        if p.suffix.lower() in SUFFIXES and p.is_file() and out not in p.resolve().parents
    )


def armature_actions() -> list[str]:
    """Names of the open file's actions that key an armature's bones (not our results)."""
    import bpy

    from mobility_addon.blender import compat, results

    bones = {b.name for o in bpy.data.objects if o.type == "ARMATURE" for b in o.data.bones}
    found = []
    for action in bpy.data.actions:
        if results.RESULT_TAG in action:
            continue
        slots = list(getattr(action, "slots", ())) or [None]
        paths = {fc.data_path for slot in slots for fc in compat.fcurves(action, slot)}
        if any(p.startswith('pose.bones["') and p.split('"')[1] in bones for p in paths):
            found.append(action.name)
    return sorted(found)


def blend_actions(path: Path) -> list[str]:
    """The armature actions of a .blend; none for a file Blender cannot read (its one clip
    then fails with Blender's message)."""
    import bpy

    try:
        with quiet():
            bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False)
    except RuntimeError:
        return []
    return armature_actions()


def imported_actions(path: Path) -> list[str]:
    """The armature actions an FBX or glTF file holds (a game asset's Idle, Walk, Run ...), as
    Blender's importer makes them; none for a file it cannot read (its one clip then fails with
    the importer's message)."""
    import bpy

    enable_importers()
    try:
        with quiet():
            bpy.ops.wm.read_homefile(use_empty=True)
            import_file(path)
    except ClipImportError:
        return []
    return armature_actions()


def enable_importers() -> None:
    import bpy

    for module, op in (("io_scene_fbx", "fbx"), ("io_scene_gltf2", "gltf")):
        if not hasattr(bpy.ops.import_scene, op):
            bpy.ops.preferences.addon_enable(module=module)


def import_file(path: Path) -> None:
    """A .bvh, .fbx or .glb/.gltf into the open (empty) file with Blender's own importer."""
    import bpy

    suffix = path.suffix.lower()
    if suffix == ".bvh":
        options = {"update_scene_fps": True, "update_scene_duration": True}
        imported(bpy.ops.import_anim.bvh, str(path), "BVH", **options)
    elif suffix == ".fbx":
        imported(bpy.ops.import_scene.fbx, str(path), "FBX")
    else:
        imported(bpy.ops.import_scene.gltf, str(path), "glTF")


def matching(name: str | None, path: Path, pattern: str | None) -> bool:
    """Whether a clip is one `pattern` (--action: a name or glob) asks for; a BVH's one action
    is named after its file, as Blender's importer names it."""
    if not pattern:
        return True
    return fnmatch.fnmatchcase(name if name is not None else path.stem, pattern)


@contextlib.contextmanager
def quiet():
    """Blender's own lines (on file descriptors 1 and 2) dropped."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    os.dup2(null, 2)
    try:
        yield
    finally:
        for fd, old in zip((1, 2), saved):
            os.dup2(old, fd)
            os.close(old)
        os.close(null)


def make_manifest(folder: Path, out: Path, settings: dict, action: str | None = None) -> dict:
    """Every clip under `folder` with its input hash; written to OUT/manifest.json. Each armature
    action of a .blend, FBX or glTF is a clip (those that do not walk are refused when
    analysed, saying why); `action` (a name or glob) keeps those it matches. Leftovers of killed
    runs (temporary names) are removed: the manifest step runs before any clip."""
    clips, seen = [], set()
    for path in input_files(folder, out):
        rel = path.relative_to(folder).as_posix()
        sha = file_hash(path)
        suffix = path.suffix.lower()
        actions = [None]
        if suffix == ".blend":
            actions = blend_actions(path) or [None]
        elif suffix in (".fbx", ".glb", ".gltf"):
            actions = imported_actions(path) or [None]
        # a .blend's clips are named by their action; an import's when it holds several
        named = suffix == ".blend" or len(actions) > 1
        for name in actions:
            if not matching(name, path, action):
                continue
            cid = clip_id(rel, name if named else None)
            while cid in seen:
                cid += "_"
            seen.add(cid)
            clips.append(
                {
                    "id": cid,
                    "path": str(path.resolve()),
                    "source": rel,
                    "action": name,
                    "sha256": sha,
                }
            )
    manifest = {
        "folder": str(folder.resolve()),
        "settings": settings,
        "action": action,
        "addon_version": addon_version(),
        "clips": clips,
    }
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob("*.partial-*"):
        shutil.rmtree(stale, ignore_errors=True)
    for stale in out.glob("*.old-*"):
        shutil.rmtree(stale, ignore_errors=True)
    write_json(out / MANIFEST, manifest)
    return manifest


def write_json(path: Path, data) -> None:
    """Written whole or not at all."""
    tmp = path.with_name(path.name + ".tmp-%d" % os.getpid())
    tmp.write_text(json.dumps(data, indent=1, allow_nan=False), encoding="utf-8")
    tmp.replace(path)


def read_manifest(out: Path) -> dict:
    return json.loads((out / MANIFEST).read_text(encoding="utf-8"))


# --- done records --------------------------------------------------------------------------


def record_key(clip: dict, manifest: dict) -> dict:
    return {
        "input_sha256": clip["sha256"],
        "settings": manifest["settings"],
        "addon_version": manifest["addon_version"],
    }


def read_record(out: Path, clip: dict) -> dict | None:
    try:
        return json.loads((out / clip["id"] / DONE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def is_done(out: Path, clip: dict, manifest: dict) -> bool:
    record = read_record(out, clip)
    return (
        bool(record)
        and record["status"] in FINISHED
        and record["key"] == record_key(clip, manifest)
    )


def publish(staging: Path, final: Path) -> None:
    """Replace `final` by the complete `staging` folder (renames only)."""
    old = final.with_name(final.name + ".old-%d" % os.getpid())
    if final.exists():
        final.rename(old)
    staging.rename(final)
    shutil.rmtree(old, ignore_errors=True)


def new_record(clip: dict, manifest: dict) -> dict:
    return {
        "clip": clip["id"],
        "source": clip["source"],
        "action": clip["action"],
        "key": record_key(clip, manifest),
        "status": "failed",
        "message": "",
        "timings_s": {},
        "cpu_s": {},
    }


def write_failure(out: Path, clip: dict, manifest: dict, message: str) -> dict:
    """The record of a clip whose worker could not write one (it died)."""
    record = new_record(clip, manifest)
    record["message"] = message
    staging = out / ("%s.partial-%d" % (clip["id"], os.getpid()))
    staging.mkdir(parents=True)
    write_json(staging / DONE, record)
    publish(staging, out / clip["id"])
    return record


# --- the worker (a Blender process) ----------------------------------------------------------


def load_clip(clip: dict):
    """Open or import the clip's file; returns its armature object, the clip's action picked."""
    import bpy

    from mobility_addon.core.errors import MobilityError

    path, suffix = clip["path"], Path(clip["path"]).suffix.lower()
    if suffix == ".blend":
        bpy.ops.wm.open_mainfile(filepath=path, load_ui=False)
    else:
        bpy.ops.wm.read_homefile(use_empty=True)
        import_file(Path(path))
    armatures = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    action = bpy.data.actions.get(clip["action"]) if clip["action"] else None
    if suffix == ".blend" and action is None:
        raise MobilityError("no armature action in this file")
    if clip["action"] and action is None:
        raise MobilityError("the file has no action '%s' any more" % clip["action"])
    if action is not None:
        armatures = [o for o in armatures if keys_bones(action, o)]
    else:
        armatures = [o for o in armatures if o.animation_data and o.animation_data.action]
    if len(armatures) != 1:
        raise MobilityError(
            "%d animated armatures in the file; a batch clip needs exactly one" % len(armatures)
        )
    obj = armatures[0]
    if action is not None:
        obj.mobility.action = action
    bpy.context.view_layer.objects.active = obj
    return obj


class ClipImportError(Exception):
    """An importer could not read a clip's file (one line, without the importer's traceback)."""


def imported(operator, path: str, what: str, **options) -> None:
    """Run a Blender importer on `path`; its failure as one line: the exception that ended its
    traceback (a truncated .bvh), else its own report."""
    try:
        operator(filepath=path, **options)
    except RuntimeError as exc:
        lines = [x.strip() for x in str(exc).splitlines() if x.strip()]
        lines = [x for x in lines if not x.startswith("Location:")]
        said = lines[-1] if "Traceback" in str(exc) and lines else one_line(exc)
        empty = " (the file is empty)" if Path(path).stat().st_size == 0 else ""
        raise ClipImportError(
            "the %s importer cannot read %s%s: %s"
            % (what, Path(path).name, empty, said.removeprefix("Error: "))
        ) from None


def keys_bones(action, obj) -> bool:
    """Whether the action keys any bone of the armature (the object it animates)."""
    from mobility_addon.blender import compat

    slots = list(getattr(action, "slots", ())) or [None]
    bones = obj.data.bones
    return any(
        fc.data_path.startswith('pose.bones["') and fc.data_path.split('"')[1] in bones
        for slot in slots
        for fc in compat.fcurves(action, slot)
    )


def skeleton_of(obj) -> dict:
    """Bone names and rest lengths (the library's, ``blender.library.skeleton_of``) as JSON."""
    from mobility_addon.blender import library

    return {k: list(v) for k, v in asdict(library.skeleton_of(obj)).items()}


class Stages:
    """Wall and CPU seconds (every thread of the worker) of a clip's stages, summed by name
    into the record's ``timings_s`` and ``cpu_s``; `part_of` also counts a stage in a sum
    (load, analysis, maps: the stages the report shows)."""

    def __init__(self, record: dict):
        self.wall, self.cpu = record["timings_s"], record["cpu_s"]

    @contextlib.contextmanager
    def __call__(self, name: str, part_of: str = ""):
        wall, cpu = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            spent = time.perf_counter() - wall, time.process_time() - cpu
            for key in {name, part_of or name}:
                for times, dt in zip((self.wall, self.cpu), spent):
                    times[key] = times.get(key, 0.0) + dt


def analyse_clip(clip: dict, settings: dict, folder: Path, record: dict, threads: int = 0) -> None:
    """Everything a clip's folder holds; fills `record` as it goes. Every controller the clip
    holds gets its maps in a subfolder named by its kind, the clip's own choice first (the one
    analysis.json describes and clip.blend holds); `threads` per map (0: the quality model's
    default)."""
    import bpy

    from mobility_addon.blender import analysis

    stage = Stages(record)
    with stage("load"):
        obj = load_clip(clip)
        record["action"] = analysis.source_action(obj)[0].name  # the action analysed, by name
    with stage("analysis"):
        result = analysis.analyze_object(obj)
        data = result.to_dict()
    with stage("writing", "analysis"):
        write_json(folder / RESULT, data)
    chosen = result.cycle
    record.update(
        kind=chosen.kind,
        frames=[result.frame(chosen.start), result.frame(chosen.end)],
        take_frames=data["frames"],
        fps=data["fps"],
        leg_length_m=data["leg_length_m"],
        contacts={side: len(found) for side, found in data["contacts"].items()},
        skeleton=skeleton_of(obj),
        controllers=[],
    )
    record["controllers"].append(controller_maps(result, settings, folder, stage, threads))
    if settings["save_blends"]:
        with stage("writing", "maps"):
            bpy.ops.wm.save_as_mainfile(filepath=str(folder / "clip.blend"), copy=True)
    for other in result.controllers:
        if other.kind != chosen.kind:
            obj.mobility.controller = other.kind
            with stage("analysis", "maps"):
                found = analysis.analyze_object(obj)
            record["controllers"].append(controller_maps(found, settings, folder, stage, threads))
    record["status"] = "ok"


def controller_maps(result, settings: dict, folder: Path, stage: Stages, threads: int = 0) -> dict:
    """The maps of the controller of the armature's analysis `result`, in a subfolder;
    placed in the scene only when the clip's .blend is saved. The controller is made from
    `result` itself, not read back from the armature (``analysis.build_controller`` would
    analyse the clip a second time to find the same)."""
    import bpy

    from mobility_addon.blender import coverage
    from mobility_addon.core import library
    from mobility_addon.core.controller import Controller
    from mobility_addon.core.grid import MapRequest
    from mobility_addon.core.quality import QualitySettings

    c = result.cycle
    sub = c.kind.lower()
    entry = {
        "kind": c.kind,
        "frames": [result.frame(c.start), result.frame(c.end)],
        "ends": list(library.support_ends(c.kind, result.contacts, c.start, c.end)),
        "maps": {},
    }
    with stage("controller", "maps"):
        controller = Controller(result)
    request = MapRequest(cell=settings["cell"], settings=QualitySettings(workers=threads))
    for kind in settings["maps"]:
        with stage("map_" + kind, "maps"):
            cmap = coverage.compute_map(controller, kind.upper(), request)
            valid = library.valid_parameters(cmap)
        with stage("writing", "maps"):
            paths = coverage.save_map(controller, cmap, folder / sub)
            library.save_parameters(folder / sub / ("%s_valid.npz" % kind), valid)
        if settings["save_blends"]:
            with stage("scene", "maps"):
                coverage.place_map(bpy.context.scene, controller, cmap, kind.upper())
        entry["maps"][kind] = {
            "files": {ext: "%s/%s" % (sub, p.name) for ext, p in paths.items()},
            "valid_parameters": "%s/%s_valid.npz" % (sub, kind),
            "summary": cmap.summary(),
            "dark_blue_share": dark_blue_share(cmap),
        }
    return entry


def dark_blue_share(cmap) -> float:
    """Share of the covered cells that are dark blue (orientation map: all orientations valid)."""
    from mobility_addon.core.quality import VALID

    if cmap.kind == "orientation":
        valid, covered = (cmap.bins == 0).sum(), cmap.covered.sum()
    else:
        valid = sum((layer.classes == VALID).sum() for layer in cmap.layers)
        covered = sum(layer.covered.sum() for layer in cmap.layers)
    return float(valid / covered) if covered else 0.0


def run_clip(clip: dict, manifest: dict, out: Path, threads: int = 0) -> dict:
    """Analyse one clip into a temporary folder, record the outcome, publish the folder."""
    from mobility_addon.core.errors import MobilityError

    record = new_record(clip, manifest)
    record["worker_pid"] = os.getpid()
    staging = out / ("%s.partial-%d" % (clip["id"], os.getpid()))
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    start, cpu = time.perf_counter(), time.process_time()
    try:
        analyse_clip(clip, manifest["settings"], staging, record, threads)
    except MobilityError as exc:
        record.update(status="refused", message=one_line(exc))
    except ClipImportError as exc:
        record["message"] = str(exc)
    except Exception as exc:  # an importer's or the analysis's error: recorded, batch goes on
        record["message"] = "%s: %s" % (type(exc).__name__, one_line(exc))
        traceback.print_exc()
    record["timings_s"]["total"] = time.perf_counter() - start
    record["cpu_s"]["total"] = time.process_time() - cpu
    write_json(staging / DONE, record)
    publish(staging, out / clip["id"])
    return record


def one_line(exc: Exception) -> str:
    text = " ".join(str(exc).split())
    return text[len("Error: ") :] if text.startswith("Error: ") else text or type(exc).__name__


def start_kernels() -> None:
    """The compiled kernels (``core.kernels``) when numba is importable, ready before the first
    map: compiled once per machine (and version of their sources) into a per-user cache (about
    80 CPU-s), which later workers load in a fraction of a second; the first worker compiles,
    the others wait for its lock.
    (The add-on's own background compile would run every worker's first maps on the slower
    numpy route and, from a source tree, compile again in every worker.)"""
    import bpy

    from mobility_addon.core import kernels

    if not kernels.available():
        return
    try:  # (kernels.start keeps a folder in it per version of the kernels' sources)
        cache = Path(bpy.utils.user_resource("DATAFILES", path=KERNEL_CACHE, create=True))
        with held(cache / ".compile.lock"):
            kernels.start(str(cache), background=False)
    except OSError as exc:  # a home folder it cannot write to: every worker compiles its own
        print("no cache for the compiled kernels (%s); compiling them here" % exc, file=sys.stderr)
        kernels.start(None, background=False)


def worker_main() -> int:
    """Answer clips from stdin until it closes; Blender's own output goes to stderr."""
    channel = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)
    import bpy

    import mobility_addon
    from mobility_addon.core import kernels

    bpy.ops.wm.read_factory_settings(use_empty=True)  # no user add-ons beside this repo's
    enable_importers()
    start_kernels()  # before register: its background compile is then not needed
    mobility_addon.register()
    channel.write(TAG + json.dumps({"ready": True, "route": kernels.status()}) + "\n")
    try:
        for line in sys.stdin:
            job = json.loads(line)
            record = run_clip(job["clip"], job["manifest"], Path(job["out"]), job["threads"])
            channel.write(TAG + json.dumps({"record": record}) + "\n")
    finally:
        mobility_addon.unregister()
    return 0


# --- the pool (plain Python) ---------------------------------------------------------------


def worker_command() -> list[str]:
    """Blender's own binary when the batch runs inside Blender, else this Python (bpy wheel)."""
    bpy = sys.modules.get("bpy")
    binary = bpy.app.binary_path if bpy is not None else ""
    if binary and not Path(binary).name.startswith("python"):
        return [binary, "-b", "--factory-startup", "-P", str(SCRIPT), "--", "worker"]
    return [sys.executable, str(SCRIPT), "worker"]


class Worker:
    """One worker process and the clip it is working on."""

    def __init__(self, number: int, logs: Path):
        logs.mkdir(parents=True, exist_ok=True)
        self.log_path = logs / ("worker-%d-%d.log" % (os.getpid(), number))
        env = dict(os.environ)
        for name in THREAD_VARIABLES:  # the workers are the parallelism: one thread each
            env.setdefault(name, "1")
        with self.log_path.open("ab") as log:
            self.proc = subprocess.Popen(
                worker_command(), stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log, env=env
            )
        self.launched = time.perf_counter()
        self.buffer = b""
        self.clip = None
        self.ready = False

    def send(self, job: dict) -> None:
        self.clip = job["clip"]
        with contextlib.suppress(BrokenPipeError):  # it died: its end of file says so next
            self.proc.stdin.write((json.dumps(job) + "\n").encode())
            self.proc.stdin.flush()

    def messages(self) -> tuple[list[dict], bool]:
        """(answers read, whether the process has closed its channel)."""
        chunk = os.read(self.proc.stdout.fileno(), 1 << 16)
        self.buffer += chunk
        *lines, self.buffer = self.buffer.split(b"\n")
        found = [json.loads(x[len(TAG) :]) for x in lines if x.startswith(TAG.encode())]
        return found, not chunk

    def death(self) -> str:
        code = self.proc.wait()
        how = "killed by signal %d" % -code if code < 0 else "exit code %d" % code
        tail = self.log_path.read_text(errors="replace").strip().splitlines()[-2:]
        return "the worker died (%s)%s" % (how, ": " + " | ".join(tail) if tail else "")

    def stop(self) -> None:
        with contextlib.suppress(OSError):
            self.proc.stdin.close()
        self.proc.wait()


def clock(seconds: float) -> str:
    m, s = divmod(round(seconds), 60)
    return "%d:%02d:%02d" % (m // 60, m % 60, s) if m >= 60 else "%d:%02d" % (m, s)


def progress_line(count: int, total: int, record: dict, elapsed: float, done_now: int) -> str:
    eta = elapsed / done_now * (total - count)
    what = record.get("kind", "") if record["status"] == "ok" else record["message"]
    return "[%*d/%d] %-7s %s  %s  %.1f s | elapsed %s  ETA %s" % (
        len(str(total)),
        count,
        total,
        record["status"],
        record["clip"],
        what,
        record["timings_s"].get("total", 0.0),
        clock(elapsed),
        clock(eta),
    )


def log_line(record: dict, note: str = "") -> str:
    stamp = time.strftime("%Y-%m-%dT%H:%M:%S")
    return " ".join(filter(None, (stamp, record["status"], record["clip"], note))) + "\n"


def log_finished_elsewhere(out: Path, done: list[dict]) -> None:
    """Log the done clips batch.log lacks: a batch killed after a worker published a clip but
    before the log had its line (the line says 'recovered')."""
    path = out / LOG
    text = path.read_text(encoding="utf-8") if path.exists() else ""
    logged = {line.split()[2] for line in text.splitlines() if len(line.split()) > 2}
    missing = [c for c in done if c["id"] not in logged]
    if missing:
        with path.open("a", encoding="utf-8") as log:
            for clip in missing:
                log.write(log_line(read_record(out, clip), "recovered"))


def run_clips(out: Path, indices: list[int] | None = None, jobs: int = 0, echo=print) -> dict:
    """Run the manifest's clips (1-based `indices`, default all) that are not done, with `jobs`
    workers (0: one per core). Returns {"records": [...], "startup_s": [...], "routes": [...]},
    start-up = from starting a worker process to its first readiness for a clip, route = how
    its maps are computed (``kernels.status``)."""
    if jobs < 0:
        raise ValueError("--jobs must be 0 (one per core) or more worker processes (got %d)" % jobs)
    manifest = read_manifest(out)
    clips = manifest["clips"]
    chosen = [clips[i - 1] for i in indices if 1 <= i <= len(clips)] if indices else clips
    done = [c for c in chosen if is_done(out, c, manifest)]
    finished = {c["id"] for c in done}
    todo = deque(c for c in chosen if c["id"] not in finished)
    total, skipped = len(chosen), len(done)
    if skipped:
        echo("%d of %d clips already done" % (skipped, total))
        log_finished_elsewhere(out, done)
    jobs = min(jobs or os.cpu_count() or 1, len(todo))
    # the workers are the parallelism: a map's threads share out the cores left (two workers
    # of two threads each on two cores cost about 10 % more CPU a map)
    threads = max(1, (os.cpu_count() or 1) // max(jobs, 1))
    selector = selectors.DefaultSelector()
    records, startups, routes, count, start = [], [], [], skipped, time.perf_counter()
    launched = 0

    def launch():
        nonlocal launched
        launched += 1
        worker = Worker(launched, out / ".batch")
        selector.register(worker.proc.stdout, selectors.EVENT_READ, worker)

    def finish(record):
        nonlocal count
        count += 1
        records.append(record)
        with (out / LOG).open("a", encoding="utf-8") as log:
            log.write(log_line(record))
        echo(progress_line(count, total, record, time.perf_counter() - start, len(records)))

    for _ in range(jobs):
        launch()
    try:
        while selector.get_map():
            for key, _ in selector.select():
                worker = key.data
                answers, closed = worker.messages()
                for answer in answers:
                    if "ready" in answer:
                        worker.ready = True
                        startups.append(time.perf_counter() - worker.launched)
                        routes.append(answer["route"])
                    else:
                        finish(answer["record"])
                        worker.clip = None
                if closed:
                    selector.unregister(worker.proc.stdout)
                    message = worker.death()
                    if worker.clip is not None:
                        finish(write_failure(out, worker.clip, manifest, message))
                    elif not worker.ready:
                        raise RuntimeError("a worker could not start: " + message)
                    if todo:
                        launch()
                elif worker.ready and worker.clip is None:
                    if todo:
                        job = {"clip": todo.popleft(), "manifest": manifest, "out": str(out)}
                        worker.send(dict(job, threads=threads))
                    else:
                        selector.unregister(worker.proc.stdout)
                        worker.stop()
    finally:
        for key in list(selector.get_map().values()):
            key.data.proc.kill()
            key.data.proc.wait()
    return {"records": records, "startup_s": startups, "routes": routes}


# --- merge -----------------------------------------------------------------------------------


def merge(out: Path) -> tuple[Path, Path]:
    """OUT/library.json (the controllers found) and OUT/report.html (every clip) from the done
    records of the manifest's clips."""
    from batch_report import report_html

    from mobility_addon.core import library

    manifest = read_manifest(out)
    rows, entries = [], []
    for clip in manifest["clips"]:
        record = read_record(out, clip) or {
            "clip": clip["id"],
            "source": clip["source"],
            "action": clip["action"],
            "status": "not done",
            "message": "",
            "timings_s": {},
        }
        rows.append(record)
        if record["status"] != "ok":
            continue
        skeleton = library.Skeleton(
            tuple(record["skeleton"]["bones"]), tuple(record["skeleton"]["rest_lengths_m"])
        )
        for c in record["controllers"]:
            entries.append(
                library.LibraryEntry(
                    clip=record["clip"],
                    source=record["source"],
                    action=record["action"],
                    kind=c["kind"],
                    frames=tuple(c["frames"]),
                    fps=record["fps"],
                    leg_length_m=record["leg_length_m"],
                    skeleton=skeleton,
                    valid_parameters={
                        kind: "%s/%s" % (record["clip"], m["valid_parameters"])
                        for kind, m in c["maps"].items()
                    },
                    ends=tuple(c["ends"]) if "ends" in c else None,
                )
            )
    library_path, report_path = out / "library.json", out / "report.html"
    library.save_library(library_path, entries, manifest["addon_version"])
    report_path.write_text(report_html(rows, manifest), encoding="utf-8")
    return library_path, report_path


# --- command line ----------------------------------------------------------------------------


def settings_of(args) -> dict:
    maps = [m for m in (args.maps or "").split(",") if m]
    unknown = sorted(set(maps) - set(MAP_KINDS))
    if unknown:
        raise ValueError("unknown map kind %s; use %s" % (", ".join(unknown), ",".join(MAP_KINDS)))
    if not math.isfinite(args.cell) or args.cell < 0:
        raise ValueError("--cell must be a number of metres >= 0, 0 for the clip's own (got %s)"
                         % args.cell)  # fmt: skip
    return {"maps": maps, "cell": args.cell, "save_blends": args.save_blends}


def yes_no(text: str) -> bool:
    if text not in ("yes", "no"):
        raise argparse.ArgumentTypeError("use yes or no")
    return text == "yes"


def add_options(p: argparse.ArgumentParser) -> None:
    """The options of ``mobility_cli.py batch`` and of the manifest step."""
    p.add_argument("folder", type=Path, help="folder of clips (searched recursively)")
    p.add_argument("--out", type=Path, required=True, help="results folder")
    p.add_argument("--maps", default="", help="maps per clip, e.g. planar,orientation,volume")
    p.add_argument("--cell", type=float, default=0.0, help="map cell in metres (0: from the clip)")
    p.add_argument(
        "--save-blends",
        nargs="?",
        type=yes_no,
        const=True,
        default=False,
        metavar="yes|no",
        help="save each analysed clip's .blend (with its maps)",
    )
    p.add_argument(
        "--action",
        metavar="NAME_OR_GLOB",
        help="only the actions this name or pattern matches (case-sensitive; a BVH's action is "
        "its file name without .bvh); default: every armature action of every file",
    )


def parse_indices(text: str) -> list[int]:
    """'1-3,7' -> [1, 2, 3, 7] (an OpenJD range expression)."""
    found = []
    for part in filter(None, text.replace(" ", "").split(",")):
        a, _, b = part.partition("-")
        found.extend(range(int(a), int(b or a) + 1))
    return found


def lock_first_byte(f, wait: bool = False) -> None:
    """Lock the open file `f` for this process (released when it is closed, or the process
    ends); OSError when another holds it, or with `wait` once the other lets it go."""
    f.seek(0)  # Windows locks bytes from the position: every holder locks the first one
    if os.name != "nt":
        import fcntl

        fcntl.flock(f.fileno(), fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        return
    import msvcrt

    while True:
        try:
            msvcrt.locking(f.fileno(), msvcrt.LK_NBLCK, 1)
            return
        except OSError:
            if not wait:
                raise
            time.sleep(0.2)


@contextlib.contextmanager
def held(path: Path):
    """The lock file `path` held for the duration, waiting for whoever holds it."""
    with path.open("a+", encoding="utf-8") as f:
        lock_first_byte(f, wait=True)
        yield


@contextlib.contextmanager
def out_lock(out: Path):
    """OUT held by this batch for the duration: a second batch on the same folder is refused
    with the first's pid (the lock goes with the process, however it ends)."""
    out.mkdir(parents=True, exist_ok=True)
    f = (out / LOCK).open("a+", encoding="utf-8")
    try:
        lock_first_byte(f)
    except OSError:
        pid = "?"
        with contextlib.suppress(OSError):  # Windows refuses to read a locked byte
            f.seek(0)
            pid = f.read().strip() or "?"
        f.close()
        raise RuntimeError(
            "another batch (pid %s) is writing to %s; wait for it to end or give another --out"
            % (pid, out)
        ) from None
    f.seek(0)
    f.truncate()
    f.write(str(os.getpid()))
    f.flush()
    try:
        yield
    finally:
        f.close()


def run_batch(args, echo=print) -> int:
    """manifest, clips, merge: what ``mobility_cli.py batch`` does, holding OUT."""
    if not args.folder.is_dir():
        raise FileNotFoundError("no such folder: %s" % args.folder)
    settings = settings_of(args)
    if args.jobs < 0:
        raise ValueError("--jobs must be 0 (one per core) or more worker processes (got %d)"
                         % args.jobs)  # fmt: skip
    with out_lock(args.out):
        return _run_batch(args, settings, echo)


def _run_batch(args, settings: dict, echo) -> int:
    manifest = make_manifest(args.folder, args.out, settings, args.action)
    echo("%d clips in %s" % (len(manifest["clips"]), args.folder))
    result = run_clips(args.out, jobs=args.jobs, echo=echo)
    library_path, report_path = merge(args.out)
    failed = sum(r["status"] == "failed" for r in result["records"])
    echo(
        "wrote %s and %s%s"
        % (library_path, report_path, "; %d clips failed" % failed if failed else "")
    )
    return 0


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="batch", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="step", required=True)
    m = sub.add_parser("manifest", help="list the clips into OUT/manifest.json")
    add_options(m)
    m.add_argument("--max-clips", type=int, default=0, help="fail if there are more (farm)")
    c = sub.add_parser("clips", help="analyse the manifest's clips that are not done")
    c.add_argument("--out", type=Path, required=True)
    c.add_argument("--indices", default="", help="1-based clip numbers, e.g. 1-10,12")
    c.add_argument("--jobs", type=int, default=0, help="worker processes (0: one per core)")
    sub.add_parser("merge", help="library.json and report.html").add_argument(
        "--out", type=Path, required=True
    )
    sub.add_parser("worker", help="(internal) one worker process")
    args = p.parse_args(argv)
    if args.step == "worker":
        return worker_main()
    if args.step == "manifest":
        with out_lock(args.out):
            manifest = make_manifest(args.folder, args.out, settings_of(args), args.action)
        count = len(manifest["clips"])
        print("%d clips in %s" % (count, args.folder))
        if args.max_clips and count > args.max_clips:
            print(
                "error: %d clips, more than --max-clips (MaxClips) %d" % (count, args.max_clips),
                file=sys.stderr,
            )
            return 1
    elif args.step == "clips":  # a farm runs chunks of clips at once: they only check OUT
        with out_lock(args.out):
            pass
        run_clips(args.out, parse_indices(args.indices), args.jobs)
    else:
        with out_lock(args.out):
            print("wrote %s and %s" % merge(args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]))
