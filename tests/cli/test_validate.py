"""``qproll validate``: every shipped task is valid; a table of deliberately broken task files, each
rejected with exit code 2 and a message naming the file, the key path, the line and what was expected."""

from __future__ import annotations

import copy
import re
from pathlib import Path

import pytest
import yaml

from qproll.cli import main
from qproll.task.feasibility import check_initial_grasp
from qproll.task.loading import load_task

REPO = Path(__file__).parents[2]
SHIPPED = sorted((REPO / "problems").glob("*.yaml"))
BASE = REPO / "problems" / "cylinder_spin.yaml"


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_task_validates(path, capsys):
    assert main(["validate", str(path)]) == 0, capsys.readouterr().err
    assert "ok" in capsys.readouterr().out


def _base() -> dict:
    data = yaml.safe_load(BASE.read_text())
    data["hand"]["model_file"] = str(load_task(BASE).model_path())
    return data


def _set(path: str, value):
    def mutate(d):
        keys = [int(k) if k.isdigit() else k for k in path.split(".")]
        for k in keys[:-1]:
            d = d.setdefault(k, {}) if isinstance(d, dict) else d[k]
        if value is _DELETE:
            del d[keys[-1]]
        else:
            d[keys[-1]] = value

    return mutate


_DELETE = object()


def _all(*mutations):
    def mutate(d):
        for m in mutations:
            m(d)

    return mutate


# The first finger's flexure undamped with kr = 5 N·m/rad: its rotational mode (ω = √(kr/I), I = ball
# 4.5e-7 + hinge armature 2e-6 kg·m²) is stable for steps up to 2/ω = 1.40 ms; 2 ms is one tick at 500 Hz.
_UNSTABLE_STEP = _all(
    _set(
        "hand.fingers.0.flexure",
        {
            "damping_s": 0.0,
            "stiffness": {"rotational_nm_per_rad": [5.0] * 3, "translational_n_per_m": [600.0] * 3},
        },
    ),
    _set("plant.sim", {"timestep_s": 0.002, "contact_solref_s": 0.004}),
)

