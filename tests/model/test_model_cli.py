"""The ``bila-model`` command line: what the user can fix is one line and status 2, anything else is not hidden."""

import subprocess
import sys

import pytest

from bila_model import cli
from bila_model.runs import RunError
from bila_sim.data import DatasetError
from bila_sim.errors import BilaError, ConfigError, MissingDependencyError


def test_user_errors_are_bila_errors():
    assert issubclass(RunError, BilaError) and not issubclass(RunError, ValueError)
    assert issubclass(DatasetError, BilaError)
    assert issubclass(ConfigError, BilaError) and issubclass(ConfigError, ValueError)
    assert issubclass(MissingDependencyError, BilaError) and issubclass(MissingDependencyError, ImportError)


@pytest.mark.parametrize("error", [RunError("runs/x is not a run folder"), ConfigError("--beam 0 must be positive"),
                                   DatasetError("episode 7 is out of range"),
                                   MissingDependencyError("`java` is not on PATH")])
def test_a_bila_error_is_one_line_and_status_2(monkeypatch, capsys, error):
    def fail(*args, **kwargs):
        raise error

    monkeypatch.setattr("bila_model.evaluate.evaluate", fail)
    assert cli.main(["evaluate", "--run", "runs/x"]) == 2
    captured = capsys.readouterr()
    assert captured.err == f"bila-model: error: {error}\n" and captured.out == ""


@pytest.mark.parametrize("error", [ValueError("a bug"), KeyError("a bug"), RuntimeError("a bug")])
def test_any_other_exception_is_not_turned_into_a_one_line_error(monkeypatch, capsys, error):
    def fail(*args, **kwargs):
        raise error

    monkeypatch.setattr("bila_model.evaluate.evaluate", fail)
    with pytest.raises(type(error), match="a bug"):  # out of main: Python prints the traceback
        cli.main(["evaluate", "--run", "runs/x"])
    assert "bila-model: error" not in capsys.readouterr().err


def test_an_interrupt_says_how_to_resume(monkeypatch, capsys):
    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("bila_model.train.train_cam", interrupt)
    assert cli.main(["train", "cam", "--data", "d", "--out", "o"]) == 130
    assert "re-run the same command to resume" in capsys.readouterr().err


def test_a_captioner_without_a_cam_is_refused_in_one_line(tmp_path):
    done = subprocess.run([sys.executable, "-m", "bila_model.cli", "train", "captioner", "--data", str(tmp_path),
                           "--out", str(tmp_path / "run")], capture_output=True, text=True)
    assert done.returncode == 2 and done.stderr == "bila-model: error: train captioner needs --cam RUN, a trained " \
                                                   "CAM run folder\n"
    assert not (tmp_path / "run").exists()
