"""A QP set: a recorded sequence of per-tick QPs, saved and loaded in an open format.

Every tick k holds one problem in the two-sided form the controller assembles (``qproll.control.qp.data``):

.. math::
    \\min_x \\tfrac12 x^T P_k x + q_k^T x \\quad\\text{s.t.}\\quad A_k x = b_k,\\;
    l_k ≤ C_k x ≤ u_k,\\; lb_k ≤ x ≤ ub_k

with ±inf meaning "no bound", the same dimensions at every tick, the previous tick's solution
``x_prev[k]`` (NaN where unknown) and the layout: variable names and which variables are the joint rates.
``to_problem(k)`` gives the same problem as a :class:`qpsolvers.Problem` with G = [C; −C] restricted to
the finite sides. The file formats (docs/solver-benchmark.md, "QP-set format"):

* **one npz** (``*.npz``, the compact form shipped in problems/qpsets): key ``format`` =
  ``"qproll.qpset/1"``; ``meta_json``; per matrix M ∈ {P, A, C} the union sparsity pattern
  ``M_shape``, ``M_rows``, ``M_cols`` and values ``M_vals`` of shape (N, nnz) — or (1, nnz) when M is
  the same at every tick; vectors q, b, l, u, lb, ub of shape (N, ·) or (1, ·); ``x_prev`` (N, n);
  ``t_s`` (N,); ``var_names``, ``eq_names``, ``ineq_names``; ``joint_rate_idx``; per-tick boolean
  ``flag_<name>`` arrays (e.g. ``flag_relaxed``).
* **a directory** of ``tick_00000.npz`` … readable by ``qpsolvers.Problem.load`` (keys P, q, G, h, A,
  b, lb, ub, plus ``x_prev``, ``t_s``, ``C``, ``l``, ``u``) and a ``meta.json`` with the layout and
  flags. A directory written by other tools with only the qpsolvers keys is read too; negated row pairs
  of G are then merged back into two-sided rows.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "FORMAT",
    "QPSet",
    "QPSetRecorder",
    "joint_rate_indices",
    "load_set",
    "names_from_blocks",
    "save_set",
]

FORMAT = "qproll.qpset/1"
_MATRICES = ("P", "A", "C")
_VECTORS = ("q", "b", "l", "u", "lb", "ub")
_JOINT_RATE_BLOCKS = ("theta_dot", "dtheta", "qdot", "dq", "joint_rates")


@dataclass
class QPSet:
    """A sequence of N QPs of equal dimensions (see the module docstring for the form).

    Arrays are stacked along the first axis: P (N, n, n), q (N, n), A (N, m_eq, n), b (N, m_eq),
    C (N, m_in, n), l, u (N, m_in), lb, ub (N, n), x_prev (N, n), t_s (N,) [s].
    """

    name: str
    P: np.ndarray
    q: np.ndarray
    A: np.ndarray
    b: np.ndarray
    C: np.ndarray
    l: np.ndarray
    u: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    x_prev: np.ndarray
    t_s: np.ndarray
    var_names: tuple[str, ...]
    joint_rate_idx: np.ndarray
    eq_names: tuple[str, ...] = ()
    ineq_names: tuple[str, ...] = ()
    flags: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        N, n = self.q.shape
        shapes = {
            "P": (N, n, n),
            "A": (N, self.b.shape[1], n),
            "C": (N, self.l.shape[1], n),
            "u": self.l.shape,
            "lb": (N, n),
            "ub": (N, n),
            "x_prev": (N, n),
            "t_s": (N,),
        }
        for key, shape in shapes.items():
            if getattr(self, key).shape != shape:
                raise ValueError(
                    f"QP set {self.name!r}: {key} has shape {getattr(self, key).shape}, expected {shape}"
                )
        if len(self.var_names) != n:
            raise ValueError(f"QP set {self.name!r}: {len(self.var_names)} variable names for {n} variables")
        self.joint_rate_idx = np.asarray(self.joint_rate_idx, dtype=np.int64)
        for k, v in self.flags.items():
            if np.asarray(v).shape != (N,):
                raise ValueError(f"QP set {self.name!r}: flag {k!r} must have one entry per tick")

    # sizes ---------------------------------------------------------------------------------------
    def __len__(self) -> int:
        return self.q.shape[0]

    @property
    def n(self) -> int:
        """Number of decision variables."""
        return self.q.shape[1]

    @property
    def n_eq(self) -> int:
        """Number of equality rows."""
        return self.b.shape[1]

    @property
    def n_in(self) -> int:
        """Number of two-sided inequality rows."""
        return self.l.shape[1]

    # views ---------------------------------------------------------------------------------------
    def tick(self, k: int) -> dict[str, np.ndarray]:
        """The arrays of tick k by name (views)."""
        return {key: getattr(self, key)[k] for key in ("P", "q", "A", "b", "C", "l", "u", "lb", "ub")}

    def to_problem(self, k: int):
        """Tick k as a :class:`qpsolvers.Problem` (G = [C[u<inf]; −C[l>−inf]], h likewise)."""
        import qpsolvers

        up, lo = np.isfinite(self.u[k]), np.isfinite(self.l[k])
        G = np.vstack([self.C[k][up], -self.C[k][lo]])
        h = np.concatenate([self.u[k][up], -self.l[k][lo]])
        has_box = bool(np.isfinite(self.lb[k]).any() or np.isfinite(self.ub[k]).any())
        return qpsolvers.Problem(
            self.P[k].copy(),
            self.q[k].copy(),
            G if G.shape[0] else None,
            h if G.shape[0] else None,
            self.A[k].copy() if self.n_eq else None,
            self.b[k].copy() if self.n_eq else None,
            self.lb[k].copy() if has_box else None,
            self.ub[k].copy() if has_box else None,
        )

    def subset(self, ticks: Sequence[int] | slice, name: str | None = None) -> QPSet:
        """The ticks selected (in order) as a new set; x_prev keeps the recorded values."""
        idx = np.arange(len(self))[ticks] if isinstance(ticks, slice) else np.asarray(ticks, dtype=np.int64)
        pick = {key: getattr(self, key)[idx].copy() for key in (*_MATRICES, *_VECTORS, "x_prev", "t_s")}
        return QPSet(
            name=name or self.name,
            **pick,
            var_names=self.var_names,
            joint_rate_idx=self.joint_rate_idx,
            eq_names=self.eq_names,
            ineq_names=self.ineq_names,
            flags={k: np.asarray(v)[idx].copy() for k, v in self.flags.items()},
            meta=dict(self.meta),
        )

    def frozen_matrices(self, at: int = 0) -> QPSet:
        """The "fixed" sequence: P, A, C of tick ``at`` at every tick, vectors of each tick.

        This is the problem a persistent solver sees when only vectors are updated (matrices refreshed
        at a lower rate); it has its own reference solutions.
        """
        out = self.subset(slice(None), name=f"{self.name}[fixed@{at}]")
        for key in _MATRICES:
            getattr(out, key)[...] = getattr(self, key)[at]
        out.x_prev[...] = np.nan
        out.meta["frozen_matrices_at"] = at
        return out


# --------------------------------------------------------------------------------------------------
# saving and loading


def _compact(stack: np.ndarray) -> np.ndarray:
    """(1, ...) when every tick holds the same values, else the stack itself."""
    return stack[:1] if np.array_equal(stack, np.broadcast_to(stack[:1], stack.shape)) else stack


def save_set(qps: QPSet, path: str | Path, dtype: type = np.float64) -> Path:
    """Write ``qps`` to ``path``: one compressed npz if the name ends in .npz, else a directory.

    ``dtype=np.float32`` stores the npz's matrix values and vectors in single precision (half the
    size; the shipped sets): the stored problem is then the rounded one, and every reference is computed
    on what is read back, which is float64 again. The directory form is always float64.
    """
    path = Path(path)
    if path.suffix == ".npz":
        _save_npz(qps, path, dtype)
    else:
        _save_dir(qps, path)
    return path


def _meta(qps: QPSet) -> dict[str, Any]:
    return {"name": qps.name, **qps.meta}


def _save_npz(qps: QPSet, path: Path, dtype: type) -> None:
    meta = _meta(qps) | {"stored_dtype": np.dtype(dtype).name}
    out: dict[str, np.ndarray] = {"format": np.array(FORMAT), "meta_json": np.array(json.dumps(meta))}
    for key in _MATRICES:
        stack = getattr(qps, key)
        _, rows, cols = np.nonzero(np.any(stack != 0.0, axis=0, keepdims=True))
        out[f"{key}_shape"] = np.array(stack.shape[1:], dtype=np.int64)
        out[f"{key}_rows"] = rows.astype(np.int32)
        out[f"{key}_cols"] = cols.astype(np.int32)
        out[f"{key}_vals"] = _compact(stack[:, rows, cols].astype(dtype))
    for key in _VECTORS:
        out[key] = _compact(getattr(qps, key).astype(dtype))
    out["x_prev"] = qps.x_prev
    out["t_s"] = qps.t_s
    out["var_names"] = np.array(qps.var_names, dtype=str)
    out["eq_names"] = np.array(qps.eq_names, dtype=str)
    out["ineq_names"] = np.array(qps.ineq_names, dtype=str)
    out["joint_rate_idx"] = qps.joint_rate_idx
    for k, v in qps.flags.items():
        out[f"flag_{k}"] = np.asarray(v, dtype=bool)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **out)


def _save_dir(qps: QPSet, path: Path) -> None:
    path.mkdir(parents=True, exist_ok=True)
    meta = _meta(qps) | {
        "format": FORMAT,
        "var_names": list(qps.var_names),
        "eq_names": list(qps.eq_names),
        "ineq_names": list(qps.ineq_names),
        "joint_rate_idx": qps.joint_rate_idx.tolist(),
        "flags": {k: np.asarray(v, dtype=bool).tolist() for k, v in qps.flags.items()},
    }
    (path / "meta.json").write_text(json.dumps(meta, indent=1))
    for k in range(len(qps)):
        pb = qps.to_problem(k)
        # The qpsolvers keys exactly as Problem.save writes them (absent parts as a None object array,
        # which Problem.load reads back as None), plus this format's own keys.
        keys = {key: np.array(getattr(pb, key)) for key in ("P", "q", "G", "h", "A", "b", "lb", "ub")}
        np.savez(
            path / f"tick_{k:05d}.npz",
            **keys,
            C=qps.C[k],
            l=qps.l[k],
            u=qps.u[k],
            x_prev=qps.x_prev[k],
            t_s=np.array(qps.t_s[k]),
        )


def load_set(path: str | Path, name: str | None = None) -> QPSet:
    """Read a QP set from an npz file or a directory (see the module docstring)."""
    path = Path(path)
    if path.is_dir():
        return _load_dir(path, name)
    with np.load(path, allow_pickle=False) as z:
        if "format" not in z.files and {"H", "g", "C", "layout_variables_names"} <= set(z.files):
            return _from_controller_recording(z, name or path.stem)
        if "format" not in z.files or str(z["format"]) != FORMAT:
            raise ValueError(f"{path}: not a {FORMAT} file (keys {sorted(z.files)[:8]}...)")
        meta = json.loads(str(z["meta_json"]))
        N = z["t_s"].shape[0]
        arrays: dict[str, np.ndarray] = {}
        for key in _MATRICES:
            shape = tuple(int(s) for s in z[f"{key}_shape"])
            vals = np.broadcast_to(z[f"{key}_vals"], (N, z[f"{key}_vals"].shape[1]))
            stack = np.zeros((N, *shape))
            stack[:, z[f"{key}_rows"], z[f"{key}_cols"]] = vals.astype(np.float64)
            arrays[key] = stack
        for key in _VECTORS:
            arrays[key] = np.array(np.broadcast_to(z[key], (N, z[key].shape[1])), dtype=np.float64)
        flags = {k.removeprefix("flag_"): z[k].copy() for k in z.files if k.startswith("flag_")}
        return QPSet(
            name=name or meta.pop("name", path.stem),
            **arrays,
            x_prev=z["x_prev"].copy(),
            t_s=z["t_s"].copy(),
            var_names=tuple(str(s) for s in z["var_names"]),
            joint_rate_idx=z["joint_rate_idx"].copy(),
            eq_names=tuple(str(s) for s in z["eq_names"]),
            ineq_names=tuple(str(s) for s in z["ineq_names"]),
            flags=flags,
            meta={k: v for k, v in meta.items() if k not in ("name", "stored_dtype")}
            | {"stored_dtype": meta.get("stored_dtype", "float64")},
        )


def _from_controller_recording(z: Any, name: str) -> QPSet:
    """A set from the npz the controller's ``record_qp`` hook writes (qproll.control.controller): stacked H, g,
    A, b, C, l, u, lb, ub, the controller's solution ``x``, ``x_prev``, per-tick ``status`` and the
    layout blocks; statuses become flags (``flag_relaxed`` …), ``x`` is kept in ``meta`` as absent."""
    N, n = z["g"].shape
    blocks = [
        (str(nm), int(a), int(b))
        for nm, (a, b) in zip(z["layout_variables_names"], z["layout_variables_ranges"], strict=True)
    ]
    var_names = names_from_blocks(blocks)
    row_names = tuple(str(s) for s in z["row_names"]) if "row_names" in z.files else ()
    status = z["status"].astype(str) if "status" in z.files else np.full(N, "optimal")
    flags = {str(st): status == st for st in np.unique(status) if st != "optimal"}
    dt = float(z["dt_s"]) if "dt_s" in z.files else 1.0
    return QPSet(
        name=name,
        P=z["H"].copy(),
        q=z["g"].copy(),
        A=z["A"].copy() if "A" in z.files else np.zeros((N, 0, n)),
        b=z["b"].copy() if "b" in z.files else np.zeros((N, 0)),
        C=z["C"].copy(),
        l=z["l"].copy(),
        u=z["u"].copy(),
        lb=z["lb"].copy(),
        ub=z["ub"].copy(),
        x_prev=z["x_prev"].copy() if "x_prev" in z.files else np.full((N, n), np.nan),
        t_s=z["t_s"].copy() if "t_s" in z.files else np.arange(N) * dt,
        var_names=var_names,
        joint_rate_idx=joint_rate_indices(var_names),
        ineq_names=row_names,
        flags=flags,
        meta={
            "source": "qproll.control.controller record_qp",
            "soft_rows": z["soft_rows"].tolist() if "soft_rows" in z.files else [],
        },
    )


def _load_dir(path: Path, name: str | None) -> QPSet:
    files = sorted(path.glob("*.npz"))
    if not files:
        raise ValueError(f"{path}: no .npz problems in this directory")
    meta_path = path / "meta.json"
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    ticks = []
    for f in files:
        with np.load(f, allow_pickle=False) as z:
            ticks.append({k: z[k] for k in z.files if z[k].dtype != object})
    n = ticks[0]["q"].shape[0]
    if "C" in ticks[0]:
        C = np.stack([t["C"] for t in ticks])
        l = np.stack([t["l"] for t in ticks])
        u = np.stack([t["u"] for t in ticks])
    else:
        C, l, u = _two_sided(
            [t.get("G", np.zeros((0, n))) for t in ticks], [t.get("h", np.zeros(0)) for t in ticks]
        )
    N = len(ticks)

    def stack(key: str, shape: tuple[int, ...], fill: float) -> np.ndarray:
        return np.stack([t[key] if key in t else np.full(shape, fill) for t in ticks])

    b = stack("b", (0,), 0.0)
    var_names = tuple(meta.get("var_names", [f"x[{i}]" for i in range(n)]))
    jr = meta.get("joint_rate_idx")
    return QPSet(
        name=name or meta.get("name", path.name),
        P=stack("P", (n, n), 0.0),
        q=stack("q", (n,), 0.0),
        A=stack("A", (0, n), 0.0),
        b=b,
        C=C,
        l=l,
        u=u,
        lb=stack("lb", (n,), -np.inf),
        ub=stack("ub", (n,), np.inf),
        x_prev=stack("x_prev", (n,), np.nan),
        t_s=np.array([float(t["t_s"]) if "t_s" in t else float(i) for i, t in enumerate(ticks)]),
        var_names=var_names,
        joint_rate_idx=np.asarray(jr if jr is not None else joint_rate_indices(var_names), dtype=np.int64),
        eq_names=tuple(meta.get("eq_names", ())),
        ineq_names=tuple(meta.get("ineq_names", ())),
        flags={k: np.asarray(v, dtype=bool) for k, v in meta.get("flags", {}).items() if len(v) == N},
        meta={
            k: v
            for k, v in meta.items()
            if k not in ("name", "format", "var_names", "eq_names", "ineq_names", "joint_rate_idx", "flags")
        },
    )


def _two_sided(Gs: list[np.ndarray], hs: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge rows j, k with G_k = −G_j at every tick into one row l ≤ G_j x ≤ u (u = h_j, l = −h_k)."""
    if len({G.shape for G in Gs}) != 1:
        raise ValueError("a QP set needs the same number of inequality rows at every tick")
    G = np.stack(Gs)
    h = np.stack(hs)
    m = G.shape[1]
    partner = np.full(m, -1)
    # Rows are matched by their values over the whole sequence; a hash keeps this O(m).
    seen: dict[bytes, int] = {}
    for j in range(m):
        key = np.ascontiguousarray(G[:, j]).tobytes()
        neg = np.ascontiguousarray(-G[:, j] + 0.0).tobytes()
        if neg in seen and partner[seen[neg]] < 0 and seen[neg] != j:
            partner[seen[neg]] = j
            partner[j] = seen[neg]
            del seen[neg]
        else:
            seen.setdefault(key, j)
    rows = [j for j in range(m) if partner[j] < 0 or partner[j] > j]
    C = G[:, rows, :]
    u = h[:, rows]
    l = np.where(partner[rows] >= 0, -h[:, np.maximum(partner[rows], 0)], -np.inf)
    return C, l, u


