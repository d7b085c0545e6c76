"""What users run gives numpy's heap-sensitive ufuncs no strided input (``helpers.
HEAP_SENSITIVE``): a result that depends on where the allocator puts the output, an ulp in
about a third of the elements, can flip a map's class or a plan at a threshold."""

import numpy as np
from helpers import append_armature, submodule, watch_heap_sensitive

DEG = np.pi / 180
LIBRARY = ("accad_turn_left_90.blend", "accad_sidestep_right.blend", "accad_walk_to_stand.blend")


def test_what_users_run_gives_numpy_no_strided_input_whose_result_depends_on_the_heap(
    addon, sample, bpy, monkeypatch
):
    """On the door scene (the walk before a door): the analysis and the controller's build,
    the quality model's measures (leaning too), a planar, an orientation and a leaning volume
    map, the step set, a plan on it and on a library of four clips (added as users add them),
    walks along a curve and a corner, the door's plan (its arm and lean), a deformation and
    steps baked leaning (the feet pivoting), a step to a target."""
    strided = watch_heap_sensitive(monkeypatch)
    obj = sample("door.blend")
    assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    sampling, quality = submodule(addon, "core.sampling"), submodule(addon, "core.quality")
    maps, grid = submodule(addon, "core.maps"), submodule(addon, "core.grid")
    rng = np.random.default_rng(2)
    length = controller.path_length
    p = (
        rng.uniform(-0.3, 0.4, 40) * length,
        rng.uniform(-80, 80, 40) * DEG,
        rng.uniform(-60, 60, 40) * DEG,
    )
    for lean in (0.0, 1.0):
        model = sampling.QualityModel(controller, quality.QualitySettings(lean=lean))
        model.measure(*p)
        model.measure_classes(*p)
    maps.planar_map(controller, grid.MapRequest(samples=(12, 12)))
    maps.orientation_map(controller, grid.MapRequest(cells=4, orientations=(-0.5, 0.0, 0.5)))
    leaning = quality.QualitySettings(lean=1.0)
    maps.volume_map(controller, grid.MapRequest(samples=(8, 8), settings=leaning))
    own = submodule(addon, "core.stepsets").step_set(controller)
    planner = submodule(addon, "core.planner")
    target = np.array([0.5, 3.5, -40 * DEG])
    planner.plan_to(target, [own])
    for added in [obj] + [append_armature(bpy, name) for name in LIBRARY]:  # as users add them
        bpy.context.view_layer.objects.active = added
        added.mobility.controller = "CYCLE"
        assert bpy.ops.mobility.analyze_clip() == {"FINISHED"}
        assert bpy.ops.mobility.library_add() == {"FINISHED"}
    bpy.context.view_layer.objects.active = obj
    found = submodule(addon, "blender.library").library_steps(bpy.context.scene, obj)
    planner.plan_to(target, found.sets)
    arc = 3.0 * np.stack([1 - np.cos(np.linspace(0, 1.5, 60)), np.sin(np.linspace(0, 1.5, 60))])
    corner = np.array([[0.0, 0.0], [0.0, 3.0], [-3.0, 3.0]])  # sharper than it turns: departs
    for curve in (arc.T, corner):
        submodule(addon, "core.follow").follow_path(curve, own)
    assert bpy.ops.mobility.plan_door(door="Door", handle="Handle", goal="Goal") == {"FINISHED"}
    bpy.context.view_layer.objects.active = obj
    ops = bpy.ops.mobility
    leaning = {"stretch": 0.1, "turn": 0.5, "orientation": 0.2, "lean": 1.0}
    assert ops.deform_clip(pivot_feet=True, **leaning) == {"FINISHED"}
    assert ops.generate_steps(**leaning) == {"FINISHED"}
    assert ops.step_to_target(target="Goal", go_nearest=True) == {"FINISHED"}
    sites = {}
    for name, shape, strides, where in strided:
        sites.setdefault((where, name), (shape, strides))
    assert not sites, "\n".join(
        "%s np.%s %s strides %s" % (w, n, s, st) for (w, n), (s, st) in sorted(sites.items())
    )
