"""`mobility_cli.py batch` over folders of clips, as a TD runs it: results, library, report, a
real kill and rerun, a dying worker, the Open Job Description template run locally."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from helpers import MOCAP, ROOT, SAMPLES, core, submodule

CLI = ROOT / "scripts" / "mobility_cli.py"
TEMPLATE = ROOT / "farm" / "mobility_batch.yaml"
PROGRESS = re.compile(r"^\[ *(\d+)/(\d+)\] (\w+) +(\S+) .* elapsed \d+:\d\d  ETA \d+:\d\d$")
# A .blend with two armature actions, and one whose armature has no legs (refused).
MAKE_BLENDS = """
import sys, bpy
walk, out = sys.argv[1:3]
bpy.ops.wm.open_mainfile(filepath=walk)
copy = bpy.data.actions[0].copy()
copy.name, copy.use_fake_user = "Walk_Copy", True
bpy.ops.wm.save_as_mainfile(filepath=out + "/two_actions.blend")
bpy.ops.wm.read_homefile(use_empty=True)
obj = bpy.data.objects.new("Stick", bpy.data.armatures.new("Stick"))
bpy.context.scene.collection.objects.link(obj)
bpy.context.view_layer.objects.active = obj
bpy.ops.object.mode_set(mode="EDIT")
obj.data.edit_bones.new("Bone").tail = (0, 0, 1)
bpy.ops.object.mode_set(mode="OBJECT")
for frame in (1, 30):
    obj.pose.bones["Bone"].location.x = frame / 30
    obj.pose.bones["Bone"].keyframe_insert("location", frame=frame)
