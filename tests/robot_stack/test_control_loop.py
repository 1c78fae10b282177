"""The control loop on the real in-process simulated drive (SimMotorDriver on the plant), with a
fake clock: every stop cause stops the wheels, timing is measured, overruns are never caught up,
and what the loop publishes as `cmd` is what the drive received."""

from __future__ import annotations

import math
import os
import signal
from pathlib import Path
from typing import Any

import pytest
from runtime_support import room_file, small_config, warm_onnxruntime, write_tiny_artifact

from robot_stack.app import Runtime, build_runtime, run_mission
from robot_stack.clock import FakeClock
from robot_stack.control_loop import STAGES, ControlLoop
from robot_stack.policy import Observation, PolicySpec
from robot_stack.safety import StopCause
from robot_stack.telemetry import CmdRecord, LoopRecord, MemorySink, ObjectivesRecord

__all__ = ["room_file", "warm_onnxruntime"]  # fixtures, imported


def make(room_file: Path, on_tick: Any = None, policy: Any = None, sink: Any = None,
         **sections: dict[str, object]) -> tuple[Runtime, FakeClock]:
    clock = FakeClock(100.0)
    cfg = small_config(room_file, **sections)
    rt = build_runtime(cfg, clock=clock, sink=sink or MemorySink(), policy=policy, on_tick=on_tick)
    return rt, clock


def plant_of(rt: Runtime) -> Any:
    return rt.context.plant


def assert_wheels_stopped(rt: Runtime) -> None:
    plant = plant_of(rt)
    assert plant.wheel_targets_rad_s() == (0.0, 0.0)
    plant.step(1.0)  # the wheels spin down on their own lag once the targets are zero
    assert max(abs(v) for v in plant.wheel_velocities_rad_s()) < 1e-3


def test_reaches_the_goal_and_stops_at_its_centre(room_file: Path) -> None:
    rt, _ = make(room_file)
    result = run_mission(rt, handle_signals=False)
    assert result.cause is StopCause.GOAL_REACHED
    x, y, _ = plant_of(rt).pose
    gx, gy = rt.grid.cell_center((6, 4))
    assert math.hypot(x - gx, y - gy) < 0.03
    est = result.estimate
    assert est is not None
    assert math.hypot(est.pose.x_m - x, est.pose.y_m - y) < 0.01
    assert result.overruns == 0
    assert result.deadline_misses == 0
    assert result.decisions == 10  # the 4-connected shortest path around the wall has 10 moves
    assert 5.0 < result.duration_s < 30.0
    assert result.ticks == pytest.approx(result.duration_s * 100, abs=2)
    assert_wheels_stopped(rt)
    assert rt.navigator.final_goal == (6, 4)
    assert result.reason == "reached (6, 4)"
    assert rt.navigator.cell_of(est.pose) == (6, 4)


def test_objectives_record_sums_what_was_commanded(room_file: Path) -> None:
    rt, _ = make(room_file)
    result = run_mission(rt, handle_signals=False)
    sink = rt.sink
    assert isinstance(sink, MemorySink)
    last = sink.records("objectives")[-1]
    assert isinstance(last, ObjectivesRecord)
    assert (last.distance_m, last.energy) == (result.distance_m, result.energy)
    assert result.distance_m == pytest.approx(rt.loop.objectives.distance_m)
    assert 2.0 < result.distance_m < 4.0  # 10 moves of 0.25 m, plus the settling


def test_profile_laps_every_stage_of_every_tick(room_file: Path) -> None:
    cfg = small_config(room_file)
    rt = build_runtime(cfg, clock=FakeClock(100.0), sink=MemorySink(), profile=True)
    result = run_mission(rt, handle_signals=False)
    stages = rt.loop.stopwatch.stages
    assert list(stages) == list(STAGES)
    # every complete tick laps each stage once; the last (goal reached) stops after 'navigate'
    assert {len(stages[s]) for s in ("limit", "write")} == {result.ticks}
    assert {len(stages[s]) for s in ("read", "ekf", "navigate", "publish")} == {result.ticks + 1}
    assert all(t >= 0.0 for lap in stages.values() for t in lap)
    assert make(room_file)[0].loop.stopwatch.stages == {}  # not profiling: nothing recorded


