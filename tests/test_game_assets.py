"""Game assets (issue 25, items 5 and 6): a glTF walk loop whose last frame does not repeat its
first, 0.2 m tall, and a glTF with several animations, both through Blender's own glTF
exporter and importer with the default options (scripts/make_clip_variants.py, variants
gltf_open_loop and gltf_actions); the CLI's --action (a name or a glob) and --range."""

import json
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
from helpers import ROOT, SAMPLES, evaluated_world, run_cli, submodule

CLI = ROOT / "scripts" / "mobility_cli.py"
BALLS = ("LeftToeBase", "RightToeBase")


@pytest.fixture(scope="module")
def assets(addon, tmp_path_factory):
    """(folder, manifest entries) of the two game-asset variants, made once."""
    out = tmp_path_factory.mktemp("assets")
    subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "make_clip_variants.py"), "--out", str(out)]
        + ["--only", "accad_walk__gltf_open_loop", "accad_walk__gltf_actions"],
        check=True,
        timeout=300,
    )
    return out, json.loads((out / "variants.json").read_text())["variants"]


def open_armature(bpy, path):
    bpy.ops.wm.open_mainfile(filepath=str(path))
    obj = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    bpy.context.view_layer.objects.active = obj
    return obj


def hips_travel(bpy, first, last):
    """The source walk's own hips travel on the floor between two of its frames (m)."""
    obj = open_armature(bpy, SAMPLES / "accad_walk.blend")
    hips = evaluated_world(bpy, obj, [first, last], ["Hips"])[:, 0, :2, 3]
    return float(np.hypot(*(hips[1] - hips[0])))


def test_an_open_gltf_loop_is_analysed_as_one_cycle(addon, bpy, assets):
    folder, variants = assets
    entry = variants["accad_walk__gltf_open_loop"]
    first, last = entry["source_frames"]  # the loop, its closing frame (first again) dropped
    scale = entry["world_scale"]
    travel = hips_travel(bpy, first, last + 1) * scale  # one loop of the source walk, scaled

    obj = open_armature(bpy, folder / entry["file"])
    source = obj.animation_data.action
    keyed = [round(f) for f in source.curve_frame_range]
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    a = submodule(addon, "blender.analysis").analyze_armature(obj, stored_cycle=True).analysis
    assert a.closed_loop and a.cycle.kind == "CYCLE"
    assert (a.frame(a.cycle.start), a.frame(a.cycle.end)) == (keyed[0], keyed[1] + 1)
    assert a.in_place_speed > 0  # a game loop walks in place: the travel is inferred
    assert 0.15 < 2 * a.leg_length < 0.25  # legs of a 0.2 m character
    assert a.summary.path_length == pytest.approx(travel, rel=0.05)
    assert all(len(found) >= 1 for found in a.contacts.intervals.values())

    # deformed, the closing frame is the first again for every bone, the copied ones too (the
    # hand relative to the hips: far nearer its first frame's place than its last frame's)
    assert bpy.ops.mobility.deform_clip(turn=np.radians(10)) == {"FINISHED"}
    deformed = obj.animation_data.action
    span = [round(f) for f in deformed.frame_range]
    hand = evaluated_world(bpy, obj, [span[0], span[1] - 1, span[1]], ["Hips", "LeftHand"])
    rel = [np.linalg.solve(w[0], w[1])[:3, 3] for w in hand]
    assert np.linalg.norm(rel[2] - rel[0]) < 0.2 * np.linalg.norm(rel[2] - rel[1])
    obj.animation_data.action = source

    # chained, it walks on with its feet on the floor (Blender's pose): never both balls
    # higher than 5 cm of the source's size above its lowest, as in the loop itself
    assert bpy.ops.mobility.generate_steps(count=4, turn=np.radians(15)) == {"FINISHED"}
    result = obj.animation_data.action
    assert result.name == source.name + " [steps]"
    shortfall = np.array([result["mobility_shortfall_l"], result["mobility_shortfall_r"]])
    assert shortfall.max() < 1e-3 * scale

    def heights(action):
        obj.animation_data.action = action
        span = [round(f) for f in action.frame_range]
        world = evaluated_world(bpy, obj, np.arange(span[0], span[1] + 1), list(BALLS))
        return world[:, :, 2, 3]

    own = heights(source)
    floor = own.min()
    chained = heights(result)
    assert len(chained) > 3 * len(own)
    assert not np.all(own - floor > 0.05 * scale, axis=1).any()
    assert not np.all(chained - floor > 0.05 * scale, axis=1).any()