bpy.ops.wm.save_as_mainfile(filepath=out + "/stick.blend")
"""


def batch(folder, out, *options, check=True):
    proc = subprocess.run(
        [sys.executable, str(CLI), "batch", str(folder), "--out", str(out), *options],
        capture_output=True,
        text=True,
        timeout=180,
    )
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def progress(stdout: str) -> dict:
    """clip id -> status, from the progress lines."""
    return {m[4]: m[3] for m in map(PROGRESS.match, stdout.splitlines()) if m}


def records(out: Path) -> dict:
    return {p.parent.name: json.loads(p.read_text()) for p in out.glob("*/done.json")}


def openjd_cli() -> str | None:
    """`openjd` from $MOBILITY_OPENJD, beside this Python (the dev pins) or on PATH."""
    beside = Path(sys.executable).parent / "openjd"
    found = os.environ.get("MOBILITY_OPENJD") or (str(beside) if beside.exists() else None)
    return found or shutil.which("openjd")


@pytest.fixture(scope="module")
def three(tmp_path_factory):
    """A .blend, and its FBX and glTF round trips (scripts/make_clip_variants.py)."""
    made = tmp_path_factory.mktemp("variants")
    script = ROOT / "scripts" / "make_clip_variants.py"
    only = ["--only", "accad_walk__fbx", "accad_walk__gltf"]
    subprocess.run(
        [sys.executable, str(script), "--out", str(made), *only], check=True, timeout=120
    )
    folder = tmp_path_factory.mktemp("three")
    shutil.copy(SAMPLES / "accad_walk.blend", folder)
    (folder / "exports").mkdir()
    for name in ("accad_walk__fbx.fbx", "accad_walk__gltf.glb"):
        shutil.copy(made / name, folder / "exports")
    return folder


@pytest.fixture(scope="module")
def three_done(three, tmp_path_factory):
    out = tmp_path_factory.mktemp("three_out")
    proc = batch(three, out, "--maps", "planar", "--jobs", "2")
    return out, proc.stdout


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    """Clips of every outcome: two actions in one .blend, a BVH, a legless rig, broken files."""
    folder = tmp_path_factory.mktemp("mixed")
    subprocess.run(
        [sys.executable, "-c", MAKE_BLENDS, str(SAMPLES / "accad_walk.blend"), str(folder)],
        check=True,
        capture_output=True,
        timeout=60,
    )
    (folder / "mocap").mkdir()
    shutil.copy(MOCAP / "accad_f1_b03_walk.bvh", folder / "mocap" / "walk.bvh")
    (folder / "broken.fbx").write_text("not an FBX file")
    (folder / "truncated.blend").write_bytes((SAMPLES / "cmu_walk.blend").read_bytes()[:5000])
    return folder


CLIPS_MIXED = {
    "two_actions.blend--ACCAD_Walk": "ok",
    "two_actions.blend--Walk_Copy": "ok",
    "mocap__walk.bvh": "ok",
    "stick.blend--StickAction": "refused",
    "broken.fbx": "failed",
    "truncated.blend": "failed",
}


@pytest.fixture(scope="module")
def mixed_done(mixed, tmp_path_factory):
    out = tmp_path_factory.mktemp("mixed_out")
    proc = batch(mixed, out, "--jobs", "2", "--save-blends")
    return out, proc.stdout


def test_library_round_trip(tmp_path):
    library = core("library")
    params = {
        "stretch_m": np.array([0.0, 0.1]),
        "turn_rad": np.array([0.0, -0.2]),
        "orientation_rad": np.zeros(2),
    }
    (tmp_path / "walk").mkdir()
    library.save_parameters(tmp_path / "walk" / "planar_valid.npz", params)
    entry = library.LibraryEntry(
        clip="walk",
        source="walks/walk.bvh",
        action=None,
        kind="CYCLE",
        frames=(1, 34),
        fps=120.0,
        leg_length_m=0.93,
        skeleton=library.Skeleton(("Hips", "LeftUpLeg"), (0.1, 0.45)),
        valid_parameters={"planar": "walk/planar_valid.npz"},
    )
    library.save_library(tmp_path / "library.json", [entry], "0.1.0")
    loaded = library.load_library(tmp_path / "library.json")
    assert loaded.entries == (entry,) and loaded.addon_version == "0.1.0"
    back = loaded.parameters(loaded.entries[0], "planar")
    assert all(np.array_equal(back[k], v) for k, v in params.items())


@pytest.mark.blender
def test_every_importer_gives_a_controller_with_maps(three_done):
    out, stdout = three_done
    ids = {
        "accad_walk.blend--ACCAD_Walk",
        "exports__accad_walk__fbx.fbx",
        "exports__accad_walk__gltf.glb",
    }
    assert progress(stdout) == dict.fromkeys(ids, "ok")
    assert "3 clips in" in stdout
    for cid, record in records(out).items():
        folder = out / cid
        assert record["status"] == "ok" and record["kind"] == "CYCLE"
        assert json.loads((folder / "analysis.json").read_text())["cycle"]["kind"] == "CYCLE"
        (cycle,) = record["controllers"]  # a walk cycle and nothing else
        planar = cycle["maps"]["planar"]
        assert cycle["kind"] == "CYCLE" and cycle["frames"] == record["frames"]
        assert {Path(f).suffix for f in planar["files"].values()} == {".npz", ".json", ".png"}
        assert all((folder / f).exists() for f in planar["files"].values())
        assert 0 < planar["dark_blue_share"] < 1
    library = core("library").load_library(out / "library.json")
    assert {e.clip for e in library.entries} == ids
    blend = next(e for e in library.entries if e.source == "accad_walk.blend")
    rest = dict(zip(blend.skeleton.bones, blend.skeleton.rest_lengths_m))
    for entry in library.entries:  # one character through three importers (FBX adds *_end bones)
        lengths = dict(zip(entry.skeleton.bones, entry.skeleton.rest_lengths_m))
        assert set(rest) <= set(lengths)
        np.testing.assert_allclose([lengths[b] for b in rest], list(rest.values()), rtol=0.01)
        assert entry.ends[0] == entry.ends[1] in ("l", "r")  # a cycle lands on one foot twice
        params = library.parameters(entry, "planar")
        assert len(params["stretch_m"]) > 50
        assert np.isfinite(np.stack(list(params.values()))).all()


@pytest.mark.blender
def test_a_batch_map_is_the_map_the_panel_makes(three_done, addon, walk):
    """The batch's planar map of a clip (its workers' threads, its controller) is the one the
    Coverage Map operator computes for it: the same grid, and per cell the same class and the
    parameters reaching it."""
    out, _ = three_done
    record = records(out)["accad_walk.blend--ACCAD_Walk"]
    files = record["controllers"][0]["maps"]["planar"]["files"]
    made, _ = core("mapfiles").load_map(out / record["clip"] / files["npz"])
    coverage, analysis = (submodule(addon, "blender." + m) for m in ("coverage", "analysis"))
    controller = analysis.build_controller(walk).controller
    panel = coverage.compute_map(controller, "PLANAR", coverage.map_request())
    assert made.grid.to_dict() == panel.grid.to_dict() and made.samples == panel.samples
    np.testing.assert_array_equal(made.classes, panel.classes)
    for name in ("stretch", "turn", "hits"):
        np.testing.assert_array_equal(getattr(made, name), getattr(panel, name))


@pytest.mark.blender
def test_failures_are_recorded_and_the_batch_goes_on(mixed_done):
    out, stdout = mixed_done
    assert progress(stdout) == CLIPS_MIXED
    found = records(out)
    assert {cid: r["status"] for cid, r in found.items()} == CLIPS_MIXED
    assert "ASCII FBX files are not supported" in found["broken.fbx"]["message"]
    assert "Failed to read blend file" in found["truncated.blend"]["message"]
    assert found["stick.blend--StickAction"]["message"]
    assert "2 clips failed" in stdout
    for cid, status in CLIPS_MIXED.items():  # --save-blends: the analysed clip, when there is one
        assert (out / cid / "clip.blend").exists() == (status == "ok")
    library = core("library").load_library(out / "library.json")
    assert sorted(e.clip for e in library.entries) == sorted(
        c for c, s in CLIPS_MIXED.items() if s == "ok"
    )


class Table(HTMLParser):
    """The report's table rows: cell texts and image sources."""

    def __init__(self):
        super().__init__()
        self.rows, self.images, self.cell = [], [], None

    def handle_starttag(self, tag, attrs):
        if tag == "tr":
            self.rows.append([])
            self.images.append([])
        elif tag in ("td", "th"):
            self.cell = ""
        elif tag == "img":
            self.images[-1].append(dict(attrs)["src"])

    def handle_endtag(self, tag):
        if tag in ("td", "th"):
            self.rows[-1].append(self.cell.strip())
            self.cell = None

    def handle_data(self, data):
        if self.cell is not None:
            self.cell += data