def joint_rate_indices(var_names: Sequence[str]) -> np.ndarray:
    """Indices of the variables whose block name is a joint-rate block ("theta_dot[3]" etc.)."""
    return np.array(
        [i for i, s in enumerate(var_names) if s.split("[")[0] in _JOINT_RATE_BLOCKS], dtype=np.int64
    )


def names_from_blocks(blocks: Iterable[tuple[str, int, int]]) -> tuple[str, ...]:
    """Per-element names ``block[k]`` from (name, start, stop) blocks."""
    return tuple(f"{name}[{k}]" for name, a, b in blocks for k in range(b - a))


# --------------------------------------------------------------------------------------------------
# recording


class QPSetRecorder:
    """Collect the controller's per-tick QPs and write them as a QP set.

    ``append`` takes anything with the arrays H (or P), g (or q), A, b, C, l, u, lb, ub — e.g.
    ``qproll.control.qp.data.QPData`` — and copies them (recording is off the timed path). The first tick fixes
    the dimensions; a tick of other dimensions raises ``ValueError``.

    Args:
        path: where ``close`` writes the set (.npz file or directory).
        var_names: one name per variable; ``joint_rate_idx`` defaults to the ``theta_dot`` block.
        meta: free-form description (task, solver, dt, git revision ...), stored as JSON.
    """

    def __init__(
        self,
        path: str | Path,
        var_names: Sequence[str],
        joint_rate_idx: Sequence[int] | None = None,
        eq_names: Sequence[str] = (),
        ineq_names: Sequence[str] = (),
        meta: dict[str, Any] | None = None,
    ):
        self.path = Path(path)
        self.var_names = tuple(var_names)
        self.joint_rate_idx = (
            np.asarray(joint_rate_idx, dtype=np.int64)
            if joint_rate_idx is not None
            else joint_rate_indices(self.var_names)
        )
        self.eq_names, self.ineq_names = tuple(eq_names), tuple(ineq_names)
        self.meta = dict(meta or {})
        self._ticks: list[dict[str, np.ndarray]] = []
        self._flags: dict[str, list[bool]] = {}

    def append(self, qp: Any, x_prev: np.ndarray | None, t_s: float, **flags: bool) -> None:
        """Copy one tick's QP, the previous solution (None → NaN) and per-tick flags (e.g. relaxed=True)."""
        get = lambda a, b: np.array(getattr(qp, a) if hasattr(qp, a) else getattr(qp, b), dtype=float)  # noqa: E731
        tick = {
            "P": get("P", "H"),
            "q": get("q", "g"),
            **{k: np.array(getattr(qp, k), dtype=float) for k in ("A", "b", "C", "l", "u", "lb", "ub")},
        }
        n = tick["q"].shape[0]
        tick["x_prev"] = np.full(n, np.nan) if x_prev is None else np.array(x_prev, dtype=float)
        tick["t_s"] = np.array(float(t_s))
        if self._ticks and any(tick[k].shape != self._ticks[0][k].shape for k in tick):
            raise ValueError("QPSetRecorder: the QP's dimensions changed; record segments in separate sets")
        for k in set(self._flags) | set(flags):
            self._flags.setdefault(k, [False] * len(self._ticks)).append(bool(flags.get(k, False)))
        self._ticks.append(tick)

    def __len__(self) -> int:
        return len(self._ticks)

    def to_set(self, name: str | None = None) -> QPSet:
        """The ticks recorded so far as a :class:`QPSet`."""
        if not self._ticks:
            raise ValueError("QPSetRecorder: nothing recorded")
        stacked = {k: np.stack([t[k] for t in self._ticks]) for k in self._ticks[0]}
        return QPSet(
            name=name or self.path.stem,
            **stacked,
            var_names=self.var_names,
            joint_rate_idx=self.joint_rate_idx,
            eq_names=self.eq_names,
            ineq_names=self.ineq_names,
            flags={k: np.array(v, dtype=bool) for k, v in self._flags.items()},
            meta=self.meta,
        )

    def close(self) -> Path:
        """Write the set to ``path`` and return the path."""
        return save_set(self.to_set(), self.path)