def test_published_cmd_is_what_the_drive_received(room_file: Path) -> None:
    checked = []

    def on_tick(loop: ControlLoop) -> None:
        last = loop.sink.last("cmd")  # type: ignore[attr-defined]
        assert isinstance(last, CmdRecord)
        assert (last.left_rad_s, last.right_rad_s) == plant_of(rt).wheel_targets_rad_s()
        assert (last.left_rad_s, last.right_rad_s) == loop.last_sent
        checked.append(last.limited)

    rt, _ = make(room_file, on_tick=on_tick)
    run_mission(rt, handle_signals=False)
    assert len(checked) > 500
    assert any(checked)
    assert not all(checked)
    sink = rt.sink
    assert isinstance(sink, MemorySink)
    final = sink.records("cmd")[-1]
    assert isinstance(final, CmdRecord)
    assert (final.left_rad_s, final.right_rad_s) == (0.0, 0.0)
    topics = {t for t, _ in sink.items()}
    assert {"pose", "wheels", "cmd", "action", "loop", "objectives", "event", "driver", "mission",
            "ground_truth"} <= topics


def test_overruns_are_counted_and_never_caught_up(room_file: Path) -> None:
    def on_tick(loop: ControlLoop) -> None:
        if loop.timing.ticks % 100 == 0:
            loop.clock.advance(0.025)  # type: ignore[attr-defined]  # this tick's work takes 25 ms

    rt, _ = make(room_file, on_tick=on_tick)
    result = run_mission(rt, handle_signals=False)
    assert result.cause is StopCause.GOAL_REACHED
    slow = result.ticks // 100
    assert result.overruns == slow
    assert result.deadline_misses == 2 * slow  # 25 ms past a 10 ms deadline skips two deadlines
    periods = list(rt.loop.timing.periods_s)
    assert min(periods) == pytest.approx(0.01)           # no burst of short ticks to catch up
    assert max(periods) == pytest.approx(0.03)           # the late tick starts on the next deadline
    loops = [r for r in rt.sink.records("loop") if isinstance(r, LoopRecord)]  # type: ignore[attr-defined]
    assert loops[-1].overruns == slow


def _stop_after(ticks: int, action: Any) -> Any:
    def on_tick(loop: ControlLoop) -> None:
        if loop.timing.ticks == ticks:
            action(loop)
    return on_tick


def test_estop_request_stops_the_wheels(room_file: Path) -> None:
    press = _stop_after(150, lambda loop: loop.request_stop(StopCause.ESTOP, "button"))
    rt, _ = make(room_file, on_tick=press)
    result = run_mission(rt, handle_signals=False)
    assert result.cause is StopCause.ESTOP
    assert result.reason == "button"
    assert result.ticks == 150
    assert_wheels_stopped(rt)


def test_sigint_and_sigterm_stop_the_wheels_before_returning(room_file: Path) -> None:
    for sig in (signal.SIGINT, signal.SIGTERM):
        rt, _ = make(room_file, on_tick=_stop_after(120, lambda loop, s=sig: os.kill(os.getpid(), s)))
        previous = signal.getsignal(sig)
        result = run_mission(rt)
        assert result.cause is StopCause.SIGNAL
        assert result.reason == sig.name
        assert signal.getsignal(sig) is previous  # handlers restored
        assert_wheels_stopped(rt)


def test_exception_in_a_tick_stops_the_wheels(room_file: Path) -> None:
    class Broken:
        def __init__(self, inner: Any) -> None:
            self.inner, self.calls = inner, 0

        @property
        def spec(self) -> PolicySpec:
            return self.inner.spec  # type: ignore[no-any-return]

        @property
        def last_q_values(self) -> tuple[float, ...]:
            return ()

        def act(self, observation: Observation) -> int:
            self.calls += 1
            if self.calls == 4:
                raise RuntimeError("policy bug")
            return int(self.inner.act(observation))

    rt0, _ = make(room_file)
    rt, _ = make(room_file, policy=Broken(rt0.policy))
    result = run_mission(rt, handle_signals=False)
    assert result.cause is StopCause.EXCEPTION
    assert "policy bug" in result.reason
    assert_wheels_stopped(rt)


def test_non_finite_feedback_stops_the_wheels(room_file: Path) -> None:
    glitch = _stop_after(200, lambda loop: plant_of(rt).glitch_encoder("left", math.nan))
    rt, _ = make(room_file, on_tick=glitch)
    result = run_mission(rt, handle_signals=False)
    assert result.cause is StopCause.NON_FINITE
    assert result.ticks == 200
    assert_wheels_stopped(rt)


