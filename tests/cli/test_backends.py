"""The subcommands whose back ends live elsewhere (sim.validate, sim.bench, qproll.apps.bench_solvers,
qproll.apps.bench_tick, hardware.emulator): they are called with the task and report what the back end
returns; a back end that is not installed is reported as such (exit 2); Ctrl-C on a real run."""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from qproll.cli import main

REPO = Path(__file__).parents[2]
TASK = REPO / "problems" / "cylinder_spin.yaml"


def test_check_model_report(tmp_path, capsys):
    out = tmp_path / "check.json"
    assert main(["check-model", str(TASK), "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    for key in ("object_twist_rel_error", "contact_wrench_rate_rel_error", "motions"):
        assert key in report
    assert report["motions"] and all("object_twist_rel_error" in m for m in report["motions"])
    # The headline figures are the largest over the motions.
    assert report["object_twist_rel_error"] == max(m["object_twist_rel_error"] for m in report["motions"])
    text = capsys.readouterr().out
    assert "object twist, largest relative error" in text
    assert all(m["name"] in text for m in report["motions"])


def test_bench_sim(tmp_path):
    out = tmp_path / "sim.json"
    assert main(["bench", "sim", str(TASK), "--seconds", "0.2", "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["task"] == "cylinder_spin"
    assert set(r["real_time_factor"]) == {"without_sensors", "with_sensors"}
    for key, sensors in (("without_sensors", False), ("with_sensors", True)):
        assert r[key]["sensors"] is sensors and r[key]["simulated_s"] == pytest.approx(0.2, abs=0.01)
        assert r["real_time_factor"][key] == r[key]["real_time_factor"] > 0


def test_bench_solvers_forwards_its_options(tmp_path):
    out = tmp_path / "bench"
    argv = ["bench", "solvers", "--synthetic", "--ticks", "5", "--repeats", "1", "--solvers", "daqp"]
    assert main([*argv, "--modes", "cold", "--out", str(out)]) == 0
    assert (out / "results.csv").is_file() and (out / "report.md").is_file()
    assert (
        main(["bench", "solvers", "--modes", "lukewarm", "--synthetic", "--ticks", "2", "--out", str(out)])
        == 2
    )


def test_bench_tick_runs_or_says_it_is_missing(tmp_path, capsys):
    out = tmp_path / "tick.json"
    rc = main(["bench", "tick", str(TASK), "--ticks", "20", "--json", str(out)])
    if importlib.util.find_spec("qproll.apps.bench_tick") is None:
        assert rc == 2
        assert "qproll.apps.bench_tick.bench_tick" in capsys.readouterr().err
    else:
        assert rc == 0 and json.loads(out.read_text())
        assert "controller:solver" in capsys.readouterr().out  # the table, printed as well


@pytest.mark.slow
def test_emulate_serves_and_stops_by_itself():
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    p = subprocess.Popen(
        [sys.executable, "-m", "qproll", "emulate", str(TASK), "--idle-exit", "1", "--max-duration", "20"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    assert out.startswith("READY 127.0.0.1 ")
    assert '"why": "idle_exit_s"' in out


@pytest.mark.slow
def test_ctrl_c_on_a_real_run_writes_the_folder(tmp_path):
    out = tmp_path / "run"
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    p = subprocess.Popen(
        [sys.executable, "-m", "qproll", "run", str(TASK), "--out", str(out), "--no-plots"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        t_end = time.monotonic() + 60
        while not (out / "task.yaml").is_file() and time.monotonic() < t_end:
            time.sleep(0.05)
        time.sleep(1.5)  # into the loop
        p.send_signal(signal.SIGINT)
        _, stderr = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, stderr
    assert "Traceback" not in stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["end_reason"] == "interrupted" and 0 < s["ticks"] < 3500
    with np.load(out / "log.npz") as z:
        assert z["t_s"].shape == (s["ticks"],)


def test_compare_is_forwarded(capsys):
    assert main(["compare", "--help"]) == 0
    assert "--controllers" in capsys.readouterr().out
    assert main(["compare"]) == 2  # its own parser: the task is required
    assert "required" in capsys.readouterr().err
