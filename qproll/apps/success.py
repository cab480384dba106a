"""Success criteria of a run (the task's ``success`` section) applied to its summary figures.

A run succeeds when all of these hold:

* it ran to the end (``end_reason == "completed"``: no lost grasp, safe stop, interruption or error);
* the grasp was maintained (``grasp_maintained``: every finger in contact at every tick, normal force never
  below ``success.min_normal_force_n``, slip never beyond ``success.max_slip_m``);
* tracking: ``tracking_rms_rad ≤ max_tracking_rms_rad``, ``tracking_rms_m ≤ max_tracking_rms_m``,
  ``final_error_rad ≤ max_final_error_rad``, ``final_error_m ≤ max_final_error_m``.

A figure that could not be measured (``None``) fails its criterion: a success is never assumed.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from qproll.task.schema import SuccessConfig

# (summary key, criterion attribute, unit)
_BOUNDS = (
    ("tracking_rms_rad", "max_tracking_rms_rad", "rad"),
    ("tracking_rms_m", "max_tracking_rms_m", "m"),
    ("final_error_rad", "max_final_error_rad", "rad"),
    ("final_error_m", "max_final_error_m", "m"),
)


def evaluate(summary: Mapping[str, Any], criteria: SuccessConfig) -> tuple[bool, list[str]]:
    """``(success, failures)``: each failure is one sentence naming the figure and its bound."""
    failures: list[str] = []
    if summary["end_reason"] != "completed":
        failures.append(f"the run ended early ({summary['end_reason']}): {summary['message']}".rstrip(": "))
    if not summary["grasp_maintained"]:
        failures.append(
            "grasp not maintained: "
            f"min normal force {summary['min_normal_force_n']} N (≥ {criteria.min_normal_force_n}), "
            f"max slip {summary['max_slip_m']} m (≤ {criteria.max_slip_m}), "
            f"first contact loss at {summary['first_contact_loss_s']} s"
        )
    for key, bound_name, unit in _BOUNDS:
        value, bound = summary[key], getattr(criteria, bound_name)
        if value is None:
            failures.append(f"{key} could not be measured")
        elif value > bound:
            failures.append(f"{key} = {value:.4g} {unit} exceeds {bound_name} = {bound:g} {unit}")
    return not failures, failures
