"""Model check: the plant's slow-motion response against the rate equations (Eq. 1), per scene.

The goal (plant issue, item 7) is ≤ 10 % relative error on the object twist for slow anchor motions on the
cylinder, screw and free-sphere scenes; the wrench rates are held to the same 10 %. Negative controls show
that the check fails when the model is wrong: a model without the cylinder's axial support (twist), and a
plant whose flexures are twice as stiff in translation as the model believes (wrench rates).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from qproll.mechanics import lie
from qproll.task.loading import load_task
from sim.plant import SimPlant
from sim.validate import _rate_profile, _slope, _twist_slope, check_model

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"
GOAL = 0.10
MOTIONS = {"roll_f0", "roll_f1", "roll_f2", "rotate_all"}  # the motions checked on every scene (at least)


def test_twist_fit_is_exact_for_a_constant_twist():
    V = np.array([0.3, -0.2, 0.5, 0.01, 0.02, -0.03])
    T0 = lie.make_pose(lie.exp_so3(np.array([0.1, 0.4, -0.2])), np.array([0.05, -0.02, 0.1]))
    t = np.linspace(0.0, 0.1, 51)
    T = np.array([lie.exp_se3(V * tk) @ T0 for tk in t])
    np.testing.assert_allclose(_twist_slope(t, T, T[25]), V, atol=1e-12)
    F = np.outer(t, np.arange(6.0)) + 3.0
    np.testing.assert_allclose(_slope(t, F), np.arange(6.0), atol=1e-12)


def test_rate_profile_is_smooth_and_consistent():
    """ṡ rises from 0 to 1 continuously and s is its integral (midpoint rule, 1e-7)."""
    ramp, dt = 0.05, 1e-5
    ts = np.arange(0.0, 0.1, dt)
    s, sd = np.array([_rate_profile(t, ramp) for t in ts]).T
    assert sd[0] == 0.0 and sd[-1] == 1.0 and np.all(np.diff(sd) >= -1e-15)
    np.testing.assert_allclose(np.diff(s), 0.5 * (sd[1:] + sd[:-1]) * dt, atol=1e-9)
    assert _rate_profile(ramp, ramp) == pytest.approx(_rate_profile(ramp - 1e-12, ramp), abs=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("problem", ["cylinder_spin", "screw", "sphere_reorient"])
def test_plant_follows_the_rate_equations(problem):
    report = check_model(load_task(PROBLEMS / f"{problem}.yaml"))
    json.dumps(report)  # the report is plain data
    assert {"object_twist_rel_error", "contact_wrench_rate_rel_error", "motions"} <= report.keys()
    assert {m["name"] for m in report["motions"]} >= MOTIONS
    hold = report["hold_object_twist"]
    for m in report["motions"]:
        # Each motion moves the object well above the drift with the anchors held (so the ratio means
        # something): ≥ 0.01 rad/s or ≥ 1 mm/s, and ≥ 100× the hold drift.
        speed = m["object_speed_measured"]
        assert speed["omega_rad_s"] > 0.01 or speed["v_centre_m_s"] > 1e-3, m
        assert (
            speed["omega_rad_s"] > 100 * hold["omega_rad_s"]
            or speed["v_centre_m_s"] > 100 * hold["v_centre_m_s"]
        )
        assert m["min_normal_force_n"] > 0.5  # the grasp held throughout
        assert m["object_twist_rel_error"] <= GOAL, m
        assert m["contact_wrench_rate_rel_error"] <= GOAL, m
    assert report["object_twist_rel_error"] == max(m["object_twist_rel_error"] for m in report["motions"])


@pytest.mark.slow
def test_check_fails_for_a_model_without_the_support():
    """The plant's cylinder sits on its axial support; a model that thinks it is free mispredicts the roll."""
    task = load_task(PROBLEMS / "cylinder_spin.yaml")
    wrong = task.model_copy(deep=True)
    wrong.object.environment.type = "free"
    report = check_model(wrong, plant_factory=lambda _: SimPlant(task, sensors=False))
    assert report["object_twist_rel_error"] > 3 * GOAL


@pytest.mark.slow
def test_check_fails_for_a_wrong_flexure_stiffness():
    """Flexures twice as stiff in translation as the model believes: the twist (kinematic at this light load,
    mechanics.md O10) still agrees, the wrench rates do not."""
    task = load_task(PROBLEMS / "cylinder_spin.yaml")
    stiff = task.model_copy(deep=True)
    for f in stiff.hand.fingers:
        k = f.flexure.stiffness
        k.translational_n_per_m = [2.0 * x for x in k.translational_n_per_m]
    report = check_model(task, plant_factory=lambda _: SimPlant(stiff, sensors=False))
    assert report["object_twist_rel_error"] <= GOAL
    assert report["contact_wrench_rate_rel_error"] > 3 * GOAL
    assert {m["name"] for m in report["motions"]} >= MOTIONS
    assert all(math.isfinite(m["sigma_min"]) and m["sigma_min"] > 0 for m in report["motions"])
