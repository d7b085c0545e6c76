"""The Plan operator's join check (``blender.plan.JoinCheck``) judges each cycle on its legs as
soon as they are solved: it refuses the cycle the whole chain's heel test refuses, and the
chain it keeps for the bake is the one chained without the check."""

import numpy as np
from helpers import submodule


def test_the_check_on_solved_legs_refuses_what_the_whole_chain_does(addon, sample, bpy):
    """Walks of three cycles, some stretched and turned until a planted heel lifts beyond the
    capture's (refused at their first, second or third cycle, or not at all): the check's
    verdict is ``joins.heel_refused`` of the chain baked whole, a refused cycle's other frames
    are not made, and an accepted plan's frames are the chain's, bit for bit."""
    obj = sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    controller = submodule(addon, "blender.analysis").build_controller(obj).controller
    planner, stream = submodule(addon, "core.planner"), submodule(addon, "core.stream")
    joins, plan = submodule(addon, "core.joins"), submodule(addon, "blender.plan")
    name = controller.analysis.clip.name
    rng = np.random.default_rng(0)
    verdicts = set()
    for _ in range(10):
        params = [tuple(rng.uniform([-0.6, -0.9, -0.6], [0.6, 0.9, 0.6])) for _ in range(3)]
        check = plan.JoinCheck(controller, [], [name])
        got = check([planner.PlannedStep(name, p, (0.0, 0.0, 0.0)) for p in params])
        streamer = stream.StreamingController(controller)
        chain = stream.chained_cycles(streamer, params, True, [0] * 3, controller.first_ground)
        frames = [f for cycle in chain for f in cycle]
        assert got == joins.heel_refused(np.array([f.world for f in frames]), [controller] * 3)
        assert check.made == (3 if got is None else got + 1)  # (cycles judged)
        verdicts.add(got)
        if got is not None:  # stopped on the refused cycle's first frame after its join
            state = check.streamer.state
            assert (state.cycle, state.frame) == (got, 0 if got == 0 else 1)
        else:
            kept = check.accepted[1]
            assert len(kept) == len(frames)
            for x, y in zip(kept, frames):
                assert np.array_equal(x.world, y.world)
                assert np.array_equal(x.shortfall, y.shortfall)
    assert verdicts == {None, 0, 1, 2}
