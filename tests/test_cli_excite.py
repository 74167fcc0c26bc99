"""The excitation options of `pentabot run` / `pentabot demo` reach the excitation controller."""

from pentabot.cli import build_parser, main
from pentabot.commands.run import exciting_controller
from pentabot.model.scenario import load_scenario


def _args(*extra: str):
    argv = ["demo", "--excite", *extra]
    return build_parser(argv).parse_args(argv)


def test_excite_latency_frames_sets_the_latency_the_hold_predicts_over():
    scenario = load_scenario("2d")
    ctrl = exciting_controller(_args("--excite-latency-frames", "3"), scenario)
    assert ctrl is not None and ctrl.spec.hold_latency_frames == 3
    default = exciting_controller(_args(), scenario)
    assert default is not None and default.spec.hold_latency_frames is None  # the scenario camera's latency plus one


def test_excite_latency_frames_out_of_range_is_one_clear_line(capsys):
    assert main(["demo", "--excite", "--excite-latency-frames", "12"]) != 0
    err = capsys.readouterr().err
    assert "--excite-latency-frames" in err and "Traceback" not in err
