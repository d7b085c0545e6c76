"""The streaming controller in core: the same as the batch deformation for one cycle, and
parameters that change at any frame take effect from the next one without a pop."""

import numpy as np
import pytest
from helpers import submodule, watch_heap_sensitive

# a chain of sharp turns (the joins' travel eased over windows before them) alternating between
# a controller and its copy, the streamer's second
SHARP_TURNS = [(0.1, 0.6, 0.0), (0.0, -0.7, 0.2), (-0.1, 0.7, -0.2), (0.1, 0.0, 0.0)]
TWO_CONTROLLERS = [0, 1, 0, 1]


def _two_streamers(stream, controller):
    """Two streamers alike over the controller and its copy (``TWO_CONTROLLERS``)."""
    return (
        stream.StreamingController(controller, stream.ChainSettings(), [controller])
        for _ in range(2)
    )


@pytest.fixture
def controller(addon, sample, bpy):
    sample("accad_walk.blend")
    bpy.ops.mobility.analyze_clip()
    glue = submodule(addon, "blender.analysis")
    return glue.build_controller(bpy.context.active_object).controller


def streamer(addon, controller, **settings):
    stream = submodule(addon, "core.stream")
    return stream.StreamingController(controller, stream.ChainSettings(**settings))


@pytest.mark.parametrize("lean", [0.0, 1.0])
def test_one_cycle_streamed_equals_the_batch_deformation(addon, controller, lean):
    s = streamer(addon, controller, close_heading=False, lean=lean)
    params = (0.25, 0.5, -0.3)
    frames = s.run([params])
    batch = controller.pose(*params, lean=lean)
    world = np.array([f.world for f in frames])
    assert len(frames) == controller.frame_count
    np.testing.assert_allclose(world, batch.world, atol=1e-6)
    # both legs in one IK call: the same arithmetic in another order, a nanometre at most
    np.testing.assert_allclose([f.shortfall for f in frames], batch.shortfall, atol=1e-9)


@pytest.mark.parametrize("ease", [0.0, 0.2])
def test_a_change_takes_effect_from_the_next_frame(addon, controller, ease):
    steady = streamer(addon, controller, parameter_ease=ease)
    steered = streamer(addon, controller, parameter_ease=ease)
    for s in (steady, steered):
        s.run([(0.0, 0.0, 0.0)])
        for _ in range(5):
            s.step()
    steered.set_parameters(0.0, 1.0, 0.0)  # a left turn of 1 rad per cycle

    def yaw(frame):
        return np.arctan2(frame.ground[1, 0], frame.ground[0, 0])

    gained = [yaw(b) - yaw(a) for a, b in ((steady.step(), steered.step()) for _ in range(10))]
    # each frame turns by its share of the motion, k_i - k_{i-1} (1 / M for uniform weights):
    # the steered frames are 6..15 of the second cycle
    per_frame = np.diff(controller.shape.fractions, prepend=0.0)[5:15]
    ramp = round(ease * controller.clip.fps)  # frames to reach the new turn rate
    rate = np.minimum(np.arange(1, 11) / max(ramp, 1), 1.0)
    np.testing.assert_allclose(gained, np.cumsum(per_frame * rate), rtol=1e-9)
    assert gained[0] > 0  # it starts on the very next frame


def test_random_steering_never_pops(addon, controller):
    s = streamer(addon, controller)
    rng = np.random.default_rng(3)
    frames = []
    for k in range(300):
        if k % 7 == 0:
            s.set_parameters(rng.uniform(-0.2, 0.2), rng.uniform(-0.7, 0.7), rng.uniform(-0.4, 0.4))
        frames.append(s.step())
    world = np.array([f.world for f in frames])
    source = controller.world

    def jerkiness(w):  # per joint, the largest change of velocity from one frame to the next
        return np.linalg.norm(np.diff(w[..., :3, 3], n=2, axis=0), axis=-1).max(axis=0)

    excess = jerkiness(world) - jerkiness(source)
    print("\nworst velocity jump beyond the capture's own: %.1f mm/frame" % (1000 * excess.max()))
    # a hard IK clamp or knee flip jumped by 6-11 cm here; what is left (about 3 cm) is the
    # departing ease catching up with a foot that was held back by a stretched step
    assert excess.max() < 0.04
    with pytest.raises(ValueError, match="finite"):
        s.set_parameters(float("nan"), 0.0, 0.0)