@pytest.mark.usefixtures("warm_onnxruntime")
def test_non_finite_policy_output_stops_the_wheels(room_file: Path, tmp_path: Path) -> None:
    from robot_stack.policy import load_onnx_policy

    artifact = write_tiny_artifact(tmp_path / "nan-policy", nan=True)
    cfg = small_config(room_file, policy={"kind": "onnx", "artifact": str(artifact), "golden_check": False})
    policy = load_onnx_policy(artifact, cfg)
    rt, _ = make(room_file, policy=policy)
    result = run_mission(rt, handle_signals=False)
    assert result.cause is StopCause.NON_FINITE
    assert "non-finite Q-values" in result.reason
    assert_wheels_stopped(rt)


@pytest.mark.parametrize(("fault", "name"), [
    (lambda plant: plant.set_stuck("left", True), "CURRENT_LIMIT_VIOLATION"),
    (lambda plant: plant.set_bus_voltage(9.0), "DC_BUS_UNDER_VOLTAGE"),
])
def test_driver_faults_stop_the_wheels(room_file: Path, fault: Any, name: str) -> None:
    rt, _ = make(room_file, on_tick=_stop_after(100, lambda loop: fault(plant_of(rt))))
    result = run_mission(rt, handle_signals=False)
    assert result.cause is StopCause.DRIVER_FAULT
    assert name in result.reason
    assert_wheels_stopped(rt)


def test_a_hung_loop_is_stopped_by_the_drive_watchdog(room_file: Path) -> None:
    """Stale commands: the loop hangs for 1 s (longer than the 0.5 s drive watchdog). The drive
    stops the wheels by itself; the loop then sees the latched fault and stops too."""
    def hang(loop: ControlLoop) -> None:
        assert max(abs(v) for v in plant_of(rt).wheel_targets_rad_s()) > 1.0  # moving
        loop.clock.advance(1.0)  # type: ignore[attr-defined]

    rt, _ = make(room_file, on_tick=_stop_after(150, hang))
    driver = rt.driver
    result = run_mission(rt, handle_signals=False)
    assert result.cause is StopCause.DRIVER_FAULT
    assert "WATCHDOG_TIMER_EXPIRED" in result.reason
    assert "WATCHDOG_TIMER_EXPIRED" in driver.faults  # type: ignore[attr-defined]
    assert_wheels_stopped(rt)


def test_time_limit_stops_the_wheels(room_file: Path) -> None:
    rt, _ = make(room_file, mission={"max_duration_s": 1.5})
    result = run_mission(rt, handle_signals=False)
    assert result.cause is StopCause.TIME_LIMIT
    assert_wheels_stopped(rt)


def test_a_policy_driving_into_a_wall_is_stopped(room_file: Path) -> None:
    class Left:
        def __init__(self, spec: PolicySpec) -> None:
            self.spec = spec
            self.last_q_values = ()

        def act(self, observation: Observation) -> int:
            return self.spec.action_set.names.index("left")

    rt0, _ = make(room_file)
    rt, _ = make(room_file, policy=Left(rt0.policy.spec))
    result = run_mission(rt, handle_signals=False)
    assert result.cause is StopCause.BLOCKED_ACTION
    assert "(-1, 0)" in result.reason
    assert_wheels_stopped(rt)


def test_telemetry_that_raises_never_stops_the_loop(room_file: Path) -> None:
    class Broken(MemorySink):
        def publish(self, topic: str, record: Any) -> None:
            raise OSError("network down")

    rt, _ = make(room_file, sink=Broken())
    result = run_mission(rt, handle_signals=False)
    assert result.cause is StopCause.GOAL_REACHED
    assert result.telemetry_errors > 1000


def test_goals_are_visited_in_order(room_file: Path) -> None:
    rt, _ = make(room_file, mission={"goals": [[4, 0], [0, 5], [6, 4]]})
    visited = []
    result = run_mission(rt, handle_signals=False)
    assert result.cause is StopCause.GOAL_REACHED
    for d in rt.navigator.history:
        if d.cell in ((4, 0), (0, 5)) and d.cell not in visited:
            visited.append(d.cell)
    assert visited == [(4, 0), (0, 5)]


