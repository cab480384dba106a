"""The engine plugin qproll.flexure (sim/flexure_plugin.py): the same law and slip measure as the Python
path, state that follows MuJoCo's copy and reset, and a plant that steps identically either way."""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from qproll.control.plant import Command
from qproll.task.loading import load_task
from qproll.task.schema import StiffnessConfig
from sim.bench import RollingScript
from sim.build import build_model
from sim.flexure import flexure_terms
from sim.flexure_plugin import load_flexure_plugin, plugin_state
from sim.plant import SimPlant

from ..optional import needs_compiler

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"


@pytest.fixture
def plugin():
    """The plugin, registered (with a C compiler: a failed build or load is a failure that shows why)."""
    available, why = load_flexure_plugin()
    assert available, f"the flexure plugin did not build or load, with a C compiler present: {why}"


def _coupled_task():
    """cylinder_spin with a different full (coupled) K per finger, so a mix-up of fingers shows."""
    task = load_task(PROBLEMS / "cylinder_spin.yaml")
    rng = np.random.default_rng(5)
    for i, f in enumerate(task.hand.fingers):
        A = rng.normal(size=(6, 6))
        K = np.diag([0.3, 0.4, 0.5, 400.0, 500.0, 600.0]) * (1.0 + 0.3 * i) + 0.01 * (A @ A.T)
        f.flexure.stiffness = StiffnessConfig(matrix=K.tolist())
    return task


@needs_compiler
@pytest.mark.parametrize("scale", [1e-9, 0.05, 0.5])
def test_plugin_force_is_the_reference_law(scale, plugin):
    """At random flexure deflections, what the plugin adds to qfrc_passive is J_qᵀ(−K log T_f0f) of each
    finger's own K (sim.flexure.flexure_terms, the reference)."""
    task = _coupled_task()
    m, idx = build_model(task, flexure_plugin=True)
    m0, _ = build_model(task)
    d, d0 = mujoco.MjData(m), mujoco.MjData(m0)
    rng = np.random.default_rng(2)
    for a in idx.flex_qpos_adr:
        d.qpos[a : a + 6] = scale * rng.uniform(-1, 1, 6) * [0.01, 0.01, 0.01, 1.0, 1.0, 1.0]
    d0.qpos[:] = d.qpos
    mujoco.mj_forward(m, d)
    mujoco.mj_forward(m0, d0)
    tau = d.qfrc_passive - d0.qfrc_passive
    for i, (a, v) in enumerate(zip(idx.flex_qpos_adr, idx.flex_dof_adr, strict=True)):
        ref, _ = flexure_terms(d.qpos[a : a + 6], idx.K[i])
        assert np.abs(tau[v : v + 6] - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max())
        tau[v : v + 6] = 0.0
    assert not tau.any(), "the plugin wrote outside the flexure joints"


def _rolled(plant: SimPlant, seconds: float = 0.5) -> SimPlant:
    plant.reset()
    script = RollingScript(plant, n_grid=11)
    dq = np.zeros(len(plant.joint_names))
    for k in range(round(seconds / 0.002)):
        plant.write(Command(t=plant.time, q_des=script(k * 0.002), dq_des=dq))
        plant.step(0.002)
    return plant


@needs_compiler
@pytest.mark.parametrize("task_file", ["cylinder_spin.yaml", "screw.yaml", "free_cylinder_4f.yaml"])
def test_plant_steps_the_same_with_the_plugin_and_from_python(task_file, plugin):
    """0.5 s of scripted rolling with sensors: state, slip integral, delivered readings and the truth agree
    between the plugin and the Python path. The laws differ by rounding only (the two libraries are
    compiled separately, ~1e-16); the iterative contact solver, stopping at its tolerance, lets that grow
    to ~1e-8 over 0.5 s on the four-finger free object, hence 1e-7."""
    task = load_task(PROBLEMS / task_file)
    a = _rolled(SimPlant(task, flexure_backend="plugin"))
    b = _rolled(SimPlant(task, flexure_backend="compiled"))
    assert (a.flexure_mode, b.flexure_mode) == ("plugin", "compiled")
    assert np.abs(a.data.qpos - b.data.qpos).max() < 1e-7
    sa, sb = a.slip_m, b.slip_m
    assert sb.min() > 1e-6, "the script should make the contacts creep a little"
    assert np.allclose(sa, sb, rtol=1e-4, atol=0)
    oa, ob = a.read(), b.read()
    for x, y in zip(oa.tactile, ob.tactile, strict=True):
        assert x.seq == y.seq and x.t_capture == y.t_capture
        assert np.allclose(x.F_con_a, y.F_con_a, rtol=0, atol=1e-5)
    assert oa.object.seq == ob.object.seq
    ta, tb = a.truth(), b.truth()
    assert np.allclose(ta.F_flex_f0, tb.F_flex_f0, rtol=0, atol=1e-5)
    assert np.allclose(ta.slip_m, sa)


