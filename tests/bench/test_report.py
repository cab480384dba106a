"""The command writes results.csv with the documented columns, report.md with its sections, and the plot;
the aggregates are right on hand-made rows."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from qproll.apps.bench_solvers import main
from qproll.apps.bench_solvers.runner import COLUMNS, TickResult
from qproll.apps.bench_solvers.stats import TIME_LIMIT_US, shifted_geometric_mean, summarise

DOCUMENTED = (
    "set tick solver api mode setting eps ref_status found status primal_residual dual_residual duality_gap "
    "success flag_correct joint_rate_error iterations runtime_us runtime_min_us n_var n_eq n_in"
).split()


def test_shifted_geometric_mean():
    assert shifted_geometric_mean([50.0] * 7) == pytest.approx(50.0)
    # the shift damps the influence of tiny times: sgm(1, 100) with s = 10 is sqrt(11·110) − 10
    assert shifted_geometric_mean([1.0, 100.0]) == pytest.approx(np.sqrt(11 * 110) - 10)


def _row(**kw):
    base = dict(
        set="s",
        tick=1,
        solver="a",
        api="direct",
        mode="warm",
        setting="mid",
        eps=1e-6,
        ref_status="optimal",
        found=True,
        status="",
        primal_residual=0.0,
        dual_residual=0.0,
        duality_gap=0.0,
        success=True,
        flag_correct=True,
        joint_rate_error=1e-9,
        iterations=1,
        runtime_us=10.0,
        runtime_min_us=10.0,
        n_var=1,
        n_eq=0,
        n_in=0,
    )
    return TickResult(**(base | kw))


def test_summary_penalises_failures_and_normalises():
    rows = [_row(solver="a", runtime_us=20.0) for _ in range(4)]
    rows += [
        _row(solver="b", runtime_us=5.0, success=(i < 2), flag_correct=(i != 3), tick=i) for i in range(4)
    ]
    s = {x.solver: x for x in summarise(rows)}
    assert s["a"].sgm_normalised == pytest.approx(1.0)
    assert s["b"].success_rate == 0.5 and s["b"].flag_correct_rate == 0.75
    # two failures count as the time limit
    expected_b = shifted_geometric_mean([5.0, 5.0, TIME_LIMIT_US, TIME_LIMIT_US])
    assert s["b"].sgm_us == pytest.approx(expected_b)
    assert s["b"].median_us == 5.0  # runtimes themselves are not penalised


def test_command_writes_documented_outputs(tmp_path):
    out = tmp_path / "out"
    rc = main(
        [
            "--synthetic",
            "--ticks",
            "12",
            "--solvers",
            "daqp,qpsolvers:quadprog",
            "--modes",
            "cold,warm,fixed",
            "--settings",
            "mid,1e-9",
            "--repeats",
            "1",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert rc == 0
    assert tuple(DOCUMENTED) == COLUMNS
    with (out / "results.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == DOCUMENTED
    # 2 sets × 11 judged ticks × 2 levels × (daqp: 3 modes + quadprog via qpsolvers: 2 modes)
    assert len(rows) == 2 * 11 * 2 * 5
    assert {r["setting"] for r in rows} == {"mid", "eps1e-9"}
    report = (out / "report.md").read_text()
    for heading in (
        "| CPU |",
        "| daqp |",
        "## Problem sets",
        "## Headline: synthetic_3f",
        "## Settings",
        "runtime_vs_accuracy.png",
    ):
        assert heading in report
    assert (out / "runtime_vs_accuracy.png").stat().st_size > 10_000


def test_report_from_saved_results_matches(tmp_path):
    args = [
        "--synthetic",
        "--ticks",
        "8",
        "--solvers",
        "daqp",
        "--modes",
        "warm",
        "--settings",
        "mid",
        "--repeats",
        "1",
    ]
    assert main([*args, "--out", str(tmp_path / "a"), "--quiet"]) == 0
    csv_path = tmp_path / "a" / "results.csv"
    assert main([*args, "--out", str(tmp_path / "b"), "--from-results", str(csv_path), "--quiet"]) == 0

    def body(p):  # the tables, without the header's date
        return [line for line in (p / "report.md").read_text().splitlines() if not line.startswith("| date")]

    assert body(tmp_path / "a") == body(tmp_path / "b")