def test_simulated_moving_obstacles_are_avoided(room_file: Path) -> None:
    movers = {"obstacle_source": "simulated", "moving_obstacles": 3, "obstacle_seed": 4}
    rt, _ = make(room_file, mission=movers)
    seen: set[tuple[int, int]] = set()
    collisions = []

    def watch(loop: ControlLoop) -> None:
        cells = rt.navigator.obstacles.cells()
        seen.update(cells)
        x, y, _ = plant_of(rt).pose
        if rt.grid.world_to_cell(x, y) in cells:
            collisions.append(loop.timing.ticks)

    rt.loop.on_tick = watch
    result = run_mission(rt, handle_signals=False)
    assert result.cause is StopCause.GOAL_REACHED
    assert len(seen) > 3  # they moved
    assert collisions == []


def test_one_encoder_jump_is_rejected_and_ridden_through(room_file: Path) -> None:
    """A 1-rad jump of one encoder (a burst of false counts) is far more than a wheel turns in one
    feedback period: it is left out of odometry, counted, and the mission goes on to the goal
    with an estimate that did not take the jump (1 rad on one wheel = 0.17 rad of heading)."""
    rt, _ = make(room_file, on_tick=_stop_after(150, lambda loop: plant_of(rt).glitch_encoder("left", 1.0)))
    sink = rt.sink
    result = run_mission(rt, handle_signals=False)
    assert result.cause is StopCause.GOAL_REACHED
    assert result.encoder_rejections == 1
    events = [r for topic, r in sink.items()  # type: ignore[attr-defined]
              if topic == "event" and r.kind == "encoder_rejected"]
    assert len(events) == 1
    truth = plant_of(rt).pose
    assert result.estimate is not None
    assert math.hypot(result.estimate.pose.x_m - truth[0], result.estimate.pose.y_m - truth[1]) < 0.05


@pytest.mark.parametrize("held_calls", [7, 9])
def test_a_wheel_frame_received_late_is_not_an_encoder_jump(room_file: Path, held_calls: int) -> None:
    """A stall (the OS, a busy bus) holds the feedback back for `held_calls` ticks; then one
    sample arrives with the left wheel's fresh frame and the right wheel's old one (its fresh
    frame still queued), stamped when the newest arrived, and the next sample has both. The step
    into that one is the right wheel's whole stall of motion in one tick's stamps, beyond the
    gate's bound for one tick, but from the last sample before the stall it is the motion of the
    stall's whole interval: a step the wheel made, kept, so odometry loses nothing."""
    from firmware_interface.types import WheelStates

    rt, _ = make(room_file)
    driver = rt.loop.driver
    read = driver.read_wheel_states
    calls = {"n": 0}
    before: list[WheelStates] = []
    first = 250  # cruising along the first leg

    def stalled() -> WheelStates:
        s = read()
        calls["n"] += 1
        n = calls["n"]
        if n == first:
            before.append(s)
        if first < n < first + held_calls:
            return before[0]  # nothing new: the loop skips odometry
        if n == first + held_calls:
            return WheelStates((s.positions_rad[0], before[0].positions_rad[1]),
                               (s.velocities_rad_s[0], before[0].velocities_rad_s[1]), s.stamp_s, s.faults)
        return s

    driver.read_wheel_states = stalled  # type: ignore[method-assign]
    sink = rt.sink
    result = run_mission(rt, handle_signals=False)
    assert result.cause is StopCause.GOAL_REACHED
    step = rt.loop.encoder_gate  # the right wheel's step after the stall was beyond one tick's bound
    assert abs(before[0].velocities_rad_s[1]) * (held_calls + 1) * 0.01 > step.bound_rad(
        before[0].velocities_rad_s[1], before[0].velocities_rad_s[1], 0.01)
    assert result.encoder_rejections == 0
    assert step.late_steps == result.encoder_late_steps == 1
    assert not [r for topic, r in sink.items()  # type: ignore[attr-defined]
                if topic == "event" and r.kind == "encoder_rejected"]
    truth = plant_of(rt).pose
    assert result.estimate is not None
    assert math.hypot(result.estimate.pose.x_m - truth[0], result.estimate.pose.y_m - truth[1]) < 0.01