def report(out: Path) -> list[dict]:
    table = Table()
    table.feed((out / "report.html").read_text())
    head, *rows = table.rows
    return [dict(zip(head, row), images=imgs) for row, imgs in zip(rows, table.images[1:])]


@pytest.mark.blender
def test_report_lists_every_clip(mixed_done, three_done):
    rows = {r["Clip"]: r for r in report(mixed_done[0])}
    assert {c: r["Status"] for c, r in rows.items()} == CLIPS_MIXED
    walk = rows["mocap__walk.bvh"]
    assert (
        walk["Source"] == "mocap/walk.bvh" and walk["Kind"] == "CYCLE" and int(walk["Frames"]) > 100
    )
    assert re.fullmatch(r"left \d+, right \d+", walk["Contacts"])
    assert re.fullmatch(r"\d+-\d+", walk["Cycle"]) and float(walk["Total s"]) > 0
    assert walk["Controllers"] == "CYCLE " + walk["Cycle"]
    assert "Failed to read blend file" in rows["truncated.blend"]["Message"]
    assert rows["stick.blend--StickAction"]["Message"]
    out = three_done[0]
    for row in report(out):
        assert row["Status"] == "ok" and re.fullmatch(r"\d+ %", row["Dark blue"])
        (src,) = row["images"]
        assert (out / src).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.blender
def test_rerun_skips_done_and_redoes_what_changed(mixed, mixed_done, tmp_path):
    folder = tmp_path / "mixed"
    shutil.copytree(mixed, folder)
    out = tmp_path / "out"
    shutil.copytree(mixed_done[0], out)  # records match by clip id, input hash and settings
    shutil.copy(MOCAP / "accad_f1_b22_sidestep_left.bvh", folder / "mocap" / "walk.bvh")
    # a batch killed after a worker published a clip but before the log had its line
    log = out / "batch.log"
    lines = log.read_text().splitlines()
    lost = next(line for line in lines if line.split()[2] == "stick.blend--StickAction")
    log.write_text("".join(line + "\n" for line in lines if line != lost))
    proc = batch(folder, out, "--jobs", "1", "--save-blends")
    redone = progress(proc.stdout)
    assert redone == {"mocap__walk.bvh": "ok", "broken.fbx": "failed", "truncated.blend": "failed"}
    assert "3 of 6 clips already done" in proc.stdout
    again = [line.split()[1:] for line in log.read_text().splitlines()]
    assert [r for r in again if r[1] == "stick.blend--StickAction"] == [
        [lost.split()[1], "stick.blend--StickAction", "recovered"]
    ]
    assert records(out)["mocap__walk.bvh"]["kind"] == "STEP"  # the new file's clip
    library = core("library").load_library(out / "library.json")
    held = {e.kind: e.frames for e in library.entries if e.clip == "mocap__walk.bvh"}
    assert set(held) == {"CYCLE", "START", "STEP"}  # every controller the sidestep holds
    row = next(r for r in report(out) if r["Clip"] == "mocap__walk.bvh")
    assert row["Controllers"] == ", ".join("%s %d-%d" % (k, *held[k]) for k in held)


