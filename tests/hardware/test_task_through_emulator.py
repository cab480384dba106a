"""``qproll run TASK --plant hardware`` against ``python -m hardware.emulator TASK`` (the MuJoCo plant in
real time behind the protocol), compared with the same task in pure simulation.

Shortened to 2 s of the task to stay within the test budget. Tolerance: both runs succeed, keep the
grasp, and their tracking RMS differ by less than 0.01 rad (the hardware run sees a few ms of link delay
and real-time scheduling; the success criteria themselves are the task's).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from hardware.process import EmulatorProcess

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]
TASK = ROOT / "problems" / "cylinder_spin.yaml"
DURATION_S = "2.0"


def _have_backends() -> bool:
    try:
        import qproll.cli  # noqa: F401
        import sim.plant  # noqa: F401
    except ImportError:
        return False
    return TASK.is_file()


def _run(task: Path, out: Path, *extra: str) -> tuple[int, dict | None, str]:
    cmd = [sys.executable, "-m", "qproll", "run", str(task), "--out", str(out), "--no-plots", "--quiet"]
    cmd += ["--duration", DURATION_S, *extra]
    p = subprocess.run(
        cmd, capture_output=True, text=True, timeout=120, env=dict(os.environ, OMP_NUM_THREADS="1"), cwd=ROOT
    )
    s = out / "summary.json"
    return p.returncode, json.loads(s.read_text()) if s.is_file() else None, p.stdout + p.stderr


@pytest.mark.skipif(
    not _have_backends(), reason="needs qproll.cli, sim.plant and problems/cylinder_spin.yaml"
)
def test_cylinder_spin_through_the_emulator_matches_sim(tmp_path: Path) -> None:
    rc_sim, sim, log_sim = _run(TASK, tmp_path / "sim")
    if rc_sim != 0 or sim is None or not sim["success"]:
        pytest.skip(f"the pure-sim run does not succeed here, nothing to compare: {log_sim[-500:]}")
    emu = EmulatorProcess([str(TASK)], ready_timeout_s=60.0, max_duration_s=90.0).start()
    try:
        spec = yaml.safe_load(TASK.read_text())
        spec["hand"]["model_file"] = str((TASK.parent / spec["hand"]["model_file"]).resolve())
        spec.setdefault("plant", {})["hardware"] = {"hand_port": emu.port, "connect_timeout_s": 10.0}
        hw_task = tmp_path / "cylinder_spin_hw.yaml"
        hw_task.write_text(yaml.safe_dump(spec))
        rc_hw, hw, log_hw = _run(hw_task, tmp_path / "hw", "--plant", "hardware")
    finally:
        emu.stop()
    assert hw is not None, log_hw[-2000:]
    assert rc_hw == 0 and hw["success"], f"{hw['end_reason']}: {hw['message']} {hw['failures']}"
    assert hw["plant"] == "hardware" and hw["grasp_maintained"]
    assert hw["ticks"] == sim["ticks"]
    assert abs(hw["tracking_rms_rad"] - sim["tracking_rms_rad"]) < 0.01
    assert set(os.listdir(tmp_path / "hw")) >= set(os.listdir(tmp_path / "sim")) - {"plots"}
