"""Regenerate the shipped QP sets (problems/qpsets/*.npz) from closed-loop runs of the shipped tasks.

    python -m qproll.apps.bench_solvers.record [--out problems/qpsets] [--only NAME ...] [--keep DIR]

Each set is one task (optionally with settings changed, see :data:`SETS`) run as ``qproll run TASK
--record-qp FILE`` runs it (:func:`qproll.apps.run.run_task`) on the simulated plant — the controller's
own recording hook — then cut to a window of consecutive ticks (warm starts need a sequence) and stored
compactly (float32 values, union sparsity pattern). The window is the one with the most "interesting" ticks: active rows or bounds in the
reference solution, active-set changes, relaxed ticks; among equals, the earliest. The variants make
the limits bite: the nominal tasks keep every row inactive almost all the time.

A re-run reproduces the shipped sets to float32 rounding (not bit for bit); a solver time limit hit on a
loaded machine could change a tick. Each set records the task, settings and window that made it.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from qproll.apps.bench_solvers.qpset import QPSet, load_set, save_set
from qproll.apps.bench_solvers.reference import RefStatus, solve_reference
from qproll.apps.build import build_run, make_sim_plant
from qproll.apps.revision import git_revision
from qproll.apps.run import run_task
from qproll.task.overrides import load_task_with_overrides
from qproll.task.schema import TaskConfig

__all__ = ["SETS", "SetSpec", "main", "pick_window", "record_set", "spec_task"]

PROBLEMS = Path(__file__).resolve().parents[3] / "problems"


@dataclass(frozen=True)
class SetSpec:
    """One shipped set: task file, settings changed (override paths, :mod:`qproll.task.overrides`), run
    length, window length [ticks]."""

    name: str
    task: str
    duration_s: float
    ticks: int
    overrides: dict[str, Any] = field(default_factory=dict)
    why: str = ""
    form: str = "condensed"  # "full": the full formulation (:func:`record_full_form`)


SETS: tuple[SetSpec, ...] = (
    SetSpec("cylinder_spin", "cylinder_spin.yaml", 3.0, 150, why="the default task, nominal"),
    SetSpec(
        "cylinder_spin_limits",
        "cylinder_spin.yaml",
        3.0,
        200,
        {"hand.joint_limits.max_acceleration_rad_s2": 5.0, "controller.normal_force.min_n": 1.37},
        "the default task with a joint-acceleration limit and a normal-force floor that bite "
        "(active bounds and rows, relaxed ticks)",
    ),
    SetSpec("screw", "screw.yaml", 2.0, 120, why="screw joint, axial push goal"),
    SetSpec("sphere_reorient", "sphere_reorient.yaml", 3.0, 120, why="free sphere, 3-D reorientation"),
    SetSpec("free_cylinder_4f", "free_cylinder_4f.yaml", 3.0, 80, why="4-finger grasp of a free cylinder"),
    SetSpec(
        "cylinder_spin_full",
        "cylinder_spin.yaml",
        1.0,
        60,
        why="the default task in the full formulation (rate equations as equality rows)",
        form="full",
    ),
)


def spec_task(spec: SetSpec) -> TaskConfig:
    """The task of a set: the shipped task file with the set's overrides and run length."""
    overrides = {**spec.overrides, "loop.duration_s": spec.duration_s}
    return load_task_with_overrides(PROBLEMS / spec.task, overrides, f"QP set {spec.name}")


def _interest(qps: QPSet) -> np.ndarray:
    """Per tick: 1 for an active row/bound in the reference, +1 for an active-set change, +2 for a
    relaxed or infeasible tick."""
    score = np.zeros(len(qps))
    prev: tuple | None = None
    for k in range(len(qps)):
        ref = solve_reference(qps.tick(k))
        if ref.status is not RefStatus.OPTIMAL:
            score[k] += 2.0
            prev = None
            continue
        act = (tuple(np.flatnonzero(np.abs(ref.z) > 1e-9)), tuple(np.flatnonzero(np.abs(ref.z_box) > 1e-9)))
        score[k] += 1.0 if (act[0] or act[1]) else 0.0
        score[k] += 1.0 if prev is not None and act != prev else 0.0
        prev = act
    for flag in ("relaxed", "infeasible", "safe_hold", "solver_error"):
        if flag in qps.flags:
            score += 2.0 * qps.flags[flag]
    return score


def pick_window(score: np.ndarray, length: int, skip: int) -> int:
    """Start of the window of ``length`` ticks (after the first ``skip``) with the largest total score;
    the earliest among equals; ``skip`` if nothing scores (then the motion's start is kept)."""
    if len(score) <= skip + length:
        return max(0, len(score) - length)
    c = np.concatenate([[0.0], np.cumsum(score[skip:])])
    totals = c[length:] - c[:-length]
    return skip + int(np.argmax(totals)) if totals.max() > 0 else skip