def test_a_one_sample_spike_is_rejected_both_ways_and_never_half_kept(room_file: Path) -> None:
    """One sample reads 1 rad high on the left wheel, the next is right again. Both steps are
    rejected: the way back must not pass as a late frame from the sample before the spike, or
    odometry would take the -1 rad without the +1 rad before it."""
    from firmware_interface.types import WheelStates

    rt, _ = make(room_file)
    driver = rt.loop.driver
    read = driver.read_wheel_states
    calls = {"n": 0}

    def spiky() -> WheelStates:
        s = read()
        calls["n"] += 1
        if calls["n"] == 250:
            return WheelStates((s.positions_rad[0] + 1.0, s.positions_rad[1]), s.velocities_rad_s, s.stamp_s,
                               s.faults)
        return s

    driver.read_wheel_states = spiky  # type: ignore[method-assign]
    result = run_mission(rt, handle_signals=False)
    assert result.cause is StopCause.GOAL_REACHED
    assert result.encoder_rejections == 2
    assert rt.loop.encoder_gate.late_steps == 0
    truth = plant_of(rt).pose
    assert result.estimate is not None
    assert math.hypot(result.estimate.pose.x_m - truth[0], result.estimate.pose.y_m - truth[1]) < 0.05


def test_repeated_encoder_jumps_stop_the_wheels(room_file: Path) -> None:
    def flap(loop: ControlLoop) -> None:
        if loop.timing.ticks >= 150 and loop.timing.ticks % 5 == 0:
            plant_of(rt).glitch_encoder("right", 0.8 if loop.timing.ticks % 10 else -0.8)

    rt, _ = make(room_file, on_tick=flap)
    result = run_mission(rt, handle_signals=False)
    assert result.cause is StopCause.ENCODER_IMPLAUSIBLE
    assert result.encoder_rejections == 3
    assert result.ticks < 150 + 20
    assert_wheels_stopped(rt)


def test_steps_the_wheels_can_make_are_never_rejected(room_file: Path) -> None:
    """The gate's other side: a whole mission at full speed and acceleration, feedback every
    tick, rejects nothing."""
    rt, _ = make(room_file)
    result = run_mission(rt, handle_signals=False)
    assert result.cause is StopCause.GOAL_REACHED
    assert result.encoder_rejections == 0


def test_a_stop_that_raises_still_halts_and_closes_everything(room_file: Path) -> None:
    """Layer by layer: the loop's own halt sends the stop even when what follows it raises, and
    the mission's shut-down closes the drive and the sink even when stop/disable raise (as a
    vanished serial port does: termios.error is not an OSError)."""
    import termios

    rt, _ = make(room_file, on_tick=_stop_after(100, lambda loop: loop.request_stop()))
    driver, sink = rt.driver, rt.sink
    stops: list[float] = []
    real_stop, real_close = driver.stop, driver.close

    def stop() -> None:
        stops.append(rt.loop.clock.now())
        real_stop()
        raise termios.error(5, "Input/output error")

    def disable() -> None:
        raise termios.error(5, "Input/output error")

    closed: list[bool] = []
    driver.stop, driver.disable = stop, disable  # type: ignore[method-assign]
    driver.close = lambda: (closed.append(True), real_close())[-1]  # type: ignore[method-assign]
    def abort() -> None:
        raise RuntimeError("abort bug")

    rt.navigator.abort = abort  # type: ignore[method-assign]
    result = run_mission(rt, handle_signals=False)
    assert result.cause is StopCause.ESTOP
    assert len(stops) >= 2  # the loop's halt, then the shut-down's
    assert closed == [True]
    assert sink.closed  # type: ignore[attr-defined]
    assert plant_of(rt).wheel_targets_rad_s() == (0.0, 0.0)


def test_a_jammed_wheel_the_drive_does_not_report_stops_the_wheels(room_file: Path) -> None:
    """The loop's own tracking check, not the drive's: with the simulated drive's stall trip
    switched off (as on a RoboClaw, which trips only after ~1 s), a wheel jammed at tick 150
    stops the robot 0.3 s later."""
    rt, _ = make(room_file, on_tick=_stop_after(150, lambda loop: plant_of(rt).set_stuck("left", True)))
    rt.driver.stall_time_s = 1e9  # type: ignore[attr-defined]
    result = run_mission(rt, handle_signals=False)
    assert result.cause is StopCause.WHEEL_STALLED
    assert "left wheel" in result.reason
    assert 150 + 25 <= result.ticks <= 150 + 40
    assert plant_of(rt).wheel_targets_rad_s() == (0.0, 0.0)
