"""How runs end: completed, grasp lost, safe stop, controller error, Ctrl-C — each still writes the whole
run folder with the reason; and the loop's deadline accounting (with an injected clock, not timed)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from qproll.apps.build import make_reference
from qproll.apps.loop import EndReason, run_loop
from qproll.apps.runlog import RunLog, load_log


def _folder_complete(out):
    log = load_log(out / "log.npz")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ticks"] == log["t_s"].shape[0]
    return log, summary


def test_grasp_lost_stops_the_run_after_the_timeout(fake_task, run_fake):
    lose_at = 0.3
    summary, out, _ = run_fake(fake_task, plant_kw={"lose_contact_at_s": lose_at})
    log, on_disk = _folder_complete(out)
    assert summary["end_reason"] == "grasp_lost" and summary["ended_early"]
    assert "f0" in summary["message"]
    assert not summary["grasp_maintained"] and not summary["success"]
    assert summary["min_normal_force_n"] == 0.0
    dt = 1.0 / fake_task.loop.rate_hz
    # Stopped once f0 was out of contact for grasp_loss_timeout_s (to within one tick).
    out_ticks = int(np.sum(~log["in_contact"][:, 0]))
    assert out_ticks == pytest.approx(fake_task.loop.grasp_loss_timeout_s / dt, abs=1)
    assert summary["first_contact_loss_s"] == pytest.approx(lose_at, abs=dt)
    assert on_disk["end_reason"] == "grasp_lost"


def test_safe_stop_when_the_plant_keeps_asking_to_hold(fake_task, run_fake):
    summary, out, _ = run_fake(fake_task, plant_kw={"hold_at_s": 0.25})
    _folder_complete(out)
    assert summary["end_reason"] == "safe_stop"
    assert "stale sensor" in summary["message"]
    dt = 1.0 / fake_task.loop.rate_hz
    assert summary["duration_s"] == pytest.approx(0.25 + fake_task.loop.hold_timeout_s, abs=1.5 * dt)
    assert not summary["success"]


def test_a_brief_hold_is_ridden_out(fake_task, run_fake):
    brief = 0.5 * fake_task.loop.hold_timeout_s
    summary, _, _ = run_fake(fake_task, plant_kw={"hold_at_s": 0.25, "hold_until_s": 0.25 + brief})
    assert summary["end_reason"] == "completed"
    assert summary["ticks"] == round(fake_task.run_duration_s() * fake_task.loop.rate_hz)


def test_controller_error_is_recorded_with_the_ticks_before_it(fake_task, run_fake):
    summary, out, _ = run_fake(fake_task, controller_kw={"fail_at_s": 0.2})
    _folder_complete(out)
    assert summary["end_reason"] == "error"
    assert "infeasible" in summary["message"]
    assert summary["ticks"] == round(0.2 * fake_task.loop.rate_hz)
    assert isinstance(summary["error"], Exception)


def test_ctrl_c_finishes_the_tick_and_writes_everything(fake_task, run_fake):
    summary, out, _ = run_fake(fake_task, plant_kw={"interrupt_at_s": 0.4})
    log, on_disk = _folder_complete(out)
    assert summary["end_reason"] == "interrupted"
    assert on_disk["ticks"] == pytest.approx(0.4 * fake_task.loop.rate_hz, abs=1)
    # The last tick recorded is complete (no half-written rows).
    assert np.all(np.isfinite(log["q_des"])) and np.all(np.isfinite(log["T_wo"]))


class _Clock:
    """Advances by ``tick`` on every call: read → write then takes exactly one ``tick``."""

    def __init__(self, tick):
        self.now, self.tick = 0.0, tick

    def __call__(self):
        self.now += self.tick
        return self.now


@pytest.mark.parametrize("period_fraction, misses", [(0.4, False), (1.5, True)])
def test_deadline_accounting(fake_task, fakes, period_fraction, misses):
    dt = 1.0 / fake_task.loop.rate_hz
    plant = fakes.FakePlant(fake_task)
    obs = plant.reset()
    ctl = fakes.FakeController(fake_task)
    ctl.reset(obs)
    n = 40
    log = RunLog.for_task(fake_task, n, list(plant.joint_names))
    clock = _Clock(period_fraction * dt)
    res = run_loop(plant, ctl, make_reference(fake_task, plant.truth().T_wo), log, fake_task, n, clock=clock)
    assert res.end_reason is EndReason.COMPLETED and res.ticks == n
    a = log.arrays
    # One clock call before read and one after write per tick: tick time is exactly one clock step.
    assert np.allclose(a["tick_time_s"], period_fraction * dt)
    assert bool(a["deadline_miss"].all()) is misses and bool(a["deadline_miss"].any()) is misses
    assert np.all(np.diff(a["tick_start_wall_s"]) > 0)


def test_progress_reports_ticks_and_status(fake_task, fakes):
    plant = fakes.FakePlant(fake_task)
    obs = plant.reset()
    ctl = fakes.FakeController(fake_task)
    ctl.reset(obs)
    calls = []
    n = 30
    log = RunLog.for_task(fake_task, n, list(plant.joint_names))
    run_loop(
        plant,
        ctl,
        make_reference(fake_task, plant.truth().T_wo),
        log,
        fake_task,
        n,
        progress=lambda *a: calls.append(a),
        progress_period_s=0.0,
    )
    assert calls[-1][0] == n and calls[-1][1] == n
    assert calls[-1][2] == pytest.approx(n / fake_task.loop.rate_hz)
    assert calls[-1][4] == "optimal"


@pytest.mark.parametrize("fail_at_s, ticks", [(0.0, 0), (0.005, 1)])
def test_a_run_that_stops_at_once_still_writes_its_folder(fake_task, run_fake, fail_at_s, ticks):
    _, out, _ = run_fake(fake_task, controller_kw={"fail_at_s": fail_at_s}, plots=True)
    _, on_disk = _folder_complete(out)
    assert on_disk["ticks"] == ticks and on_disk["end_reason"] == "error" and not on_disk["success"]
    # Nothing measured is null, never NaN or a made-up zero.
    assert (on_disk["tracking_rms_rad"] is None) == (ticks == 0)
    assert (on_disk["tick_time_us"]["median"] is None) == (ticks == 0)
    assert len(list((out / "plots").glob("*.png"))) == (0 if ticks == 0 else 5)


@pytest.mark.parametrize("fail_at_s", [None, 0.05])
def test_setup_objects_are_frozen_during_the_ticks_and_unfrozen_after(fake_task, fakes, fail_at_s):
    """gc.freeze() before the first tick (the controller sees a non-empty permanent generation at every
    tick) and gc.unfreeze() after the loop, also when the controller raises."""
    import gc

    plant = fakes.FakePlant(fake_task)
    obs = plant.reset()
    kw = {} if fail_at_s is None else {"fail_at_s": fail_at_s}
    ctl = fakes.FakeController(fake_task, **kw)
    ctl.reset(obs)
    frozen: list[int] = []
    step = ctl.step

    def counting_step(o):
        frozen.append(gc.get_freeze_count())
        return step(o)

    ctl.step = counting_step
    n = 20
    log = RunLog.for_task(fake_task, n, list(plant.joint_names))
    assert gc.get_freeze_count() == 0
    res = run_loop(plant, ctl, make_reference(fake_task, plant.truth().T_wo), log, fake_task, n)
    assert res.end_reason is (EndReason.COMPLETED if fail_at_s is None else EndReason.ERROR)
    assert frozen and min(frozen) > 0  # the plant, controller and log were frozen at every tick
    assert gc.get_freeze_count() == 0