def test_a_join_between_two_controllers_is_a_join_between_two_cycles_of_one(addon, controller):
    """Cycles taken alternately from two controllers that are the same clip chain exactly as
    one controller's cycles do: the cross-controller join (eased from the other controller's
    end pose, its plants carried by the other's F over this one's G) is the same join."""
    steps = submodule(addon, "blender.steps")
    schedule = [(0.1, 0.3, 0.0), (0.0, -0.2, 0.1), (-0.1, 0.0, 0.0), (0.0, 0.4, -0.1)]
    one = steps.chain(streamer(addon, controller), schedule, at_once=True)
    stream = submodule(addon, "core.stream")
    two = stream.StreamingController(controller, stream.ChainSettings(), [controller])
    mixed = steps.chain(two, schedule, at_once=True, sequence=[0, 1, 0, 1])
    assert len(mixed) == len(one) == 4 * (controller.frame_count - 1) + 1
    np.testing.assert_allclose([f.world for f in mixed], [f.world for f in one], atol=1e-9)
    np.testing.assert_allclose([f.shortfall for f in mixed], [f.shortfall for f in one], atol=1e-9)
    with pytest.raises(ValueError, match="no controller 2"):
        two.choose(2)


def test_a_chain_chooses_each_next_cycle_before_its_first_frame(addon, controller):
    """A chain knows its next cycle as a cycle's first frame is planned (``choose`` with
    `next_frame`): its legs are solved once, knowing the join ahead, not once without it for
    the first frame and again with it for the rest; the frames are those of the next cycle
    chosen on the second frame instead (the join's easing, which starts after it, does not
    reach back to the first frame's legs), within a nanometre."""
    stream = submodule(addon, "core.stream")
    schedule, sequence, start = SHARP_TURNS, TWO_CONTROLLERS, controller.first_ground
    chained, stepped = _two_streamers(stream, controller)
    made = [f for c in stream.chained_cycles(chained, schedule, True, sequence, start) for f in c]
    stepped.reset(start)
    frames = []
    for k, params in enumerate(schedule):
        stepped.set_parameters(*params, at_once=True)
        frames.append(stepped.step())
        if k + 1 < len(schedule):  # chosen on the cycle's second frame
            stepped.choose(sequence[k + 1], schedule[k + 1])
        frames.extend(stepped.steps(controller.frame_count - 1 - (k > 0)))
    assert len(made) == len(frames) == 4 * (controller.frame_count - 1) + 1
    assert any(before for _, before, _ in chained.state.windows)  # (joins eased before them)
    np.testing.assert_allclose([f.world for f in made], [f.world for f in frames], atol=1e-9)
    np.testing.assert_allclose(
        [f.shortfall for f in made], [f.shortfall for f in frames], atol=1e-9
    )
    # each solve of the legs is waited for by the step of its first frame (no lookahead)
    assert chained.waited == len(schedule)
    assert stepped.waited == 2 * len(schedule) - 1


def test_legs_solved_ahead_hold_through_a_ramp(addon, controller):
    """The legs are solved over the cycle only when the parameters are set (or a cycle starts),
    the frames ahead predicted along the parameter ramp, from the legs as the cycle carries them
    (made once per controller and the one before it, kept on the streamer): every frame equals
    a stream that makes all of it afresh on every frame."""
    stream = submodule(addon, "core.stream")
    cached, fresh = _two_streamers(stream, controller)
    rng = np.random.default_rng(5)
    solves = 0
    for k in range(90):
        if k % 13 == 4:
            params = rng.uniform(-0.2, 0.2), rng.uniform(-0.6, 0.6), rng.uniform(-0.3, 0.3)
            cached.set_parameters(*params)
            fresh.set_parameters(*params)
        if k % 37 == 3:  # the next cycle from the other controller
            cached.choose(1 - cached.state.controller)
            fresh.choose(1 - fresh.state.controller)
        before = cached.state.legs
        fresh.state.legs = None
        fresh._carried.clear()
        a, b = cached.step(), fresh.step()
        solves += cached.state.legs is not before
        np.testing.assert_allclose(a.world, b.world, atol=1e-9)
        np.testing.assert_allclose(a.shortfall, b.shortfall, atol=1e-9)
    assert solves <= 7 + 3 + 3  # once per set, per choice and per cycle, not per ramp frame


