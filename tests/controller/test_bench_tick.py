"""bench_tick runs end to end on a short recording and reports what the CLI prints and writes."""

from __future__ import annotations

import json

from qproll.apps.bench_tick import bench_tick, format_table


def test_bench_tick_reports_each_solver_and_the_baseline(cylinder_start, tmp_path):
    task, _, _ = cylinder_start
    out = tmp_path / "tick.json"
    r = bench_tick(task, solvers=["daqp", "qpsolvers:quadprog"], ticks=20, json_path=out)
    assert set(k for k in r if not k.startswith("_")) == {
        "qp:daqp",
        "qp:qpsolvers:quadprog",
        "feedforward:none",
    }
    for key in ("qp:daqp", "feedforward:none"):
        v = r[key]
        assert v["ticks"] == 20 and 0 < v["median_us"] <= v["p99_us"] <= v["max_us"]
        assert 0 < v["cpu_median_us"] and v["statuses"] == {"optimal": 20}
    assert json.loads(out.read_text())["qp:daqp"]["ticks"] == 20
    assert "qp:daqp" in format_table(r)
