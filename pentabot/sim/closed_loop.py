"""The simulator's closed loop: one controller on a fixed, seeded target sequence, scored with
the paper's metrics (pentabot.model.metrics); `pentabot bench control` prints it.

The loop is the one the host runs, state-level: physics (pentabot.sim.physics) -> camera model
with latency and noise (pentabot.sim.sensor, whose estimator the host shares) ->
ObservationBuilder -> controller -> duty -> physics. Multi-target scenarios get
`switches` targets in the inner 80% of the workspace, each held `dwell_s` (pentabot.model.targets);
a scenario with target_mode "path" (transport) follows its continuous reference path.
The ball starts at rest (at the workspace centre, or at the path's first waypoint) with the
coils at the hold currents; the first switch is the move from there to the first target.
`run_bench()` is the API that tests, training's periodic evaluation and the experiments call.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from pentabot.model.results import BenchResult


def _resolve(scenario: Any, noise_m: float | None, latency_frames: int | None):
    from pentabot.model.scenario import Scenario, load_scenario

    scn = scenario if isinstance(scenario, Scenario) else load_scenario(str(scenario))
    over: dict[str, Any] = {}
    if noise_m is not None:
        over["camera__noise_m"] = float(noise_m)
    if latency_frames is not None:
        over["camera__latency_frames"] = int(latency_frames)
    return scn.with_overrides(**over) if over else scn


def reference(scenario, seed: int, switches: int, dwell_s: float, path_laps: float):
    """The run's reference: (mode, targets (T, D) per sample, switch sample indices, start position (D,))."""
    import numpy as np

    from pentabot.model import targets

    period = scenario.control_period_s
    if scenario.episode.target_mode == "path":
        way = np.asarray(scenario.episode.path_waypoints_m, float)
        duration = path_laps * len(way) * scenario.episode.path_leg_s
        t = np.arange(int(round(duration / period)) + 1) * period
        return "path", targets.path_target_at(t, way, scenario.episode.path_leg_s), np.zeros(0, int), way[0]
    seq = targets.target_sequence(scenario, switches, seed=seed, margin=0.8)
    per = int(round(dwell_s / period))
    ref = np.repeat(seq, per, axis=0)
    return "switch", ref, np.arange(switches) * per, scenario.workspace_center_m.copy()


def frame_accel(controller: Any):
    """The acceleration (1, D) that `controller` knows acted on the ball over the latest frame
    interval (its `frame_accel_m_s2()`, model-based controllers), or None."""
    get = getattr(controller, "frame_accel_m_s2", None)
    if get is None:
        return None
    accel = get()
    return None if accel is None else accel[None, :]


