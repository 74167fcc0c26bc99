"""`pentabot bench policy`: what a policy costs the host each control period, warm, per stage.

For each policy file: the graph's node count, the plain `session.run` a script would call
(a dict in, a list of new arrays out: the baseline), the bound run `act` makes (io_binding to
arrays it owns, the compiled session's own call), and the whole `OnnxPolicy.act` (observation
extension, run, finite check, remap, load gain). Per repeat the median of single calls over
seeded inputs, then the median over the repeats; the policies and stages are interleaved in
each repeat, so a machine that slows down mid-run shifts them all. Warm caches:
`pentabot bench latency` gives the same stage inside the loop, where frames come cold and the
aim is p50 < 30 µs.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from pentabot import cli_args as ca
from pentabot.bench.report import Column, Table, add_json_option, emit

DEFAULT_POLICIES = ("pentabot2d_ppo", "pentabot2d_robust", "pentabot3d_ppo", "pentabot3d_robust")
N_INPUTS = 64  # distinct seeded inputs, cycled: the branchy parts (clip, remap) see varied values


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the policy benchmark."""
    parser.add_argument("--controller", nargs="+", metavar="POLICY.onnx", default=None,
                        type=ca.input_file("--controller"),
                        help="policy files (default: the shipped " + ", ".join(DEFAULT_POLICIES) + ")")
    parser.add_argument("--scenario", default=None, type=ca.SCENARIO,
                        help="scenario to run them on (default: each policy's own, from its metadata)")
    parser.add_argument("--calls", type=ca.integer(10, 10**6), default=500, help="calls per timed repeat")
    parser.add_argument("--repeats", type=ca.integer(1, 1000), default=15, help="timed repeats (median reported)")
    add_json_option(parser)


def _inputs(policy, seed: int = 0) -> list:
    """Seeded ControlInputs around the workspace centre with a version-1 observation, as the host hands them."""
    import numpy as np

    from pentabot.model import observation
    from pentabot.model.controller import ControlInput

    scn = policy.scenario
    rng = np.random.default_rng(seed)
    width = observation.observation_dim(scn, 1)
    centre = np.asarray(scn.workspace_center_m, float)
    half = np.asarray(scn.workspace_half_m, float)
    out = []
    for _ in range(N_INPUTS):
        pos = centre + rng.uniform(-0.5, 0.5, centre.size) * half
        out.append(ControlInput(pos_m=pos, vel_m_s=rng.normal(0.0, 0.02, centre.size), target_m=centre.copy(),
                                t_s=0.0, obs=rng.normal(0.0, 0.5, width).astype(np.float32)))
    return out


def _node_count(path: Path) -> int | None:
    """The graph's node count (None where the onnx package, a training extra, is not installed)."""
    try:
        import onnx
    except ImportError:
        return None
    return len(onnx.load(str(path), load_external_data=False).graph.node)


def _median_us(fn, args_list: list, calls: int) -> float:
    """The median µs of `calls` single calls of `fn`, cycling through `args_list` (per call, not
    report.median_per_call_s's mean of a batch: one preempted call does not move it)."""
    import statistics

    n = len(args_list)
    times = []
    for i in range(calls):
        a = args_list[i % n]
        t0 = time.perf_counter_ns()
        fn(a)
        times.append(time.perf_counter_ns() - t0)
    return statistics.median(times) / 1e3


def run(args: argparse.Namespace) -> int:
    import statistics

    import numpy as np
    import pentabot
    from pentabot.model.controllers.onnx_policy import INPUT_NAME, OUTPUT_NAME, OnnxPolicy
    from pentabot.model.scenario import load_scenario
    from pentabot.policies import policy_metadata

    paths = [Path(p) for p in args.controller] if args.controller else [
        Path(pentabot.__file__).parent / "policies" / f"{n}.onnx" for n in DEFAULT_POLICIES]
    asked = load_scenario(args.scenario) if args.scenario is not None else None
    subjects = []
    for path in paths:
        # the policy's own rig unless --scenario names one
        scenario = asked or load_scenario(policy_metadata(path).get("pentabot.scenario", "2d"))
        policy = OnnxPolicy(path, scenario)
        inputs = _inputs(policy)
        plain_obs = [np.zeros((1, policy.obs_dim), np.float32) for _ in inputs]
        for p_obs, inp in zip(plain_obs, inputs, strict=True):
            policy._observation.into(inp.obs, p_obs[0])
        session = policy._session
        stages = {
            "plain": (lambda o, s=session: s.run([OUTPUT_NAME], {INPUT_NAME: o}), plain_obs),
            "bound": (lambda _, p=policy: p._run(*p._run_args), inputs),
            "act": (policy.act, inputs),
        }
        subjects.append((path, policy, stages, _node_count(path)))
    results = {str(p): {k: [] for k in ("plain", "bound", "act")} for p, *_ in subjects}
    for _ in range(args.repeats):
        for path, policy, stages, _ in subjects:
            policy.reset()
            for key, (fn, inputs) in stages.items():
                results[str(path)][key].append(_median_us(fn, inputs, args.calls))
    table = Table(
        f"policy cost per control period, warm, µs: median of {args.repeats} repeats x {args.calls} calls",
        [Column("policy", "policy"), Column("nodes", "nodes"), Column("plain_run_us", "session.run", ".1f"),
         Column("bound_run_us", "bound run", ".1f"), Column("act_us", "act", ".1f"),
         Column("act_over_plain", "act/plain", ".2f")],
        notes=["session.run: the plain onnxruntime call (dict in, new arrays out), the baseline; bound run: the "
               "io_binding call act makes; act: OnnxPolicy.act whole (observation extension, run, checks, remap, "
               "load gain)",
               "in the control loop (`pentabot bench latency`, the inference stage) caches are cold: more than "
               "these; its aim is p50 < 30 µs"],
    )
    for path, _, _, nodes in subjects:
        r = {k: statistics.median(v) for k, v in results[str(path)].items()}
        table.add(policy=path.name, nodes=nodes, plain_run_us=r["plain"], bound_run_us=r["bound"], act_us=r["act"],
                  act_over_plain=r["act"] / r["plain"])
    emit(args, table, meta={"bench": "policy", "calls": args.calls, "repeats": args.repeats})
    return 0
