"""``qproll run --plant hardware``: the loop drives hardware.driver.HandDriver, with the task's QP controller,
against the hand emulator (a separate process serving the task's MuJoCo plant on loopback, in lockstep, so
the run is the same on any machine) and the run folder is built from what the driver reports — vision pose,
tactile forces, no ground truth. The run must succeed."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from hardware.process import EmulatorProcess
from qproll.apps.runlog import load_log
from qproll.cli import main
from qproll.task.loading import load_task

REPO = Path(__file__).parents[2]
TASK = REPO / "problems" / "cylinder_spin.yaml"

pytestmark = pytest.mark.slow


def test_run_against_the_emulated_hand(tmp_path, capsys):
    task_file = tmp_path / "task.yaml"
    data = yaml.safe_load(TASK.read_text())
    data["hand"]["model_file"] = str(load_task(TASK).model_path())
    task_file.write_text(yaml.safe_dump(data, sort_keys=False))
    # Generous timeouts: a cold cache compiles the plant's flexure law before the emulator is ready.
    with EmulatorProcess([str(task_file), "--lockstep"], ready_timeout_s=120.0, max_duration_s=600.0) as emu:
        data["plant"]["hardware"] = {
            "hand_host": emu.host,
            "hand_port": emu.port,
            "connect_timeout_s": 60.0,
            "lockstep": True,
        }
        task_file.write_text(yaml.safe_dump(data, sort_keys=False))
        out = tmp_path / "run"
        rc = main(
            ["run", str(task_file), "--plant", "hardware", "--duration", "0.5", "--out", str(out), "--quiet"]
        )
        reset = emu.wait_event("reset", 10.0)
        active = emu.wait_event("active", 10.0)
    err = capsys.readouterr().err
    assert (out / "summary.json").is_file(), f"the run did not start (exit {rc}): {err[-1500:]}"
    s = json.loads((out / "summary.json").read_text())
    assert reset is not None and active is not None  # the driver reset the hand, then it tracked
    assert s["plant"] == "hardware"
    assert rc == 0 and s["end_reason"] == "completed" and s["success"], (
        s["message"],
        s["failures"],
        err[-1500:],
    )
    assert s["ticks"] == 250 and s["grasp_maintained"]
    log = load_log(out / "log.npz")
    assert log["t_s"].shape[0] == s["ticks"]
    # On the hand's clock the ticks are exactly one period apart, whatever the wall clock did.
    np.testing.assert_allclose(np.diff(log["t_s"]), log["dt_s"], rtol=0.0, atol=1e-9)
    # The period jitter is reported for a hardware run, recomputable from the tick start times.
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
    assert json.loads((out / "hardware.json").read_text())["lockstep"] is True