@needs_compiler
def test_contact_state_is_that_of_the_contact_list(plugin):
    """The plugin's per-step contact state (present, deepest normal) gives the same ν_f and flags as
    scanning MuJoCo's contact list after the step, on a rolling grasp and after lifting one finger off."""
    plant = _rolled(SimPlant(load_task(PROBLEMS / "cylinder_spin.yaml"), flexure_backend="plugin"), 0.2)
    for lift in (False, True):
        if lift:  # pull finger 0's tip 5 mm back from the object (−ν): no contact in the next step
            a = plant.index.flex_qpos_adr[0]
            plant.data.qpos[a : a + 3] -= 0.005 * plant._nu_f[0]
            plant.step(0.001)
        nu, flags = plant._nu_f.copy(), plant._in_contact > 0.5
        nu_scan, flags_scan = np.full((3, 3), np.nan), np.zeros(3, dtype=bool)
        plant._scan_contact_list(plant.data, nu_scan, flags_scan)
        assert np.array_equal(flags, flags_scan)
        assert flags.tolist() == ([False, True, True] if lift else [True, True, True])
        assert np.allclose(nu[flags], nu_scan[flags], rtol=0, atol=1e-15)
        assert np.allclose(np.linalg.norm(nu, axis=1), 1.0, rtol=0, atol=1e-14)


@needs_compiler
def test_slip_state_follows_copy_and_reset(plugin):
    """The slip integral is plugin state: mj_copyData carries it, mj_resetData zeroes it, and plant.reset
    restarts it (it then holds the settling's slip, the same as a fresh plant's)."""
    task = load_task(PROBLEMS / "cylinder_spin.yaml")
    fresh = SimPlant(task, flexure_backend="plugin")
    fresh.reset()
    plant = _rolled(SimPlant(task, flexure_backend="plugin"), 0.2)
    m, idx = plant.model, plant.index
    s = plant.slip_m
    assert s.min() > 0.0
    d2 = mujoco.MjData(m)
    mujoco.mj_copyData(d2, m, plant.data)
    assert np.array_equal(plugin_state(m, d2, idx.tip_body)[0], s)
    mujoco.mj_resetData(m, d2)
    slip, present, nu_f = plugin_state(m, d2, idx.tip_body)
    assert not slip.any() and not present.any()
    assert np.array_equal(nu_f, np.tile([0.0, 0.0, 1.0], (3, 1)))  # the dome apex
    assert s.min() > 2.0 * fresh.slip_m.max()
    plant.reset()
    assert np.array_equal(plant.slip_m, fresh.slip_m)


def test_without_a_compiler_the_plant_falls_back_to_python(monkeypatch):
    """No C compiler: the plugin reports why and 'auto' runs the law from Python (a law library compiled
    earlier in this process stays usable, hence compiled or numpy)."""
    monkeypatch.setenv("CC", "/nonexistent/cc")
    ok, note = load_flexure_plugin.__wrapped__()
    assert not ok and "no C compiler" in note
    monkeypatch.setattr("sim.plant.load_flexure_plugin", lambda: (False, note))
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        plant = SimPlant(load_task(PROBLEMS / "cylinder_spin.yaml"), sensors=False)
    assert plant.flexure_mode in ("compiled", "numpy") and plant.model.nplugin == 0
    with pytest.raises(RuntimeError, match="no C compiler"):
        SimPlant(load_task(PROBLEMS / "cylinder_spin.yaml"), flexure_backend="plugin")