def record_set(spec: SetSpec, out_dir: Path, keep: Path | None = None, settle_ticks: int = 25) -> Path:
    """Run the task of ``spec`` with the recording hook, cut the window, write ``out_dir/<name>.npz``."""
    if spec.form == "full":
        full, run = record_full_form(spec), {}
    else:
        with tempfile.TemporaryDirectory() as tmp:
            rec = (keep / f"{spec.name}_full.npz") if keep else Path(tmp) / "rec.npz"
            summary, _ = run_task(spec_task(spec), Path(tmp) / "run", record_qp=rec, plots=False)
            if not rec.exists():
                raise RuntimeError(f"{spec.name}: the run ({summary['end_reason']}) recorded no QPs")
            full = load_set(rec, name=spec.name)
        run = {"run_end_reason": summary["end_reason"], "run_success": summary["success"]}
    start = pick_window(_interest(full), spec.ticks, settle_ticks)
    return _save_window(spec, full, start, run, out_dir)


def _save_window(spec: SetSpec, full: QPSet, start: int, run: dict[str, Any], out_dir: Path) -> Path:
    """Write the window of ``full`` from tick ``start`` with the set's provenance (``run``: how the
    recording run ended, when it was a whole run)."""
    qps = full.subset(slice(start, start + spec.ticks), name=spec.name)
    qps.meta.update(
        {
            "task": spec.task,
            "overrides": spec.overrides,
            "duration_s": spec.duration_s,
            "window_start_tick": start,
            "recorded_ticks": len(full),
            **run,
            "description": spec.why,
            "form": spec.form,
            "regenerate": f"python -m qproll.apps.bench_solvers.record --only {spec.name}",
            "qproll_revision": git_revision(),
        }
    )
    return save_set(qps, out_dir / f"{spec.name}.npz", dtype=np.float32)


def record_full_form(spec: SetSpec) -> QPSet:
    """The *full* formulation (θ̇, V_f, ζ, Ḟ, λ̇ with the rate equations E1–E6 as equality rows) of the
    task's ticks: the QP controller run closed loop with ``formulation="full"``, recording what its full-form
    backend is handed. The controller itself records only the condensed QP; this form is the one it
    falls back to near singular grasps, and the size the stack notes' solver table was measured on."""
    from qproll.apps.bench_solvers.qpset import QPSetRecorder, names_from_blocks
    from qproll.control.controller import QPController

    task = spec_task(spec)
    full_form = partial(QPController, formulation="full")
    with build_run(task, plant_factory=make_sim_plant, controller_factory=full_form) as parts:
        plant, ctl = parts.plant, parts.controller
        obs, _ = parts.start()
        full = ctl.problem.full_qp
        rec = QPSetRecorder(
            Path(spec.name),  # never written: the caller cuts and saves the window
            names_from_blocks(full.layout.variables),
            eq_names=names_from_blocks(full.layout.eq_rows),
            ineq_names=tuple(ctl.problem.row_names),
            meta={"source": "qproll.control.controller full-form backend (formulation='full')"},
        )
        last_x: list[np.ndarray | None] = [None]
        t_now = [0.0]

        def recording(solve):
            def wrapped(qp):
                res = solve(qp)
                if qp is full:
                    rec.append(qp, last_x[0], t_now[0], infeasible=res.status.value == "infeasible")
                    last_x[0] = res.x.copy() if res.status.value == "optimal" else None
                return res

            return wrapped

        dt = 1.0 / task.loop.rate_hz
        n_ticks = round(spec.duration_s / dt)
        for k in range(n_ticks):
            t_now[0] = obs.t
            plant.write(ctl.step(obs))
            if k == 0:
                backend = getattr(ctl, "_full_backend", None)
                if backend is None:
                    raise RuntimeError("the controller has no full-form backend to record")
                backend.solve = recording(backend.solve)
            plant.step(dt)
            obs = plant.read()
    return rec.to_set(spec.name)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m qproll.apps.bench_solvers.record", description=__doc__.split("\n")[0]
    )
    p.add_argument("--out", default=str(PROBLEMS / "qpsets"), metavar="DIR")
    p.add_argument(
        "--only",
        nargs="*",
        metavar="NAME",
        help=f"sets to make (default all: {', '.join(s.name for s in SETS)})",
    )
    p.add_argument("--keep", metavar="DIR", help="also keep the full recordings here")
    args = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    out = Path(args.out)
    keep = Path(args.keep) if args.keep else None
    if keep:
        keep.mkdir(parents=True, exist_ok=True)
    specs = [s for s in SETS if not args.only or s.name in args.only]
    for spec in specs:
        path = record_set(spec, out, keep)
        qps = load_set(path)
        print(
            f"{path}: {len(qps)} ticks from tick {qps.meta['window_start_tick']} of {qps.meta['recorded_ticks']}, "
            f"n={qps.n}, m_in={qps.n_in}, {path.stat().st_size / 1e3:.0f} kB",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