def run_bench(
    scenario: Any,
    controller: Any,
    seed: int = 0,
    switches: int = 20,
    dwell_s: float = 3.0,
    noise_m: float | None = None,
    latency_frames: int | None = None,
    band_frac: float = 0.05,
    hold_s: float = 0.5,
    path_laps: float = 2.0,
    gains_path: str | Path | None = None,
    start: str = "hold",
    handover: bool = True,
) -> BenchResult:
    """Run `controller` (a Controller, or 'pid' / 'model' / 'X.onnx') on `scenario` (a Scenario or a
    name) and score it. `noise_m` / `latency_frames` override the scenario's camera; a controller
    given by name is built for the overridden scenario. Same arguments, same trajectory.

    A policy-like controller may expose `remap` (bool: trained with action remapping) and
    `last_action` ((C,) its output before remapping): the observation's "previous action" is
    then built as the envs build it (OnnxPolicy has both; classical controllers need neither).

    `start`: "hold" (the ball at rest at the start point with the coils at its hold currents) or
    "floor" (lift-off: the ball at rest on the workspace floor below the start point, coils off).
    A controller object keeps whatever model it was built with: pass one built on another
    scenario to run it on a plant it does not know (the robustness bench does).

    `handover`: with the "hold" start, a controller that has `handover(pos_m, current_a)` is told
    the duties holding the ball when it takes over, as the currents they drive on its own rig
    (bumpless transfer, as from a controller that held it before; a host knows the duties, not the
    currents: model.controller.handover_current_a); False starts it cold, knowing only its model."""
    import numpy as np

    from pentabot.errors import PentabotError
    from pentabot.model.controller import ControlInput, handover_current_a, initial_previous_action, previous_action
    from pentabot.model.controllers.factory import make_controller
    from pentabot.model.field import hold_currents
    from pentabot.model.estimator import make_tracker
    from pentabot.model.metrics import evaluate_run
    from pentabot.model.observation import ObservationBuilder
    from pentabot.sim.physics import BallPhysics
    from pentabot.sim.sensor import CameraModel

    if switches < 1:
        raise PentabotError(f"--switches must be >= 1, got {switches}")
    if not dwell_s > 0:
        raise PentabotError(f"--dwell-s must be > 0, got {dwell_s}")
    scn = _resolve(scenario, noise_m, latency_frames)
    ctl = make_controller(controller, scn, gains_path) if isinstance(controller, str) else controller
    if start not in ("hold", "floor"):
        raise PentabotError(f"start must be 'hold' or 'floor', got {start!r}")
    mode, ref, starts, start_pos = reference(scn, seed, switches, dwell_s, path_laps)
    if start == "floor":
        start_pos = start_pos.copy()
        start_pos[-1] = scn.workspace_lo_m[-1]
    n_steps, dim, n_coils, period = len(ref), scn.dim, scn.n_coils, scn.control_period_s

    # Separate seeded streams for the physics and the camera noise: same seed, same run.
    ss = np.random.SeedSequence(seed)
    phys_seed, cam_seed = (int(s.generate_state(1)[0]) for s in ss.spawn(2))
    phys = BallPhysics(scn, 1, seed=phys_seed)
    # The tracker is set up from the controller's own scenario (what a host is given), not the plant's;
    # a policy gets the estimator it was trained with.
    cam = CameraModel(scn, 1, seed=cam_seed, tracker=make_tracker(getattr(ctl, "scenario", scn), 1, ctl))
    hold, _ = hold_currents(start_pos[None, :], scn)
    if start == "floor":
        hold = np.zeros_like(hold)
    phys.reset(None, start_pos[None, :], None, hold)
    cam.reset(None, start_pos[None, :], 0.0)
    builder = ObservationBuilder(scn)
    builder.reset(1)
    ctl.reset()
    if handover and start == "hold" and hasattr(ctl, "handover"):
        # the duties holding the ball, as a host has them (control_loop._handover), not the plant's currents
        hold_duty = hold[0] / scn.amp_per_duty_each
        ctl.handover(start_pos.copy(), handover_current_a(hold_duty, getattr(ctl, "scenario", scn)))

    t_s = np.arange(n_steps) * period
    pos = np.zeros((n_steps, dim))
    meas = np.zeros((n_steps, dim))
    duty_log = np.zeros((n_steps, n_coils))
    cur_log = np.zeros((n_steps, n_coils))
    contact = np.zeros(n_steps, bool)
    prev_action = initial_previous_action(ctl, scn, start_pos, hold[0])[None, :]
    meas_now, vel_now = cam.est_pos_m, cam.est_vel_m_s
    t0 = time.perf_counter()
    for k in range(n_steps):
        pos[k] = phys.pos_m[0]
        meas[k] = cam.pos_m[0]  # the camera's detection (the controller sees the tracker's estimate)
        cur_log[k] = phys.current_a[0]
        target = ref[k]
        obs = builder.push(meas_now, vel_now, cam.frame_t_s, prev_action, target[None, :])
        inp = ControlInput(pos_m=meas_now[0].copy(), vel_m_s=vel_now[0].copy(), target_m=target.copy(),
                           t_s=float(t_s[k]), obs=obs[0])
        duty = np.asarray(ctl.act(inp), float).reshape(-1)
        if duty.shape != (n_coils,) or not np.all(np.isfinite(duty)):
            raise PentabotError(
                f"controller {ctl.name} returned duty {duty.tolist()} (need {n_coils} finite values): coils off"
            )
        duty = np.clip(duty, -1.0, 1.0)
        duty_log[k] = duty
        # The observation's "previous action" is the policy's own output (before remapping).
        prev_action = previous_action(ctl, duty)[None, :]
        contact[k] = bool(phys.step(duty[None, :], period)[0])
        meas_now, vel_now, _ = cam.observe(phys.pos_m, t_s[k] + period, frame_accel(ctl))
    wall = time.perf_counter() - t0

    metrics = evaluate_run(t_s, pos, ref, scn.workspace_size_m, band_frac=band_frac, hold_s=hold_s,
                           starts=starts, initial_target_m=start_pos)
    return BenchResult(
        scenario=scn.name, controller=ctl.name, seed=seed, mode=mode, dwell_s=dwell_s,
        noise_m=float(scn.camera.noise_m), latency_frames=int(scn.camera.latency_frames),
        extent_m=np.asarray(scn.workspace_size_m, float).copy(), t_s=t_s, pos_m=pos, meas_m=meas, target_m=ref,
        duty=duty_log, current_a=cur_log, contact=contact, metrics=metrics, wall_s=wall,
    )