@pytest.mark.blender
def test_killed_batch_finishes_without_redoing(tmp_path):
    out = tmp_path / "out"
    cmd = [sys.executable, str(CLI), "batch", str(SAMPLES), "--out", str(out), "--jobs", "1"]
    first = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )
    deadline = time.monotonic() + 300  # a safety net: a loaded machine is slow
    while len(list(out.glob("*/done.json"))) < 2:
        assert first.poll() is None and time.monotonic() < deadline
        time.sleep(0.01)
    os.killpg(first.pid, signal.SIGKILL)  # the batch and its worker
    first.wait()
    before = {p.parent.name: p.stat().st_mtime_ns for p in out.glob("*/done.json")}
    clips = len(list(SAMPLES.glob("*.blend")))
    assert 2 <= len(before) < clips
    proc = batch(SAMPLES, out, "--jobs", "1")
    after = {p.parent.name: p.stat().st_mtime_ns for p in out.glob("*/done.json")}
    assert len(after) == clips and all(after[c] == t for c, t in before.items())
    assert set(progress(proc.stdout)) == set(after) - set(before)
    assert "%d of %d clips already done" % (len(before), clips) in proc.stdout
    assert not list(out.glob("*.partial-*"))
    logged = [line.split()[2] for line in (out / "batch.log").read_text().splitlines()]
    assert sorted(logged) == sorted(after)  # every clip processed exactly once


@pytest.mark.blender
def test_a_dying_worker_fails_its_clip_only(tmp_path):
    folder = tmp_path / "clips"
    folder.mkdir()
    for name in ("accad_walk.blend", "cmu_walk.blend", "retarget_walk.blend"):
        shutil.copy(SAMPLES / name, folder)
    out = tmp_path / "out"
    cmd = [
        sys.executable,
        str(CLI),
        "batch",
        str(folder),
        "--out",
        str(out),
        "--jobs",
        "1",
        "--maps",
        "planar",
    ]
    run = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = out / "accad_walk.blend--ACCAD_Walk" / "done.json"
    deadline = time.monotonic() + 300  # a safety net: a loaded machine is slow
    # killed once it works on cmu_walk (its staging folder made), not between two clips
    while not (first.exists() and list(out.glob("cmu_walk.blend--CMU_Walk.partial-*"))):
        assert run.poll() is None and time.monotonic() < deadline
        time.sleep(0.01)
    os.kill(json.loads(first.read_text())["worker_pid"], signal.SIGKILL)  # busy with cmu_walk
    stdout, stderr = run.communicate(timeout=600)
    assert run.returncode == 0, stderr
    found = records(out)
    dead = found["cmu_walk.blend--CMU_Walk"]
    assert dead["status"] == "failed"
    assert dead["message"].startswith("the worker died (killed by signal 9)")
    assert found["retarget_walk.blend--Retarget_Walk"]["status"] == "ok"
    assert progress(stdout)["cmu_walk.blend--CMU_Walk"] == "failed"


def test_template_passes_openjd_check():
    cli = openjd_cli()
    if cli is None:
        pytest.skip("openjd-cli is not installed (pyproject's dev pins)")
    proc = subprocess.run([cli, "check", str(TEMPLATE)], capture_output=True, text=True)
    assert proc.returncode == 0 and "passes validation" in proc.stdout, proc.stdout + proc.stderr


def summary(out: Path, cid: str) -> dict:
    """What a clip's results say, without timings and process ids."""
    record = json.loads((out / cid / "done.json").read_text())
    for name in ("timings_s", "cpu_s", "worker_pid"):
        record.pop(name)
    arrays = {}
    for name in sorted(p.name for p in (out / cid).glob("*.npz")):
        with np.load(out / cid / name) as data:
            arrays.update({name + ":" + k: data[k] for k in data.files})
    return {
        "record": record,
        "analysis": json.loads((out / cid / "analysis.json").read_text()),
        "arrays": arrays,
    }


@pytest.mark.blender
def test_openjd_run_equals_batch(three, three_done, tmp_path):
    cli = openjd_cli()
    if cli is None:
        pytest.skip("openjd-cli is not installed (pyproject's dev pins)")
    out = tmp_path / "farm_out"
    params = {
        "ClipFolder": three,
        "OutputFolder": out,
        "MobilityRoot": ROOT,
        "Python": sys.executable,
        "Maps": "planar",
        "MaxClips": 4,
        "ChunkSize": 2,
    }
    args = [a for k, v in params.items() for a in ("-p", "%s=%s" % (k, v))]
    proc = subprocess.run(
        [cli, "run", str(TEMPLATE), *args], capture_output=True, text=True, timeout=180
    )
    assert proc.returncode == 0 and "Session ended successfully" in proc.stdout, proc.stdout
    local = three_done[0]
    ids = sorted(p.parent.name for p in local.glob("*/done.json"))
    assert sorted(p.parent.name for p in out.glob("*/done.json")) == ids
    for cid in ids:
        a, b = summary(local, cid), summary(out, cid)
        assert a["record"] == b["record"] and a["analysis"] == b["analysis"]
        assert a["arrays"].keys() == b["arrays"].keys()
        for k, v in a["arrays"].items():
            np.testing.assert_array_equal(v, b["arrays"][k], err_msg=k)
    assert json.loads((out / "library.json").read_text()) == json.loads(
        (local / "library.json").read_text()
    )
    assert len(report(out)) == 3