def test_a_closed_loop_and_a_take_are_not_closed_again(addon, bpy):
    """A take's ends jump and a one-loop clip's last frame is its first: neither is an open
    loop (the frames Analyse reports are the action's own)."""
    analysis = submodule(addon, "blender.analysis")
    for blend in ("accad_walk.blend", "cmu_walk.blend", "accad_sidestep_left.blend"):
        obj = open_armature(bpy, SAMPLES / blend)
        a = analysis.analyze_armature(obj).analysis
        keyed = [round(f) for f in obj.animation_data.action.curve_frame_range]
        assert not a.closed_loop and [a.frame(0), a.frame(-1)] == keyed, blend


def test_batch_analyses_every_action_of_a_gltf_and_names_it(addon, assets, tmp_path):
    folder, variants = assets
    entry = variants["accad_walk__gltf_actions"]
    assert entry["action"] == "Idle" and entry["actions"] == ["Idle", "Walk"]  # Idle is active
    clips = tmp_path / "clips"
    clips.mkdir()
    shutil.copy(folder / entry["exported"], clips / "hero.glb")

    def batch(out, *options):
        proc = subprocess.run(
            [sys.executable, str(CLI), "batch", str(clips), "--out", str(out), "--jobs", "1"]
            + list(options),
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert proc.returncode == 0, proc.stderr
        done = {p.parent.name: json.loads(p.read_text()) for p in out.glob("*/done.json")}
        return proc.stdout, done

    stdout, done = batch(tmp_path / "all")
    assert {cid: (r["action"], r["status"]) for cid, r in done.items()} == {
        "hero.glb--Idle": ("Idle", "refused"),  # it does not walk, and says why
        "hero.glb--Walk": ("Walk", "ok"),
    }
    assert "no steady gait cycle" in done["hero.glb--Idle"]["message"]
    assert done["hero.glb--Walk"]["kind"] == "CYCLE" and "2 clips in" in stdout
    library = json.loads((tmp_path / "all" / "library.json").read_text())
    assert [e["action"] for e in library["controllers"]] == ["Walk"]
    html = (tmp_path / "all" / "report.html").read_text()
    head = re.search(r"<tr>(.*?)</tr>", html).group(1)
    assert "<th>Action</th>" in head
    rows = dict(re.findall(r"<td>(hero\.glb--\w+)</td><td>hero\.glb</td><td>(\w+)</td>", html))
    assert rows == {"hero.glb--Idle": "Idle", "hero.glb--Walk": "Walk"}

    stdout, done = batch(tmp_path / "walks", "--action", "W*")
    assert list(done) == ["hero.glb--Walk"] and "1 clips in" in stdout


def test_cli_action_by_glob_and_the_cycle_by_range(addon, assets, tmp_path):
    folder, variants = assets
    blend = folder / variants["accad_walk__gltf_actions"]["file"]
    out = tmp_path / "a.json"
    proc = run_cli("analyze", "--blend", blend, "--action", "W?lk", "--json", out)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(out.read_text())["clip"] == "Walk"
    many = run_cli("analyze", "--blend", blend, "--action", "*")
    assert many.returncode == 1 and "2 actions match '*' (Idle, Walk)" in many.stderr
    none = run_cli("analyze", "--blend", blend, "--action", "Run*")
    assert none.returncode == 1 and "the file has Idle, Walk" in none.stderr

    walk = SAMPLES / "accad_walk.blend"
    proc = run_cli("analyze", "--blend", walk, "--range", "40", "78", "--json", out)
    assert proc.returncode == 0, proc.stderr
    cycle = json.loads(out.read_text())["cycle"]
    assert (cycle["frame_start"], cycle["frame_end"]) == (40, 78) and "by hand" in cycle["reason"]
    steps = run_cli("steps", "--blend", walk, "--range", "40", "78", "--count", "2", "--json", out)
    assert steps.returncode in (0, 3), steps.stderr
    assert json.loads(out.read_text())["frames"] == 2 * (78 - 40) + 1
    bad = run_cli("analyze", "--blend", walk, "--range", "40", "9999")
    assert bad.returncode == 1 and "not within 'ACCAD_Walk''s keyed frames" in bad.stderr