@pytest.mark.parametrize(
    "blend", ["accad_walk.blend", "accad_turn_left_90.blend", "cmu_walk.blend"]
)
def test_a_stream_planned_ahead_gives_the_same_frames_without_waiting(addon, sample, bpy, blend):
    """With a lookahead the streamer plans frames ahead and spreads each whole-cycle solve of
    the legs (on every parameter set, at every cycle start) and the lean's bank over the steps
    before its frame: parameters set after the same frames give the same frames as without
    one, bit for bit, frame by frame (8 cycles of a walk and of a turning clip, 2 of CMU's
    120 fps walk, a key every 10 frames, a lean), and no step but the first waits for a
    solve."""
    sample(blend)
    bpy.ops.mobility.analyze_clip()
    controller = submodule(addon, "blender.analysis").build_controller(bpy.context.active_object)
    stream = submodule(addon, "core.stream")
    settings = stream.ChainSettings(lean=0.5)
    plain = stream.StreamingController(controller.controller, settings)
    ahead = stream.StreamingController(controller.controller, settings, lookahead=12)
    rng = np.random.default_rng(7)
    keys = {f: rng.uniform([-0.2, -0.6, -0.3], [0.2, 0.6, 0.3]) for f in range(0, 300, 10)}
    pending = {id(s): sorted(keys) for s in (plain, ahead)}
    for f in range(300):
        for s in (plain, ahead):  # each key set before its frame is planned
            while pending[id(s)] and pending[id(s)][0] <= f - 1 + s.lookahead:
                at = pending[id(s)].pop(0)
                s.set_parameters(*keys[at], after=at)
        a, b = plain.step(), ahead.step()
        assert ahead.planned == f + 12 and plain.planned == f
        assert (a.cycle, a.frame) == (b.cycle, b.frame)
        np.testing.assert_array_equal(b.world, a.world)
        np.testing.assert_array_equal(b.shortfall, a.shortfall)
    cycles = 300 // (controller.controller.frame_count - 1)
    assert plain.waited >= len(keys) + cycles - 1  # every solve in the step that needs it
    assert ahead.waited == 1  # the first frame's
    with pytest.raises(ValueError, match="planned already"):
        ahead.set_parameters(0.0, 0.0, 0.0, after=ahead.planned - 1)
    schedule = [keys[0], keys[10], keys[20]]  # whole cycles: each set for its first frame
    np.testing.assert_array_equal(
        [f.world for f in ahead.run(schedule)], [f.world for f in plain.run(schedule)]
    )


def _keyed_stream(stream, controller, lookahead: int) -> tuple[list, list]:
    """300 frames of a leaning stream with a key every 10 frames, each set before its frame
    is planned (as ``test_a_stream_planned_ahead_gives_the_same_frames_without_waiting``):
    the frames, and per step whether every solve of the frames planned ahead was done."""
    s = stream.StreamingController(controller, stream.ChainSettings(lean=0.5), lookahead=lookahead)
    rng = np.random.default_rng(7)
    keys = {f: rng.uniform([-0.2, -0.6, -0.3], [0.2, 0.6, 0.3]) for f in range(0, 300, 10)}
    pending = sorted(keys)
    frames, solved = [], []
    for f in range(300):
        while pending and pending[0] <= f - 1 + lookahead:
            at = pending.pop(0)
            s.set_parameters(*keys[at], after=at)
        frames.append(s.step())
        solved.append(all(planned.legs.value is not None for planned in s._ahead))
    if lookahead:
        assert s.waited == 1  # none but the first frame's
    else:
        assert s.waited >= len(keys)  # a solve in the step after each key
    return frames, solved