# (id, mutation, key path expected in the message, text expected in the message)
BROKEN = [
    ("negative radius", _set("object.shape.radius_m", -0.03), "object.shape.radius_m", "greater than 0"),
    ("zero mass", _set("object.mass_kg", 0.0), "object.mass_kg", "greater than 0"),
    (
        "non-SPD stiffness",
        _set("hand.fingers.0.flexure.stiffness.translational_n_per_m", [600.0, -5.0, 600.0]),
        "hand.fingers[0].flexure.stiffness",
        "not positive definite",
    ),
    (
        "asymmetric stiffness",
        _set(
            "hand.fingers.1.flexure.stiffness",
            {"matrix": [[1.0 if i == j else (0.1 if (i, j) == (0, 1) else 0.0) for j in range(6)] for i in range(6)]},
        ),
        "hand.fingers[1].flexure.stiffness",
        "not symmetric",
    ),
    ("min > max force", _set("controller.normal_force", {"min_n": 5.0, "max_n": 2.0, "target_n": 3.0}), "controller.normal_force", "min_n ≤ target_n ≤ max_n"),
    ("unknown key", _set("object.colour", "red"), "object.colour", "unknown key"),
    ("misspelt key", _set("loop.rate", 500), "loop.rate", "unknown key"),
    ("wrong type", _set("loop.rate_hz", "fast"), "loop.rate_hz", "valid number"),
    ("missing key", _set("object.mass_kg", _DELETE), "object.mass_kg", "Field required"),
    ("unknown solver", _set("controller.solver.name", "nosuchqp"), "controller.solver.name", "unknown QP solver"),
    ("unknown shape", _set("object.shape.type", "torus"), "object.shape", "cylinder"),
    ("zero dome axis", _set("hand.fingers.0.fingertip.dome_axis", [0.0, 0.0, 0.0]), "hand.fingers[0].fingertip.dome_axis", "must be a non-zero finite vector"),
    ("zero joint axis", _set("object.environment.axis", [0.0, 0.0, 0.0]), "object.environment.axis", "must be a non-zero finite vector"),
    ("cap beyond hemisphere", _set("hand.fingers.0.fingertip.cap_half_angle_rad", 2.0), "hand.fingers[0].fingertip.cap_half_angle_rad", "less than or equal"),
    ("screw without pitch", _set("object.environment.type", "screw"), "object.environment", "pitch"),
    (
        "waypoints out of order",
        _set("motion.waypoints", [{"t_s": 1.0, "angle_rad": 0.0}, {"t_s": 0.5, "angle_rad": 0.2}]),
        "motion",
        "strictly increasing",
    ),
    ("angle on a free object", _set("object.environment.type", "free"), "motion.waypoints[0].angle_rad", "hinge or screw"),
    ("contact of an unknown finger", _set("initial_grasp.contacts.0.finger", "thumb"), "initial_grasp.contacts[0].finger", "unknown finger"),
    ("contact off the usable band", _set("initial_grasp.contacts.1.height_m", 0.035), "initial_grasp.contacts[1].height_m", "usable band"),
    ("missing model file", _set("hand.model_file", "no_such_hand.xml"), "hand.model_file", "model file not found"),
    ("unknown anchor body", _set("hand.fingers.1.anchor_body", "f9_anchor"), "hand.fingers[1].anchor_body", "not in"),
    ("object out of reach", _set("object.pose", {"position_m": [0.3, 0.0, 0.0]}), "initial_grasp.contacts[0]", "cannot reach"),
    ("object too big", _set("object.shape.radius_m", 0.2), "initial_grasp.contacts[0]", "cannot reach"),
    ("wrong joint count", _set("initial_grasp", {"joint_angles_rad": [0.0, 0.1]}), "initial_grasp.joint_angles_rad", "expected 9 angles"),
    ("bad hardware section", _set("plant.hardware", {"hand_prot": 47100}), "plant.hardware.hand_prot", "unknown key"),
    ("hardware limits reversed", _set("plant.hardware", {"hard_min_rad": [1.0], "hard_max_rad": [0.0]}), "plant.hardware", ""),
    ("direction on a cylinder", _set("initial_grasp.contacts.0.direction", [1.0, 0.0, 0.0]), "initial_grasp.contacts[0].direction", "placed by azimuth_rad"),
    # The physically impossible: each named at its key, with the limit it breaks.
    ("grip above the force bounds", _set("initial_grasp.grip_force_n", 500.0), "initial_grasp.grip_force_n", "500 N is outside the controller's normal-force bounds [controller.normal_force.min_n, max_n] = [0.3, 8] N"),
    ("grip below the force bounds", _set("initial_grasp.grip_force_n", 0.1), "initial_grasp.grip_force_n", "[0.3, 8] N"),
    ("grip beyond the flexure", _set("initial_grasp.grip_force_n", 5.0), "initial_grasp.grip_force_n", "by up to 8.33 mm (for a contact on its sensing cap), beyond hand.fingers[0].flexure.max_translation_m = 6 mm: this flexure holds at most 3.6 N"),
    ("grip beyond a soft flexure", _set("hand.fingers.0.flexure.max_translation_m", 0.002), "initial_grasp.grip_force_n", "hand.fingers[0].flexure.max_translation_m = 2 mm: this flexure holds at most 1.2 N"),
    ("step longer than a tick", _set("plant.sim.timestep_s", 0.5), "plant.sim.timestep_s", "0.5 s is longer than the control period 1/loop.rate_hz = 2 ms"),
    ("tick not a whole number of steps", _set("plant.sim.timestep_s", 0.0015), "plant.sim.timestep_s", "2 ms is not a whole number of 1.5 ms steps"),
    ("step beyond the flexure's stable step", _UNSTABLE_STEP, "plant.sim.timestep_s", "0.002 s is beyond the largest stable step of the flexure of finger 'f0' under implicitfast, 1.4 ms"),
    ("contact softer than asked", _set("plant.sim.contact_solref_s", 0.0015), "plant.sim.contact_solref_s", "0.0015 s is shorter than two time steps (2 × plant.sim.timestep_s = 0.002 s)"),
]  # fmt: skip


@pytest.mark.parametrize("mutate, key_path, expect", [b[1:] for b in BROKEN], ids=[b[0] for b in BROKEN])
def test_broken_task_is_rejected_at_its_key(tmp_path, capsys, mutate, key_path, expect):
    data = copy.deepcopy(_base())
    mutate(data)
    text = yaml.safe_dump(data, sort_keys=False)
    path = tmp_path / "broken.yaml"
    path.write_text(text)
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    m = re.search(rf"{re.escape(str(path))}:(\d+): {re.escape(key_path)}(?![\w.\[])[^\n]*", err)
    assert m, f"no '{path}:<line>: {key_path}' in:\n{err}"
    assert expect in m.group(0), err
    # The line points at the key (or, for a key that is missing, at its section).
    line = text.splitlines()[int(m.group(1)) - 1]
    last = [k for k in re.split(r"[.\[\]]", key_path) if k and not k.isdigit()][-1]
    if "Field required" not in expect:
        assert last in line or line.lstrip().startswith("-"), (line, key_path)


