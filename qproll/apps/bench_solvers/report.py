"""Write results.csv (raw rows), report.md (environment, settings, tables, headline) and the plot."""

from __future__ import annotations

import csv
import datetime as _dt
import importlib.metadata as _md
import json
import os
import platform
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from qproll.apps.bench_solvers.qpset import QPSet
from qproll.apps.bench_solvers.runner import COLUMNS, TickResult
from qproll.apps.bench_solvers.settings import Level, casadi_options, qpsolvers_settings, solver_settings
from qproll.apps.bench_solvers.stats import SHIFT_US, TIME_LIMIT_US, Summary
from qproll.apps.revision import git_revision

__all__ = ["SUCCESS_FOR_HEADLINE", "environment", "headline", "read_csv", "write_csv", "write_report"]

SUCCESS_FOR_HEADLINE = 0.99  # a path must succeed on this share of ticks to be called "fastest"
_PACKAGES = (
    "numpy",
    "scipy",
    "qpsolvers",
    "daqp",
    "proxsuite",
    "osqp",
    "piqp",
    "clarabel",
    "quadprog",
    "casadi",
)


def write_csv(rows: Sequence[TickResult], path: Path) -> None:
    """One row per tick × solver path × mode × level, columns :data:`~qproll.apps.bench_solvers.runner.COLUMNS`."""
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([_cell(getattr(r, c)) for c in COLUMNS])


def read_csv(path: Path) -> list[TickResult]:
    """The rows of a results.csv written by :func:`write_csv`."""
    types = {name: str(f.type) for name, f in TickResult.__dataclass_fields__.items()}
    conv: dict[str, Any] = {
        "int": int,
        "float": lambda v: float(v) if v != "" else np.nan,
        "bool": lambda v: v == "True",
        "str": str,
    }
    with path.open() as f:
        return [TickResult(**{k: conv[types[k]](v) for k, v in row.items()}) for row in csv.DictReader(f)]


def _cell(v: Any) -> Any:
    if isinstance(v, float):
        return "" if np.isnan(v) else repr(v)  # full precision: a report rebuilt from the CSV is the same
    return v


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def environment() -> dict[str, str]:
    """CPU, OS, Python, package versions, thread setting and time — the report's header."""
    env = {
        "date (UTC)": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M"),
        "CPU": f"{_cpu()} ({os.cpu_count()} logical cores)",
        "OS": f"{platform.system()} {platform.release()}",
        "Python": platform.python_version(),
        "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "(unset)"),
        "load average (1/5/15 min)": "/".join(f"{v:.1f}" for v in os.getloadavg()),
        "qproll revision": git_revision(),
    }
    for p in _PACKAGES:
        try:
            env[p] = _md.version({"proxsuite": "proxsuite"}.get(p, p))
        except _md.PackageNotFoundError:
            env[p] = "not installed"
    return env


def headline(summaries: Sequence[Summary], set_name: str) -> list[dict[str, Any]]:
    """Per level and mode: the fastest path (by shifted geometric mean) among those with success rate ≥
    :data:`SUCCESS_FOR_HEADLINE` on ``set_name``, the fastest path of another solver in that mode, and
    the ratio between them."""
    out = []
    levels = sorted({s.setting for s in summaries if s.set == set_name}, key=lambda n: -_eps_of(summaries, n))
    modes = [m for m in ("cold", "warm", "fixed") if any(s.mode == m for s in summaries)]
    for lv in levels:
        for mode in modes:
            ok = sorted(
                (
                    s
                    for s in summaries
                    if s.set == set_name
                    and s.setting == lv
                    and s.mode == mode
                    and s.success_rate >= SUCCESS_FOR_HEADLINE
                ),
                key=lambda s: s.sgm_us,
            )
            best = ok[0] if ok else None
            other = next((s for s in ok[1:] if best and s.solver != best.solver), None)
            out.append(
                {
                    "setting": lv,
                    "eps": _eps_of(summaries, lv),
                    "mode": mode,
                    "best": best,
                    "runner_up": other,
                    "ratio": other.sgm_us / best.sgm_us if (best and other) else np.nan,
                }
            )
    return out


def _eps_of(summaries: Sequence[Summary], setting: str) -> float:
    return next(s.eps for s in summaries if s.setting == setting)


