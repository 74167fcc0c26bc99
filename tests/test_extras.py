"""Optional dependencies: without the `train`, `plot` or `daemon` extra, the commands that need them say in
one line which extra to install (simulated by hiding the module from the import system)."""

from __future__ import annotations

import sys

import pytest

from pentabot.cli import main
from pentabot.extras import MissingExtraError, pyplot, require


@pytest.mark.parametrize("command", [["train", "--scenario", "2d"], ["export", "{tmp}", "--out", "{tmp}/none.onnx"]])
@pytest.mark.parametrize("hidden", ["torch", "stable_baselines3", "onnx"])
def test_train_and_export_without_the_train_extra_say_what_to_install(monkeypatch, capsys, tmp_path, command, hidden):
    monkeypatch.setitem(sys.modules, hidden, None)  # `import hidden` now raises ImportError
    command = [c.format(tmp=tmp_path) for c in command]
    assert main(command) == 1  # exit 1: the command cannot do its job here (pentabot.errors' table)
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0, err  # one line, no traceback
    assert hidden in err and "pip install 'pentabot[train]'" in err
    assert err.startswith(f"error: pentabot {command[0]} needs")


@pytest.mark.parametrize("hidden", ["starlette", "uvicorn"])
def test_daemon_without_the_daemon_extra_says_what_to_install(monkeypatch, capsys, hidden):
    monkeypatch.setitem(sys.modules, hidden, None)
    assert main(["daemon", "--port", "/dev/pentabot-none", "--camera", "sim"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0, err
    assert hidden in err and "pip install 'pentabot[daemon]'" in err


def test_plot_without_matplotlib_names_the_plot_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(MissingExtraError, match=r"the figure needs matplotlib.*pip install 'pentabot\[plot\]'"):
        pyplot("the figure")


def test_bench_control_runs_without_matplotlib_and_says_the_figure_was_skipped(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    rc = main(["bench", "control", "--scenario", "2d", "--controller", "pid", "--switches", "1",
               "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0
    assert "no figure: the trajectory figure needs matplotlib" in out
    assert (tmp_path / "run.csv").is_file() and not (tmp_path / "trajectory.png").exists()


def test_a_broken_module_is_not_reported_as_missing(monkeypatch, tmp_path):
    # an ImportError from inside an installed package is a real fault: its traceback is kept
    (tmp_path / "pentabot_test_broken.py").write_text("import pentabot_test_absent_inner\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ModuleNotFoundError, match="pentabot_test_absent_inner"):
        require("x", ("pentabot_test_broken",), "this")
    with pytest.raises(MissingExtraError, match=r"this needs pentabot_test_absent_top"):
        require("x", ("pentabot_test_absent_top",), "this")
