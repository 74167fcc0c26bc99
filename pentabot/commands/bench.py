"""`pentabot bench`: benchmarks that print figures, one sub-benchmark per part of the stack."""

from __future__ import annotations

import argparse
import importlib

from pentabot.cli import first_positional

# sub-benchmark -> (module, help[, add-arguments function, run function]); the functions
# default to add_arguments(parser) and run(args).
BENCHES: dict[str, tuple[str, ...]] = {
    "control": ("pentabot.bench.control", "control accuracy on a seeded target sequence (paper's metrics)"),
    "robust": ("pentabot.bench.robust", "one controller on a matrix of plants and sensors it was not built for"),
    "field": ("pentabot.bench.field", "finite-coil field: force error of dipole and series vs the exact coil"),
    "env": ("pentabot.bench.env", "simulator throughput: env-steps/s, single and batched"),
    "codec": ("pentabot.bench.codec", "protocol encode/decode time per frame, Python and C++"),
    "avr": ("pentabot.bench.avr", "flash/RAM of the AVR build; loop time and frame-to-PWM latency in simavr cycles"),
    "link": ("pentabot.bench.link", "round trip set-duties -> telemetry through the emulator"),
    "vision": ("pentabot.bench.vision", "detector accuracy (mm RMS vs simulator truth) and time per frame"),
    "area": ("pentabot.bench.area", "time of the controllable-region scan: exact 2D scan vs the paper's current grid"),
    "policy": ("pentabot.bench.policy", "what a policy costs the host per control period: run and act, warm"),
    "latency": ("pentabot.bench.latency", "per-cycle latency budget of the host control loop"),
    "jitter": ("pentabot.bench.jitter", "how late this machine wakes a periodic loop: the floor under every deadline"),
    "daemon-soak": ("pentabot.bench.daemon_soak", "the daemon for simulated minutes: leaks, missed stops"),
    "sweep": ("pentabot.bench.sweep", "per-trial overhead of `pentabot sweep` (Ray) over calling train directly"),
    "ident": ("pentabot.bench.ident", "system identification on seeded synthetic rigs: error per parameter"),
}


def add_arguments(parser: argparse.ArgumentParser, rest: list[str]) -> None:
    """Add the sub-benchmarks; only the one named in `rest` has its module imported."""
    sub = parser.add_subparsers(dest="bench", metavar="BENCH")
    wanted = first_positional(rest)
    for name, (module, help_text, *fns) in BENCHES.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == wanted:
            mod = importlib.import_module(module)
            add_fn, run_fn = fns or ("add_arguments", "run")
            getattr(mod, add_fn)(p)
            p.set_defaults(_bench_run=getattr(mod, run_fn))


def run(args: argparse.Namespace) -> int:
    runner = getattr(args, "_bench_run", None)
    if runner is None:
        print("choose a benchmark: " + ", ".join(BENCHES) + "  (pentabot bench --help)")
        return 2
    return int(runner(args) or 0)