def _fmt_err(v: float) -> str:
    return "–" if not np.isfinite(v) else f"{v:.1e}"


def _table(summaries: Sequence[Summary]) -> list[str]:
    lines = [
        "| solver path | mode | success | flag right | median µs | p95 µs | p99 µs | sgm µs | sgm ×best | θ̇ err median | θ̇ err max |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for s in sorted(summaries, key=lambda s: s.sgm_us):
        lines.append(
            f"| {s.label} | {s.mode} | {100 * s.success_rate:.1f}% | {100 * s.flag_correct_rate:.1f}% | "
            f"{s.median_us:.1f} | {s.p95_us:.1f} | {s.p99_us:.1f} | {s.sgm_us:.1f} | {s.sgm_normalised:.2f} | "
            f"{_fmt_err(s.joint_rate_err_median)} | {_fmt_err(s.joint_rate_err_max)} |"
        )
    return lines


def _plot(summaries: Sequence[Summary], set_name: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [s for s in summaries if s.set == set_name]
    levels = sorted({s.setting for s in rows}, key=lambda n: -_eps_of(rows, n))
    labels = sorted({s.label for s in rows})
    colours = {lab: plt.cm.tab20(i % 20) for i, lab in enumerate(labels)}
    markers = {"cold": "o", "warm": "s", "fixed": "^"}
    fig, axes = plt.subplots(1, len(levels), figsize=(5.2 * len(levels), 4.6), squeeze=False, sharey=True)
    for ax, lv in zip(axes[0], levels, strict=True):
        for s in rows:
            if s.setting != lv:
                continue
            err = s.joint_rate_err_p99 if np.isfinite(s.joint_rate_err_p99) else np.nan
            ax.scatter(
                s.median_us,
                max(err, 1e-15),
                color=colours[s.label],
                marker=markers.get(s.mode, "x"),
                edgecolors="k" if s.success_rate >= SUCCESS_FOR_HEADLINE else "none",
                s=46,
                label=f"{s.label} {s.mode}",
            )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(f"{lv} (ε = {_eps_of(rows, lv):g})")
        ax.set_xlabel("median runtime [µs]")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("p99 joint-rate error vs reference [rad/s]")
    handles, names = axes[0][-1].get_legend_handles_labels()
    fig.legend(handles, names, loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=7, frameon=False)
    fig.suptitle(f"{set_name}: runtime vs accuracy (black edge: success ≥ {100 * SUCCESS_FOR_HEADLINE:.0f}%)")
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def _settings_section(labels: Sequence[str], levels: Sequence[Level]) -> list[str]:
    lines = ["## Settings", "", "| level | ε (primal, dual, gap) |", "|---|---|"]
    lines += [f"| {lv.name} | {lv.eps:g} |" for lv in levels]
    lines += [
        "",
        "Solver settings per level (the solver's own names; casadi plugins by their option dicts):",
        "",
    ]
    for label in labels:
        api, _, name = label.rpartition(":")
        per = []
        for lv in levels:
            try:
                if api == "casadi":
                    s = casadi_options(name, lv.eps)
                elif api == "qpsolvers":
                    s = qpsolvers_settings(name, lv.eps)
                else:
                    s = solver_settings(name, lv.eps)
            except ValueError:
                s = {}
            per.append(f"{lv.name}: `{json.dumps(s, sort_keys=True)}`")
        lines.append(f"- **{label}** — " + "; ".join(per))
    return lines


def write_report(
    out_dir: Path,
    rows: Sequence[TickResult],
    summaries: Sequence[Summary],
    pooled: Sequence[Summary],
    sets: Sequence[QPSet],
    labels: Sequence[str],
    levels: Sequence[Level],
    repeats: int,
    headline_set: str,
    notes: Sequence[str] = (),
    extra_sections: Sequence[str] = (),
    baseline: dict[str, Any] | None = None,
    env: dict[str, str] | None = None,
) -> Path:
    """report.md and runtime_vs_accuracy.png in ``out_dir``; returns the report's path. ``env`` is the
    environment of the run (default: this process's, now)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    env = env or environment()
    lines = ["# QP solver benchmark on qproll's own per-tick QPs", ""]
    lines += ["| | |", "|---|---|"] + [f"| {k} | {v} |" for k, v in env.items()]
    lines += [
        f"| repeats per sequence | {repeats} (runtime of a tick = median over repeats) |",
        f"| shifted geometric mean | shift {SHIFT_US:g} µs, failures counted as {TIME_LIMIT_US:g} µs |",
        "",
        "Method: docs/solver-benchmark.md. Success = the solver's flag and primal residual, dual residual",
        "and duality gap (computed from the data) all ≤ ε. Raw rows: results.csv.",
        "",
    ]
    lines += [
        "## Problem sets",
        "",
        "| set | ticks judged | n | m_eq | m_in | infeasible | uncertified ref | what |",
        "|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    for qps in sets:
        sub = [r for r in rows if r.set == qps.name]
        ticks = {r.tick for r in sub}
        inf = len({r.tick for r in sub if r.ref_status == "infeasible" and r.mode != "fixed"})
        unc = len({r.tick for r in sub if r.ref_status == "uncertified" and r.mode != "fixed"})
        lines.append(
            f"| {qps.name} | {len(ticks)} | {qps.n} | {qps.n_eq} | {qps.n_in} | {inf} | {unc} | {qps.meta.get('description', qps.meta.get('source', ''))} |"
        )
    lines += [""]
    lines += [f"## Headline: {headline_set}", ""]
    hl = headline(summaries, headline_set)
    lines += [
        "| level | mode | fastest path | success | median / p99 µs | sgm µs | θ̇ err max | fastest other solver | its sgm µs | ratio |",
        "|---|---|---|---:|---|---:|---:|---|---:|---:|",
    ]
    for h in hl:
        b, o = h["best"], h["runner_up"]
        head = f"| {h['setting']} (ε={h['eps']:g}) | {h['mode']} "
        if b is None:
            lines.append(
                head + f"| no path reached {100 * SUCCESS_FOR_HEADLINE:.0f}% success | | | | | | | |"
            )
            continue
        row = (
            head + f"| **{b.label}** | {100 * b.success_rate:.1f}% | {b.median_us:.1f} / {b.p99_us:.1f} | "
            f"{b.sgm_us:.1f} | {_fmt_err(b.joint_rate_err_max)} | "
        )
        row += f"{o.label} | {o.sgm_us:.1f} | {h['ratio']:.2f}× |" if o else "– | – | – |"
        lines.append(row)
    if baseline:
        lines += [
            "",
            f'Per control tick in closed loop ({baseline.get("task", headline_set)}, section "Tick profile"): the QP '
            f"controller's step takes {baseline['qp_step_us']:.0f} µs median ({baseline['qp_step_p99_us']:.0f} µs p99), "
            f"of which {baseline['qp_solver_us']:.0f} µs are the solver ({baseline['solver']}: update + solve); the "
            f"Ω-inversion baseline's step takes {baseline['baseline_step_us']:.0f} µs median "
            f"({baseline['baseline_step_p99_us']:.0f} µs p99), of which {baseline['baseline_inversion_us']:.0f} µs "
            "are the inversion.",
        ]
    lines += ["", "![runtime vs accuracy](runtime_vs_accuracy.png)", ""]
    for section in extra_sections:
        lines += [section, ""]
    if notes:
        lines += ["## Notes from the run", ""] + [f"- {n}" for n in notes] + [""]
    levels_sorted = sorted(levels, key=lambda lv: -lv.eps)
    for qps in sets:
        lines += [f"## {qps.name}", ""]
        for lv in levels_sorted:
            sub = [s for s in summaries if s.set == qps.name and s.setting == lv.name]
            if sub:
                lines += [f"### {lv.name} (ε = {lv.eps:g})", "", *_table(sub), ""]
    if len(sets) > 1:
        lines += ["## All sets pooled", ""]
        for lv in levels_sorted:
            sub = [s for s in pooled if s.setting == lv.name]
            if sub:
                lines += [f"### {lv.name} (ε = {lv.eps:g})", "", *_table(sub), ""]
    lines += [*_settings_section(labels, levels), ""]
    _plot(summaries, headline_set, out_dir / "runtime_vs_accuracy.png")
    path = out_dir / "report.md"
    path.write_text("\n".join(lines))
    return path
