"""The sidebar panels draw without errors and name only properties and operators that exist.

There is no window in background mode, so the panels draw into a recording layout that checks
every property, operator and operator argument against Blender's RNA."""

import json

import pytest
from helpers import submodule


class OperatorArgs:
    def __init__(self, rna):
        object.__setattr__(self, "_names", set(rna.properties.keys()))

    def __setattr__(self, name, value):
        assert name in self._names, "operator has no property " + name


class RecordingLayout:
    def __init__(self, bpy, log):
        self.bpy, self.log, self.enabled = bpy, log, True

    def _child(self, *args, **kwargs):
        return RecordingLayout(self.bpy, self.log)

    row = column = box = split = _child

    def separator(self, **kwargs):
        pass

    def label(self, text="", **kwargs):
        self.log.append(("label", text))

    def prop(self, data, name, **kwargs):
        assert name in data.bl_rna.properties, "%s has no property %s" % (data, name)
        self.log.append(("prop", name))

    def prop_search(self, data, name, search_data, search_name, **kwargs):
        assert name in data.bl_rna.properties and search_name in search_data.bl_rna.properties
        self.log.append(("prop_search", name))

    def template_list(self, list_type, list_id, data, prop, active_data, active_prop, **kw):
        assert hasattr(self.bpy.types, list_type), list_type
        assert prop in data.bl_rna.properties and active_prop in active_data.bl_rna.properties
        self.log.append(("list", prop))

    def operator(self, idname, **kwargs):
        module, name = idname.split(".")
        op = getattr(getattr(self.bpy.ops, module), name)
        self.log.append(("operator", idname))
        return OperatorArgs(op.get_rna_type())


def draw_all(bpy):
    log = []
    for name in (
        "MOBILITY_PT_main",
        "MOBILITY_PT_bone_map",
        "MOBILITY_PT_analysis",
        "MOBILITY_PT_deform",
        "MOBILITY_PT_follow",
        "MOBILITY_PT_door",
        "MOBILITY_PT_steps",
        "MOBILITY_PT_coverage",
        "MOBILITY_PT_library",
    ):
        cls = getattr(bpy.types, name)
        if hasattr(cls, "poll") and not cls.poll(bpy.context):
            continue
        stand_in = type("Panel", (), {"layout": RecordingLayout(bpy, log)})()
        cls.draw(stand_in, bpy.context)
    return log


@pytest.mark.parametrize("analysed", [False, True])
def test_panels_draw(addon, sample, bpy, analysed):
    obj = sample("accad_walk.blend")
    if analysed:
        bpy.ops.mobility.analyze_clip()
        bpy.ops.mobility.library_add()  # the Library panel with its selected entry
    obj.mobility.use_cycle_list = analysed  # both layouts of the Steps panel
    log = draw_all(bpy)
    ops = {v for k, v in log if k == "operator"}
    assert {
        "mobility.analyze_clip",
        "mobility.deform_clip",
        "mobility.step_to_target",
        "mobility.guess_bone_map",
        "mobility.generate_steps",
        "mobility.coverage_map",
        "mobility.library_add",
        "mobility.library_import",
    } <= ops
    labels = " | ".join(v for k, v in log if k == "label")
    if analysed:
        a = obj.mobility.analysis
        assert "Cycle, frames %d-%d" % (a.cycle_start, a.cycle_end) in labels
        assert "Left: " + a.contacts_l in labels and "L " in labels
        entry = bpy.context.scene.mobility_library.entries[0]
        steps = len(entry["dark_blue"]) // 3  # (S, 3) parameters, stored flat
        assert "Support: r first, r last" in labels and "%d dark-blue steps" % steps in labels
    else:
        assert "Not analysed yet" in labels


def test_main_panel_without_armature(addon, bpy):
    log = draw_all(bpy)
    assert ("label", "Select an armature with a step clip") in log


def test_follow_panel_shows_the_bound_and_the_last_departures(addon, sample, bpy):
    """After a run, the panel states the walk's sharpest dark-blue radius and each departure."""
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    labels = " | ".join(v for k, v in draw_all(bpy) if k == "label")
    assert "Follow a curve to measure how sharply this walk turns" in labels
    follow = obj.mobility.follow
    follow.sharpest_radius, follow.last_curve = 1.58, "Path"
    gone = follow.departures.add()
    gone.start, gone.end, gone.at, gone.distance = 4.3, 5.6, 4.5, 0.38
    log = draw_all(bpy)
    labels = " | ".join(v for k, v in log if k == "label")
    assert "This walk turns down to a 1.6 m radius in dark blue" in labels
    assert "Departs 0.38 m at 4.50 m along the curve (4.30 to 5.60 m)" in labels
    assert ("operator", "mobility.follow_curve") in log


def test_door_panel_shows_the_plan_on_show(addon, sample, bpy):
    """After Open Door, the panel says how the walk was found, which hand holds the handle
    when, and why the other tries were turned down; on the source clip, none of it."""
    obj = sample("door.blend")
    bpy.ops.mobility.analyze_clip()
    source = obj.animation_data.action
    door = obj.mobility.door
    door.door, door.handle, door.goal = (bpy.data.objects[n] for n in ("Door", "Handle", "Goal"))
    log = draw_all(bpy)
    assert ("operator", "mobility.plan_door") in log
    assert not any(v.startswith("Found on try") for k, v in log if k == "label")
    bpy.ops.mobility.plan_door(door="Door", handle="Handle", goal="Goal")
    info = obj.animation_data.action["mobility_door"]
    labels = [v for k, v in draw_all(bpy) if k == "label"]
    found = "Found on try %d (%d walked) in" % (info["tries"], info["walked"])
    assert any(text.startswith(found) for text in labels)
    hand = "left" if info["hand"] == "l" else "right"
    held = "The %s hand holds 'Handle' from frame %d to %d" % (hand, *info["held"])
    assert held in labels
    commonest = json.loads(info["rejections"])
    for cause, n in commonest[: submodule(addon, "blender.panels").REJECTIONS_SHOWN]:
        assert "%d %s" % (n, cause) in labels
    if not commonest:  # found on the first try (issue 24's step sets): the kept causes shown
        info["rejections"] = json.dumps([["a hand out of reach", 7], ["the body in the door", 2]])
        labels = [v for k, v in draw_all(bpy) if k == "label"]
        assert "7 a hand out of reach" in labels and "2 the body in the door" in labels
    obj.animation_data.action = source
    assert not any(v.startswith("Found on try") for k, v in draw_all(bpy) if k == "label")
