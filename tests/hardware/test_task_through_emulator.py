"""``qproll run TASK --plant hardware`` against ``python -m hardware.emulator TASK`` (the MuJoCo plant in
real time behind the protocol, a separate process on loopback), compared with the same task in pure
simulation — cleanly and with 5 % packet loss and 2 ms of jitter in both directions.

Shortened to 2 s of the task to stay within the test budget. Tolerance: every run succeeds by the task's
own criteria, keeps the grasp, runs every tick, and its tracking RMS differs from the sim run's by less
than 0.015 rad (30 % of the task's own 0.05 rad limit). Measured on this 2-core machine under a load
average of 6–8 (other work running), with the hand and the controller under SCHED_FIFO: sim 0.0044 rad,
hardware 0.0088–0.0105 rad clean and with loss + jitter, min normal force 1.32–1.33 N in both (sim
1.31 N). Without SCHED_FIFO on such a loaded machine the controller's ticks (median 1.9 ms for a 2 ms
period) fall behind the real-time hand and the run can fail; on an idle machine that is not needed.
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

# wall-clock runs: reruns as in test_emulator.py
pytestmark = [pytest.mark.slow, pytest.mark.flaky(reruns=2, reruns_delay=1)]
# The real-time comparison needs a machine that runs the controller's tick in well under the 2 ms period
# (the driver's own I/O and the emulated hand share the 2 cores): above this the run cannot keep up.
MAX_SIM_TICK_MEDIAN_US = 800.0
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


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    """The pure-sim run, once for both parameterisations."""
    out = tmp_path_factory.mktemp("sim") / "run"
    rc, summary, log = _run(TASK, out)
    if rc != 0 or summary is None or not summary["success"]:
        pytest.skip(f"the pure-sim run does not succeed here, nothing to compare: {log[-500:]}")
    tick = summary["tick_time_us"]["median"]
    if tick > MAX_SIM_TICK_MEDIAN_US:
        pytest.skip(
            f"this machine runs the controller's tick in {tick:.0f} µs (median, pure sim): too slow for "
            f"the 2 ms real-time comparison (needs < {MAX_SIM_TICK_MEDIAN_US:.0f} µs)"
        )
    return summary, out


@pytest.mark.skipif(
    not _have_backends(), reason="needs qproll.cli, sim.plant and problems/cylinder_spin.yaml"
)
@pytest.mark.parametrize(
    "faults", [{}, {"loss": 0.05, "jitter_s": 0.002, "seed": 1}], ids=["clean", "loss5pct_jitter2ms"]
)
def test_cylinder_spin_through_the_emulator_matches_sim(
    sim_run: tuple[dict, Path], tmp_path: Path, faults: dict
) -> None:
    sim, sim_dir = sim_run
    # The hand's own watchdog (the backstop for a dead controller) is set to 0.25 s here: the QP
    # controller's ticks and GIL-holding solver calls can delay the driver on a loaded shared machine.
    args = [
        str(TASK),
        "--realtime-priority",
        "10",
        "--command-timeout-s",
        "0.25",
        "--faults",
        json.dumps(faults),
    ]
    emu = EmulatorProcess(args, ready_timeout_s=60.0, max_duration_s=90.0).start()
    try:
        spec = yaml.safe_load(TASK.read_text())
        spec["hand"]["model_file"] = str((TASK.parent / spec["hand"]["model_file"]).resolve())
        # The controller process runs SCHED_FIFO below the hand, as it would on a real rig: other
        # processes on a shared machine then cannot delay its ticks (bounded: the run is 2 s). Every
        # other hardware setting is the default.
        spec.setdefault("plant", {})["hardware"] = {
            "hand_port": emu.port,
            "connect_timeout_s": 10.0,
            "realtime_priority": 5,
        }
        hw_task = tmp_path / "cylinder_spin_hw.yaml"
        hw_task.write_text(yaml.safe_dump(spec))
        rc_hw, hw, log_hw = _run(hw_task, tmp_path / "hw", "--plant", "hardware")
    finally:
        summary = emu.stop()
    assert hw is not None, log_hw[-2000:]
    print(
        f"\ncylinder_spin {faults or 'clean'}: sim tracking RMS {sim['tracking_rms_rad']:.4f} rad, final "
        f"{sim['final_error_rad']:.4f}; hardware {hw['tracking_rms_rad']:.4f}, final {hw['final_error_rad']:.4f}, "
        f"min normal force {hw['min_normal_force_n']:.2f} N (sim {sim['min_normal_force_n']:.2f}), "
        f"tick median {hw['tick_time_us']['median']:.0f} us, deadline misses {hw['deadline_misses']}"
    )
    assert rc_hw == 0 and hw["success"], f"{hw['end_reason']}: {hw['message']} {hw['failures']}"
    assert hw["plant"] == "hardware" and hw["grasp_maintained"]
    assert hw["ticks"] == sim["ticks"]
    assert abs(hw["tracking_rms_rad"] - sim["tracking_rms_rad"]) < 0.015
    # The same run folder, plus the driver's own log (desired vs applied, interventions, link counters).
    assert set(os.listdir(tmp_path / "hw")) - set(os.listdir(sim_dir)) <= {
        "hardware.json",
        "hardware_commands.npz",
    }
    assert set(os.listdir(sim_dir)) <= set(os.listdir(tmp_path / "hw"))
    if faults:
        assert summary is not None and summary["faults_tx"]["lost"] > 0 and summary["faults_rx"]["lost"] > 0