def _clock(tick: float):
    """A fake clock that moves on by `tick` s at each read (a power of two: exact sums)."""
    now = [0.0]

    def read() -> float:
        now[0] += tick
        return now[0]

    return read


@pytest.mark.parametrize("blend", ["accad_walk.blend", "cmu_walk.blend"])
def test_frames_planned_ahead_do_not_depend_on_how_the_solves_are_split(
    addon, sample, bpy, blend, monkeypatch
):
    """How many stages of the legs' solves a step runs depends on the time it measures: with
    clocks that stand still (every step runs all the stages pending) and clocks that make each
    step run one (the rest on the step before the frame that needs them), the frames are those
    without a lookahead, bit for bit."""
    sample(blend)
    bpy.ops.mobility.analyze_clip()
    glue = submodule(addon, "blender.analysis")
    controller = glue.build_controller(bpy.context.active_object).controller
    stream = submodule(addon, "core.stream")
    plain, _ = _keyed_stream(stream, controller, 0)
    runs = {}
    for name, tick in (("all", 0.0), ("one", 2.0**-12)):  # (one: a read past half the budget)
        monkeypatch.setattr(stream, "perf_counter", _clock(tick))
        monkeypatch.setattr(stream, "thread_time", _clock(tick))
        runs[name] = _keyed_stream(stream, controller, 12)
    assert all(runs["all"][1]) and not all(runs["one"][1])  # (the splits differ)
    for frames, _ in runs.values():
        for a, b in zip(plain, frames):
            assert np.array_equal(a.world, b.world) and np.array_equal(a.shortfall, b.shortfall)


def test_a_stream_gives_numpy_no_strided_input_whose_result_depends_on_the_heap(
    addon, controller, monkeypatch
):
    """Where a ufunc of ``helpers.HEAP_SENSITIVE`` takes an input with gaps between its elements
    (a column of matrices), its result depends on where the allocator puts the output: the lean's
    yaw of the ground frames' column made a stream planned ahead differ from one without, by
    an ulp, in a run in three. A leaning chain between two controllers, its joins eased (the
    travel's rates) and its feet pivoting, gives them none."""
    strided = watch_heap_sensitive(monkeypatch)
    stream = submodule(addon, "core.stream")
    settings = stream.ChainSettings(lean=0.5)
    s = stream.StreamingController(controller, settings, [controller])
    chain = stream.chained_cycles(s, SHARP_TURNS, True, TWO_CONTROLLERS, controller.first_ground)
    assert sum(len(frames) for frames in chain) == 4 * (controller.frame_count - 1) + 1
    assert any(before for _, before, _ in s.state.windows)  # (joins eased before them)
    assert any(timing.pivot for timing in controller.timing.values())
    assert not strided


def test_a_cycles_deltas_kept_are_those_made_anew(addon, controller):
    """A cycle's D made for its join's ease are kept for its legs' solve (``_cycle_deltas``,
    while what they are made of is the same objects): a chain's frames are bit for bit those
    made with none kept, and a caller changing the D it was given changes no later ones."""
    stream = submodule(addon, "core.stream")
    start = controller.first_ground
    kept, anew = _two_streamers(stream, controller)
    made = anew._cycle_deltas

    def forgetting(st=None):
        anew._deltas_made = None
        return made(st)

    anew._cycle_deltas = forgetting
    frames = [
        [f for c in stream.chained_cycles(s, SHARP_TURNS, True, TWO_CONTROLLERS, start) for f in c]
        for s in (kept, anew)
    ]
    for a, b in zip(*frames):
        assert np.array_equal(a.world, b.world) and np.array_equal(a.shortfall, b.shortfall)
    again = kept._cycle_deltas()
    given = kept._cycle_deltas()  # (kept: the same objects as the call before)
    given[:] = 0.0
    assert np.array_equal(kept._cycle_deltas(), again)
