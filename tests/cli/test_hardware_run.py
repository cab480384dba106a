"""``qproll run --plant hardware``: the loop drives hardware.driver.HandDriver against the hand emulator
(a separate process serving the task's MuJoCo plant on loopback, in real time) and the run folder is
built from what the driver reports — vision pose, tactile forces, no ground truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from qproll.apps.runlog import load_log
from qproll.cli import main
from qproll.task.loading import load_task

REPO = Path(__file__).parents[2]
TASK = REPO / "problems" / "cylinder_spin.yaml"

pytestmark = pytest.mark.slow


def test_run_against_the_emulated_hand(tmp_path, capsys):
    process = pytest.importorskip("hardware.process")
    task_file = tmp_path / "task.yaml"
    data = yaml.safe_load(TASK.read_text())
    data["hand"]["model_file"] = str(load_task(TASK).model_path())
    task_file.write_text(yaml.safe_dump(data, sort_keys=False))
    # Generous timeouts: CI machines are shared, and a cold cache compiles the plant's flexure law first.
    with process.EmulatorProcess([str(task_file)], ready_timeout_s=90.0, max_duration_s=150.0) as emu:
        # A generous connect timeout: CI machines are shared and the emulator starts a MuJoCo model.
        data["plant"]["hardware"] = {"hand_host": emu.host, "hand_port": emu.port, "connect_timeout_s": 10.0}
        task_file.write_text(yaml.safe_dump(data, sort_keys=False))
        out = tmp_path / "run"
        rc = main(
            ["run", str(task_file), "--plant", "hardware", "--duration", "0.5", "--out", str(out), "--quiet"]
        )
        reset = emu.wait_event("reset", 1.0)
        active = emu.wait_event("active", 1.0)
    err = capsys.readouterr().err
    assert (out / "summary.json").is_file(), f"the run did not start (exit {rc}): {err[-1500:]}"
    s = json.loads((out / "summary.json").read_text())
    assert reset is not None and active is not None  # the driver reset the hand, then it tracked
    assert s["plant"] == "hardware"
    # A loaded machine may make the driver's supervisor stop the run on stale readings: that must be a
    # recorded safe stop with its reason, never a crash.
    assert s["end_reason"] in ("completed", "safe_stop"), s["message"]
    if s["end_reason"] == "completed":
        assert s["ticks"] == 250 and rc in (0, 1)
    else:
        assert "hold" in s["message"] and rc == 1
    log = load_log(out / "log.npz")
    assert log["t_s"].shape[0] == s["ticks"] >= 1
    # Paced by the wall clock: the period jitter is reported, recomputable from the tick start times.
    if s["ticks"] > 2:
        jitter = 1e6 * np.abs(np.diff(log["tick_start_wall_s"]) - log["dt_s"])
        assert s["period_jitter_us"]["median"] == pytest.approx(np.median(jitter))
        assert s["period_jitter_us"]["max"] == pytest.approx(jitter.max())
    # Without ground truth the measured pose is the vision pose, slip is unknown, forces come from tactile.
    assert np.array_equal(log["T_wo"], log["T_wo_obs"])
    assert np.all(np.isnan(log["slip_m"])) and s["max_slip_m"] is None
    assert np.all(log["normal_force_n"] > 0.5)
    assert (out / "plots" / "forces.png").is_file()
    # The driver's own log sits beside ours.
    assert (out / "hardware_commands.npz").is_file() and (out / "hardware.json").is_file()