@pytest.mark.parametrize(
    "text, line, expect",
    [
        ("name: a\nname: b\n", 2, "name: duplicate key"),
        ("name: a\n  hand: [\n", 2, "malformed YAML"),
        ("- just\n- a list\n", 1, "expected a mapping"),
    ],
    ids=["duplicate key", "malformed", "not a mapping"],
)
def test_unparseable_files_name_the_line(tmp_path, capsys, text, line, expect):
    path = tmp_path / "t.yaml"
    path.write_text(text)
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"{path}:{line}:" in err and expect in err and "Traceback" not in err


def test_unparseable_hand_model(tmp_path, capsys):
    data = _base()
    (tmp_path / "hand.xml").write_text("not a model\n")
    data["hand"]["model_file"] = "hand.xml"
    path = tmp_path / "t.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "hand.model_file: cannot load the hand model" in err and "Traceback" not in err


def test_missing_task_file(tmp_path, capsys):
    assert main(["validate", str(tmp_path / "nope.yaml")]) == 2
    assert "cannot read the task file" in capsys.readouterr().err


def test_initial_grasp_given_as_joint_angles(tmp_path, capsys):
    q = check_initial_grasp(load_task(BASE))  # the angles that reach the contact targets
    data = _base()
    path = tmp_path / "angles.yaml"

    def validate(angles):
        data["initial_grasp"] = {"joint_angles_rad": [float(a) for a in angles], "grip_force_n": 1.5}
        path.write_text(yaml.safe_dump(data, sort_keys=False))
        return main(["validate", str(path)]), capsys.readouterr().err

    assert validate(q) == (0, "")
    # Fingers straightened away from the object do not touch it.
    rc, err = validate([0.0] * len(q))
    assert rc == 2 and "does not touch the object" in err and "initial_grasp.joint_angles_rad" in err
    # An angle beyond its joint limit is named by its index.
    beyond = list(q)
    beyond[2] = 9.0
    rc, err = validate(beyond)
    assert rc == 2 and "initial_grasp.joint_angles_rad[2]" in err and "outside its limits" in err


def test_impossible_grip_and_step_are_reported_together(tmp_path, capsys):
    """The issue's two cases in one file: a 500 N grip on 600 N/m flexures and a 0.5 s step under a 500 Hz
    loop; validation (without the hand model, even) names both, and every shipped limit is in the text."""
    data = _base()
    data["initial_grasp"]["grip_force_n"] = 500.0
    data["plant"]["sim"]["timestep_s"] = 0.5
    path = tmp_path / "impossible.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    assert main(["validate", "--schema-only", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count(f"{path}:") == 5, err
    for expect in (
        "initial_grasp.grip_force_n: 500 N is outside the controller's normal-force bounds",
        "initial_grasp.grip_force_n: a 500 N grip deflects the flexure of finger 'f0' by up to 833 mm",
        "plant.sim.timestep_s: 0.5 s is longer than the control period",
        "plant.sim.timestep_s: 0.5 s is beyond the largest stable step of the flexure of finger 'f0' under implicitfast, 20.9 ms",
        "plant.sim.contact_solref_s: 0.002 s is shorter than two time steps",
    ):
        assert expect in err, err


def test_a_hardware_plant_skips_the_sim_step_against_the_loop(tmp_path, capsys):
    """The sim section's step need not divide a hardware loop's period (the hand keeps its own time), but
    it must stay stable: ``qproll emulate`` runs the simulated hand from it."""
    data = _base()
    data["plant"]["kind"] = "hardware"
    data["plant"]["sim"].update(timestep_s=0.0015, contact_solref_s=0.003)
    path = tmp_path / "hw.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    assert main(["validate", "--schema-only", str(path)]) == 0, capsys.readouterr().err
    data["plant"]["sim"].update(timestep_s=0.03, contact_solref_s=0.06)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    assert main(["validate", "--schema-only", str(path)]) == 2
    assert "plant.sim.timestep_s: 0.03 s is beyond the largest stable step" in capsys.readouterr().err
