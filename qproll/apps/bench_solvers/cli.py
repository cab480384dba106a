"""``qproll bench solvers [SET...] [--solvers ...] [--modes ...] [--settings ...] [--out DIR]``.

:func:`main` takes the argument list (without the program name) and returns an exit code; the qproll CLI
forwards its ``bench solvers`` arguments to it.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from qproll.apps.bench_solvers.backends import MODES, available
from qproll.apps.bench_solvers.qpset import QPSet, load_set
from qproll.apps.bench_solvers.report import environment, read_csv, write_csv, write_report
from qproll.apps.bench_solvers.runner import run_benchmark
from qproll.apps.bench_solvers.settings import LEVELS, Level
from qproll.apps.bench_solvers.stats import summarise

__all__ = ["DEFAULT_SETS_DIR", "default_sets", "main", "parse_levels", "resolve_solvers"]

DEFAULT_SETS_DIR = Path(__file__).resolve().parents[3] / "problems" / "qpsets"
DEFAULT_TASK = "cylinder_spin"


def default_sets() -> list[Path]:
    """The shipped sets (problems/qpsets/*.npz), default task first."""
    files = sorted(DEFAULT_SETS_DIR.glob("*.npz"))
    return sorted(files, key=lambda p: (not p.stem.startswith(DEFAULT_TASK), p.stem))


def parse_levels(text: str | None) -> list[Level]:
    """``low,mid,high`` or tolerances (``1e-4``) → levels; None → all named levels."""
    if not text:
        return list(LEVELS.values())
    out = []
    for item in text.split(","):
        item = item.strip()
        if item in LEVELS:
            out.append(LEVELS[item])
        else:
            out.append(Level(f"eps{item}", float(item)))
    return out


def resolve_solvers(text: str | None) -> list[str]:
    """Comma-separated labels (``daqp``, ``qpsolvers:osqp``, ``casadi:qrqp``, ``qpsolvers:*``,
    ``casadi:*``, ``all``) → the labels available here, in the order given."""
    avail = available()
    if not text or text == "all":
        return avail
    out: list[str] = []
    for item in text.split(","):
        item = item.strip()
        if item.endswith(":*"):
            out += [a for a in avail if a.startswith(item[:-1])]
        elif item in avail:
            out.append(item)
        else:
            raise SystemExit(
                f"qproll bench solvers: solver path {item!r} is not available here; available: {', '.join(avail)}"
            )
    return list(dict.fromkeys(out))


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="qproll bench solvers", description="Benchmark QP solvers on recorded QP sets."
    )
    p.add_argument(
        "sets", nargs="*", metavar="SET", help="QP sets (.npz or directory); default: problems/qpsets/*.npz"
    )
    p.add_argument("--solvers", metavar="A,B,...", help="solver paths (default: all available)")
    p.add_argument("--modes", metavar="cold,warm,fixed", default=",".join(MODES))
    p.add_argument("--settings", metavar="low,mid,high", help="accuracy levels by name or tolerance")
    p.add_argument("--out", metavar="DIR", default="bench_results/solvers")
    p.add_argument(
        "--repeats", type=int, default=3, metavar="N", help="runs of each sequence (median per tick)"
    )
    p.add_argument("--ticks", type=int, metavar="N", help="use only the first N ticks of each set")
    p.add_argument(
        "--headline", metavar="SET", help="set named in the headline (default: the default task's)"
    )
    p.add_argument(
        "--synthetic", action="store_true", help="benchmark the synthetic sets instead of recordings"
    )
    p.add_argument(
        "--profile", metavar="TASK.yaml", help="also time one controller tick by phase on this task"
    )
    p.add_argument(
        "--from-results", metavar="CSV", help="write the report from an earlier results.csv (no solving)"
    )
    p.add_argument("--quiet", action="store_true")
    return p


def _load(args: argparse.Namespace) -> list[QPSet]:
    if args.synthetic:
        from qproll.apps.bench_solvers.synthetic import synthetic_sequence

        n = args.ticks or 200
        sets = [
            synthetic_sequence(n, 3, seed=1, infeasible_ticks=(n // 2,), name="synthetic_3f"),
            synthetic_sequence(n, 4, seed=1, infeasible_ticks=(n // 2,), name="synthetic_4f"),
        ]
    else:
        paths = [Path(s) for s in args.sets] or default_sets()
        if not paths:
            raise SystemExit(
                f"qproll bench solvers: no sets given and none in {DEFAULT_SETS_DIR}; try --synthetic"
            )
        sets = [load_set(p) for p in paths]
    if args.ticks:
        sets = [s.subset(slice(0, args.ticks)) for s in sets]
    return sets


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and write results.csv, report.md and the plot to ``--out``; returns 0."""
    args = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    sets = _load(args)
    labels = resolve_solvers(args.solvers)
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    bad = [m for m in modes if m not in MODES]
    if bad:
        raise SystemExit(f"qproll bench solvers: unknown mode(s) {bad}; modes are {', '.join(MODES)}")
    levels = parse_levels(args.settings)
    notes: list[str] = []

    def log(msg: str) -> None:
        if ("raised" in msg or "not available" in msg) and msg.strip() not in notes:
            notes.append(msg.strip())
        if not args.quiet:
            print(msg, flush=True)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = None
    if args.from_results:
        rows = read_csv(Path(args.from_results))
        env_path = Path(args.from_results).with_name("environment.json")
        env = json.loads(env_path.read_text()) if env_path.exists() else None
        names = {r.set for r in rows}
        sets = [s for s in sets if s.name in names]
        labels = list(dict.fromkeys(r.solver if r.api == "direct" else f"{r.api}:{r.solver}" for r in rows))
        levels = list({r.setting: Level(r.setting, r.eps) for r in rows}.values())
    else:
        env = environment()  # at the start: the load average the timings saw
        rows = run_benchmark(sets, labels, modes, levels, repeats=args.repeats, log=log)
        write_csv(rows, out / "results.csv")
        (out / "environment.json").write_text(json.dumps(env, indent=1))
    summaries = summarise(rows)
    pooled = summarise(rows, key_set=False)
    headline_set = args.headline or next(
        (s.name for s in sets if s.name.startswith(DEFAULT_TASK)), sets[0].name
    )
    extra, baseline = [], None
    if args.profile:
        from qproll.apps.bench_solvers.profile import profile_markdown

        section, baseline = profile_markdown(args.profile)
        extra.append(section)
    path = write_report(
        out,
        rows,
        summaries,
        pooled,
        sets,
        labels,
        levels,
        args.repeats,
        headline_set,
        notes,
        extra,
        baseline,
        env,
    )
    if not args.quiet:
        print(f"wrote {out / 'results.csv'} and {path}")
    return 0
