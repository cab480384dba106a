"""The ``qproll`` command: ``run`` end to end on the fake plant and controller, ``plot``, exit codes and
one-paragraph errors for bad input (traceback only with --debug), back ends that are not installed."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import qproll.apps.build as build
import qproll.cli as cli
import qproll.control.controller
from qproll.apps.backend import BackendMissing, import_backend
from qproll.cli import main

HERE = Path(__file__).parent
FAKE_TASK = HERE / "data" / "fake_spin.yaml"


@pytest.fixture
def fake_backends(monkeypatch, fakes):
    """The run builder makes the fake plant and controller instead of sim's and qproll.control's."""
    made = {}

    def plant(task):
        made["plant"] = fakes.FakePlant(task, seed=task.plant.seed)
        return made["plant"]

    def controller(task, kinematics):
        made["controller"] = fakes.FakeController(task)
        return made["controller"]

    monkeypatch.setattr(build, "make_plant", plant)
    monkeypatch.setattr(qproll.control.controller, "make_controller", controller)
    return made


def test_run_writes_a_timestamped_folder_under_runs(tmp_path, monkeypatch, capsys, fake_backends):
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(FAKE_TASK), "--seed", "3", "--duration", "0.5"]) == 0
    (run,) = (tmp_path / "runs").iterdir()
    assert run.name.endswith("_fake_spin")
    summary = json.loads((run / "summary.json").read_text())
    assert summary["seed"] == 3 and summary["ticks"] == 100 and summary["success"]
    assert {p.name for p in (run / "plots").iterdir()} >= {
        "tracking.png", "forces.png", "contacts.png", "timing.png", "joints.png"
    }  # fmt: skip
    out = capsys.readouterr()
    assert "SUCCESS" in out.out and "run folder" in out.out
    assert "fake_spin [" in out.err  # the progress line
    assert fake_backends["plant"].closed and fake_backends["controller"].closed


@pytest.mark.parametrize("failure", [KeyboardInterrupt, RuntimeError])
def test_controller_is_closed_when_the_run_stops_before_the_loop(
    tmp_path, monkeypatch, fake_backends, failure
):
    """Ctrl-C or an error while the grasp settles: the controller is still closed (it writes the QP
    recordings), and the plant."""
    make_plant = build.make_plant

    def failing(task):
        p = make_plant(task)

        def reset(seed=None):
            raise failure("settling failed")

        p.reset = reset
        return p

    monkeypatch.setattr(build, "make_plant", failing)
    rc = main(["run", str(FAKE_TASK), "--out", str(tmp_path / "r"), "--quiet", "--no-plots"])
    assert rc == (cli.EXIT_INTERRUPTED if failure is KeyboardInterrupt else cli.EXIT_FAILED)
    assert fake_backends["controller"].closed and fake_backends["plant"].closed


def test_run_exit_code_when_the_criteria_fail(tmp_path, monkeypatch, capsys, fake_backends):
    out = tmp_path / "r"
    # The fake plant loses a contact: the run ends early, the folder is written, exit code 1.
    make_plant = build.make_plant

    def losing(task):
        p = make_plant(task)
        p.lose_contact_at_s = 0.1
        return p

    monkeypatch.setattr(build, "make_plant", losing)
    assert main(["run", str(FAKE_TASK), "--out", str(out), "--no-plots", "--quiet"]) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["end_reason"] == "grasp_lost" and not summary["success"]
    assert not (out / "plots").exists()
    assert "FAILED" in capsys.readouterr().out


def test_controller_error_exits_1_without_traceback(tmp_path, monkeypatch, capsys, fakes, fake_backends):
    monkeypatch.setattr(
        qproll.control.controller,
        "make_controller",
        lambda task, kinematics: fakes.FakeController(task, fail_at_s=0.1),
    )
    out = tmp_path / "r"
    assert main(["run", str(FAKE_TASK), "--out", str(out), "--quiet", "--no-plots"]) == 1
    err = capsys.readouterr().err
    assert "stopped on an error" in err and "infeasible" in err and "Traceback" not in err
    assert json.loads((out / "summary.json").read_text())["end_reason"] == "error"
    assert main(["--debug", "run", str(FAKE_TASK), "--out", str(out), "--quiet", "--no-plots"]) == 1
    assert "Traceback" in capsys.readouterr().err


def test_overrides_are_validated(tmp_path, capsys, fake_backends):
    assert main(["run", str(FAKE_TASK), "--duration", "-1", "--out", str(tmp_path / "r")]) == 2
    assert "greater than 0" in capsys.readouterr().err
    assert main(["run", str(FAKE_TASK), "--solver", "nosuchqp", "--out", str(tmp_path / "r")]) == 2
    assert "unknown QP solver" in capsys.readouterr().err


@pytest.mark.parametrize(
    "text, expect",
    [
        ("name: [unclosed\n", "malformed YAML"),
        ("name: x\nhand: {model_file: nothere.xml, fingers: [{name: f0, anchor_body: a}]}\n", "required key"),
    ],
)
def test_bad_input_is_one_paragraph_and_exit_2(tmp_path, capsys, text, expect):
    p = tmp_path / "t.yaml"
    p.write_text(text)
    for argv in (["run", str(p)], ["check-model", str(p)], ["bench", "tick", str(p)], ["validate", str(p)]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert expect in err and "Traceback" not in err, (argv, err)


def test_missing_model_file_in_run(tmp_path, capsys):
    text = FAKE_TASK.read_text().replace("hand3.xml", "missing_hand.xml")
    p = tmp_path / "t.yaml"
    p.write_text(text)
    assert main(["run", str(p), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "hand.model_file: model file not found" in err and "Traceback" not in err
    assert not (tmp_path / "r").exists()  # nothing ran, nothing written


def test_missing_back_end_says_so(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "qproll.apps.bench_tick", None)
    assert main(["bench", "tick", str(FAKE_TASK)]) == 2
    err = capsys.readouterr().err
    assert "qproll.apps.bench_tick.bench_tick" in err and "not part of this installation" in err
    with pytest.raises(BackendMissing, match="has no 'nothing_here'"):
        import_backend("qproll.task.schema", "nothing_here", "a test")


def test_plot_redraws_a_run_folder(tmp_path, capsys, fake_task, run_fake):
    _, out, _ = run_fake(fake_task)
    assert main(["plot", str(out)]) == 0
    written = [Path(p) for p in capsys.readouterr().out.split()]
    assert len(written) == 5 and all(p.stat().st_size > 10_000 for p in written)
    assert main(["plot", str(tmp_path)]) == 2
    assert "not a run folder" in capsys.readouterr().err


def test_console_entry_point_runs():
    r = subprocess.run([sys.executable, "-m", "qproll", "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0
    for sub in ("validate", "run", "plot", "check-model", "bench", "emulate"):
        assert sub in r.stdout
