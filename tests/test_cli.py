"""The CLI in bpy-wheel mode: JSON out, one clear error line and a non-zero exit on failure.

Every clean run is also checked for Blender's own "Error:" lines (such as "Not freed memory
blocks" at exit): these tests run on 5.0 and again on 4.5 LTS (``pytest -m blender``)."""

import json

import pytest
from helpers import SAMPLES, run_cli


@pytest.mark.blender
def test_analyze_writes_json(tmp_path):
    out = tmp_path / "a.json"
    proc = run_cli(
        "analyze", "--blend", str(SAMPLES / "accad_sidestep_left.blend"), "--json", str(out)
    )
    assert proc.returncode == 0, proc.stderr
    assert "ACCAD_SidestepLeft: frames 1-266" in proc.stdout
    data = json.loads(out.read_text())
    assert data["carrier"] == "HIPS" and data["frames"] == 266
    assert data["bone_map"]["foot_r"] == "RightFoot"
    # sidestep left: travels mostly to the character's left
    assert data["displacement_right_m"] < -4.0
    assert data["cycle"]["kind"] == "STEP"
    assert (data["cycle"]["frame_start"], data["cycle"]["frame_end"]) == (1, 109)
    assert data["contacts"]["left"][1] == [58, 109]  # SOURCES: left plant 57-108, file frames
    assert set(data["phases"]["strip"]["right"]) <= set("TLSD")


@pytest.mark.blender
@pytest.mark.parametrize(
    "args, message",
    [
        (["analyze", "--blend", "missing.blend"], "no such .blend"),
        (
            ["analyze", "--blend", str(SAMPLES / "accad_walk.blend"), "--object", "Nope"],
            "no object named 'Nope'",
        ),
    ],
)
def test_errors_are_one_line(args, message):
    proc = run_cli(*args)
    assert proc.returncode != 0
    errors = [line for line in proc.stderr.splitlines() if line.startswith("mobility: error:")]
    assert len(errors) == 1 and message in errors[0]


@pytest.mark.blender
def test_deform_step_to_and_steps_save_their_results(tmp_path):
    import bpy

    walk = str(SAMPLES / "accad_walk.blend")
    runs = {
        "deform": ["deform", "--blend", walk, "--stretch", "0.2", "--turn", "20"],
        "step-to": ["step-to", "--blend", walk, "--placement", "1.5", "0.2", "-10"],
        "steps": ["steps", "--blend", walk, "--cycles", "0,0,0;0,30,0"],
    }
    for name, args in runs.items():
        out, saved = tmp_path / (name + ".json"), tmp_path / (name + ".blend")
        proc = run_cli(*args, "--json", str(out), "--save", str(saved))
        data = json.loads(out.read_text())
        # saved either way; a leg falling short of its target (this deform: 5 mm on 2 frames)
        # exits 3 with one warning line
        short = data["shortfall_frames"] > 0
        assert proc.returncode == (3 if short else 0), proc.stderr
        warned = [line for line in proc.stderr.splitlines() if line.startswith("mobility: warn")]
        assert len(warned) == short
        assert data["action"].startswith("ACCAD_Walk [")
        bpy.ops.wm.open_mainfile(filepath=str(saved))
        assert data["action"] in bpy.data.actions
        assert bpy.data.objects["ACCAD_Walk"].animation_data.action.name == data["action"]
    placement = json.loads((tmp_path / "step-to.json").read_text())["end_placement"]
    assert placement["forward_m"] == pytest.approx(1.5, abs=1e-3)
    assert placement["right_m"] == pytest.approx(0.2, abs=1e-3)
    assert placement["facing_deg"] == pytest.approx(-10, abs=0.1)
    assert json.loads((tmp_path / "steps.json").read_text())["cycles"] == 2


@pytest.mark.blender
def test_coverage_writes_the_map_files(tmp_path):
    out = tmp_path / "maps"
    proc = run_cli(
        "coverage",
        "--blend",
        str(SAMPLES / "accad_sidestep_left.blend"),
        "--kind",
        "planar",
        "--out",
        str(out),
        "--json",
        str(tmp_path / "c.json"),
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "c.json").read_text())
    assert data["planar"]["object"] == "ACCAD_SidestepLeft Map Planar"
    assert sorted(p.suffix for p in out.iterdir()) == [".json", ".npz", ".png"]
    assert "fully valid" in data["planar"]["summary"]


@pytest.mark.blender
def test_verbose_logs_what_the_addon_did_to_stderr():
    walk = str(SAMPLES / "accad_walk.blend")
    quiet = run_cli("steps", "--blend", walk, "--count", "2")
    loud = run_cli("--verbose", "steps", "--blend", walk, "--count", "2")
    assert quiet.returncode == loud.returncode == 0, loud.stderr
    assert "mobility: " not in quiet.stderr
    logged = [line for line in loud.stderr.splitlines() if line.startswith("mobility: ")]
    assert any("schedule" in line for line in logged), loud.stderr  # steps' own log line
    # the result is the same, only stderr says more (Blender's timed file-read line aside)
    assert loud.stdout.splitlines()[1:] == quiet.stdout.splitlines()[1:]


@pytest.mark.blender
def test_deform_reports_balance_and_the_pivot(tmp_path):
    """Issue 24: the stop step compressed by 81 % ends with the feet ahead of the hips; the
    deform report (and its JSON) counts the frames off balance, and says whether the feet
    pivoted."""
    out = tmp_path / "d.json"
    stop = str(SAMPLES / "accad_walk_to_stand.blend")
    args = ["deform", "--blend", stop, "--controller", "stop", "--stretch", "-0.885"]
    proc = run_cli(*args, "--turn", "6.9", "--no-pivot-feet", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out.read_text())
    assert data["parameters"]["pivot_feet"] is False
    assert data["quality"]["balance_frames"] > 0
    assert "%d frames off balance" % data["quality"]["balance_frames"] in proc.stdout
    proc = run_cli(*args[:-2], "--stretch", "0", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out.read_text())
    assert data["parameters"]["pivot_feet"] is True
    assert data["quality"]["balance_frames"] == 0 and data["quality"]["classes"] == 0
