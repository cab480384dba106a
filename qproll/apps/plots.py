"""Plots of a run folder (PNG, matplotlib's Agg backend), drawn from ``log.npz`` alone.

``plot_run(run_dir)`` writes into ``run_dir/plots/``:

* ``tracking.png``: object rotation and position vs desired, and the tracking error;
* ``forces.png``: contact normal forces with the minimum, and friction-cone usage;
* ``contacts.png``: contact location on each dome (angle from the dome axis vs time, and the path on the
  dome seen from above) against the sensing-cap bound;
* ``timing.png``: histograms of QP solve time and tick time against the control period;
* ``joints.png``: measured joint positions and the servo error (applied target − measured).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from scipy.spatial.transform import Rotation

from qproll.apps.runlog import load_log

_DPI = 110


def _save(
    fig: matplotlib.figure.Figure,
    path: Path,
    margins: dict[str, float],
    grid_axes: Iterable[matplotlib.axes.Axes] = (),
    which: str = "major",
) -> None:
    """Grid the given axes, place them by ``margins`` (``subplots_adjust`` fractions of the figure), write
    the figure to ``path`` and release it.

    Fixed margins per figure, not ``tight_layout``: the layout pass measures every tick label and title
    by drawing the figure once more, which made up about a third of the plotting time, while the labels
    of these figures do not change size from run to run.
    """
    for a in grid_axes:
        a.grid(alpha=0.3, which=which)
    fig.subplots_adjust(**margins)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)


def _cumulative_rotation(T: np.ndarray) -> np.ndarray:
    """Σ log(R_k R_{k−1}ᵀ) [rad] (world axes): the rotation since the first tick, unwrapped past π."""
    R = T[:, :3, :3]
    ok = np.all(np.isfinite(R), axis=(1, 2))
    out = np.full((R.shape[0], 3), np.nan)
    if not ok.any():
        return out
    idx = np.flatnonzero(ok)
    Rk = R[idx]
    inc = Rotation.from_matrix(np.einsum("kij,klj->kil", Rk[1:], Rk[:-1])).as_rotvec()
    out[idx] = np.vstack([np.zeros(3), np.cumsum(inc, axis=0)])
    return out


def _finger_colors(n: int) -> list:
    cmap = plt.get_cmap("tab10")
    return [cmap(i % 10) for i in range(n)]


def plot_tracking(log: dict, path: Path) -> None:
    t = log["t_s"] - log["t_s"][0]
    jointed = str(log["environment_type"]) in ("hinge", "screw")
    axis = log["environment_axis"]
    rot_des, rot = _cumulative_rotation(log["T_wo_des"]), _cumulative_rotation(log["T_wo"])
    rot_obs = _cumulative_rotation(np.where(log["object_obs_valid"][:, None, None], log["T_wo_obs"], np.nan))
    p0 = log["T_wo_des"][0, :3, 3]
    fig, ax = plt.subplots(3, 1, figsize=(9, 8.5), sharex=True)
    if jointed:
        ax[0].plot(t, rot_des @ axis, "k--", label="desired")
        ax[0].plot(t, rot @ axis, "C0", label="measured")
        ax[0].plot(t, rot_obs @ axis, "C0", alpha=0.35, lw=0.8, label="vision (as the controller saw it)")
        ax[0].set_ylabel("object angle about the joint axis [rad]")
    else:
        for j, name in enumerate("xyz"):
            ax[0].plot(t, rot_des[:, j], "--", color=f"C{j}", label=f"desired {name}")
            ax[0].plot(t, rot[:, j], color=f"C{j}", label=f"measured {name}")
        ax[0].set_ylabel("object rotation since start [rad]\n(world axes)")
    ax[0].legend(loc="best", fontsize=8, ncol=2)
    ax[0].set_title("object motion vs desired")
    for j, name in enumerate("xyz"):
        ax[1].plot(t, 1e3 * (log["T_wo_des"][:, j, 3] - p0[j]), "--", color=f"C{j}", label=f"desired {name}")
        ax[1].plot(t, 1e3 * (log["T_wo"][:, j, 3] - p0[j]), color=f"C{j}", label=f"measured {name}")
    ax[1].set_ylabel("object position since start [mm]")
    ax[1].legend(loc="best", fontsize=8, ncol=3)
    ax[2].plot(t, log["err_rot_rad"], "C3", label="rotation error [rad]")
    ax[2].set_ylabel("rotation error [rad]", color="C3")
    ax2 = ax[2].twinx()
    ax2.plot(t, 1e3 * log["err_pos_m"], "C2", label="position error [mm]")
    ax2.set_ylabel("position error [mm]", color="C2")
    ax[2].set_xlabel("time [s]")
    ax[2].set_title("tracking error (measured vs desired)")
    _save(fig, path, dict(left=0.11, right=0.9, bottom=0.065, top=0.96, hspace=0.22), ax)


def plot_forces(log: dict, path: Path) -> None:
    t = log["t_s"] - log["t_s"][0]
    names = [str(s) for s in log["finger_names"]]
    colors = _finger_colors(len(names))
    fig, ax = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for i, name in enumerate(names):
        ax[0].plot(t, log["normal_force_n"][:, i], color=colors[i], label=name)
        ax[0].plot(t, log["pred_normal_force_n"][:, i], color=colors[i], ls=":", lw=1)
        ax[1].plot(t, log["friction_usage"][:, i], color=colors[i], label=name)
    ax[0].plot([], [], "k:", lw=1, label="controller's prediction")
    f_min = float(log["min_normal_force_n_criterion"])
    f_ctl = float(log["controller_min_normal_force_n"])
    ax[0].axhline(f_ctl, color="0.4", ls="-.", lw=1, label=f"controller's bound {f_ctl:g} N")
    ax[0].axhline(f_min, color="k", ls="--", lw=1, label=f"minimum (success) {f_min:g} N")
    ax[0].set_ylim(bottom=0.0)
    ax[0].set_ylabel("normal force λ_N [N]")
    ax[0].set_title("contact normal forces")
    ax[0].legend(loc="best", fontsize=8)
    ax[1].axhline(
        1.0, color="k", ls="--", lw=1, label=f"friction cone edge (μ = {float(log['friction_mu']):g})"
    )
    ax[1].set_ylim(0.0, max(1.2, float(np.nanmax(log["friction_usage"], initial=0.0)) * 1.05))
    ax[1].set_ylabel("friction-cone usage ‖f_t‖ / (μ λ_N)")
    ax[1].set_xlabel("time [s]")
    ax[1].set_title("friction-cone usage (1 = about to slip)")
    ax[1].legend(loc="best", fontsize=8)
    _save(fig, path, dict(left=0.09, right=0.975, bottom=0.08, top=0.95, hspace=0.2), ax)


def _dome_basis(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing the dome axis a to a right-handed frame."""
    e = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = e - (e @ a) * a
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)


def plot_contacts(log: dict, path: Path) -> None:
    t = log["t_s"] - log["t_s"][0]
    names = [str(s) for s in log["finger_names"]]
    n = len(names)
    colors = _finger_colors(n)
    caps = log["cap_half_angle_rad"]
    axes = log["dome_axis"]
    fig = plt.figure(figsize=(max(9, 3.2 * n), 7.5))
    top = fig.add_subplot(2, 1, 1)
    for i, name in enumerate(names):
        top.plot(t, log["cap_angle_rad"][:, i], color=colors[i], label=name)
    # The time plot is scaled to the data (the dome plots below show the whole cap); the bound is drawn
    # when it is in view and named in the title when it is not.
    peak = float(np.nanmax(log["cap_angle_rad"], initial=0.0))
    y_max = max(1.3 * peak, 0.1)
    same = bool(np.all(caps == caps[0]))
    for i in range(n if not same else 1):
        if caps[i] <= y_max:
            top.axhline(
                caps[i], color="k" if same else colors[i], ls="--", lw=1, label=None if i else "cap bound"
            )
    top.set_ylim(0.0, y_max if caps.min() > y_max else max(y_max, 1.05 * float(caps.max())))
    top.set_ylabel("contact angle from dome axis [rad]")
    top.set_xlabel("time [s]")
    bound = f"{caps[0]:g} rad" if same else ", ".join(f"{c:g}" for c in caps) + " rad"
    off = "" if caps.min() <= y_max else " — off scale"
    top.set_title(f"contact location on each dome (cap bound {bound}{off})")
    top.legend(loc="best", fontsize=8, ncol=n + 1)
    top.grid(alpha=0.3)
    for i, name in enumerate(names):
        a = axes[i] / np.linalg.norm(axes[i])
        e1, e2 = _dome_basis(a)
        nu = log["nu_f"][:, i]
        theta = np.arccos(np.clip(nu @ a, -1.0, 1.0))
        phi = np.arctan2(nu @ e2, nu @ e1)
        ax = fig.add_subplot(2, n, n + 1 + i, projection="polar")
        ax.plot(phi, theta, ".", ms=2, color=colors[i])
        if np.isfinite(theta).any():
            k = np.flatnonzero(np.isfinite(theta))
            ax.plot(phi[k[0]], theta[k[0]], "o", color="k", ms=5, label="start")
            ax.plot(phi[k[-1]], theta[k[-1]], "s", color="k", ms=5, label="end")
        ring = np.linspace(0, 2 * math.pi, 200)
        ax.plot(ring, np.full_like(ring, caps[i]), "r--", lw=1, label="cap bound")
        ax.set_rmax(max(float(caps[i]) * 1.15, float(np.nanmax(theta, initial=0.0)) * 1.05))
        ax.set_title(f"{name}: path on the dome\n(radius = angle from axis [rad])", fontsize=9)
        ax.tick_params(labelsize=7)
        if i == 0:
            ax.legend(loc="lower left", bbox_to_anchor=(-0.35, -0.25), fontsize=7)
    _save(fig, path, dict(left=0.08, right=0.97, bottom=0.1, top=0.95, hspace=0.4, wspace=0.5))


def _log_hist(ax, x_us: np.ndarray, color: str) -> None:
    """Histogram on logarithmic bins: the bulk and rare slow ticks both stay visible."""
    lo, hi = max(float(x_us.min()), 1e-3), max(float(x_us.max()), 1e-3)
    bins = np.geomspace(lo, hi * 1.0001, 60) if hi > lo * 1.01 else 10
    # one filled outline, not a bar artist per bin (the same area drawn, a fraction of the drawing cost)
    ax.hist(x_us, bins=bins, color=color, histtype="stepfilled")
    ax.set_xscale("log")
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.axvline(np.median(x_us), color="k", ls=":", label=f"median {np.median(x_us):.0f} µs")
    ax.axvline(
        np.percentile(x_us, 99), color="k", ls="-.", lw=0.8, label=f"p99 {np.percentile(x_us, 99):.0f} µs"
    )


def plot_timing(log: dict, path: Path) -> None:
    period_us = 1e6 * float(log["dt_s"])
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    solve = 1e6 * log["qp_solve_time_s"]
    solve = solve[np.isfinite(solve)]
    if solve.size:
        _log_hist(ax[0], solve, "C0")
        ax[0].legend(fontsize=8)
    else:
        ax[0].text(0.5, 0.5, "the controller reported no solve times", ha="center", transform=ax[0].transAxes)
    ax[0].set_xlabel("QP solve time [µs] (log scale)")
    ax[0].set_ylabel("ticks")
    ax[0].set_title("QP solve time")
    tick = 1e6 * log["tick_time_s"]
    if tick.size:
        _log_hist(ax[1], tick, "C1")
    if math.isfinite(period_us):
        ax[1].axvline(period_us, color="r", ls="--", label=f"period {period_us:.0f} µs")
    ax[1].set_xlabel("tick time, read → write [µs] (log scale)")
    ax[1].set_title(f"tick time ({int(np.count_nonzero(log['deadline_miss']))} deadline misses)")
    ax[1].legend(fontsize=8)
    _save(fig, path, dict(left=0.07, right=0.98, bottom=0.13, top=0.92, wspace=0.15), ax, which="both")


def plot_joints(log: dict, path: Path) -> None:
    t = log["t_s"] - log["t_s"][0]
    names = [str(s) for s in log["joint_names"]]
    fig, ax = plt.subplots(2, 1, figsize=(10, 7.5), sharex=True)
    for j, name in enumerate(names):
        c = f"C{j % 10}"
        ls = ("-", "--", ":", "-.")[(j // 10) % 4]
        ax[0].plot(t, log["q"][:, j], color=c, ls=ls, label=name)
        ax[1].plot(t, 1e3 * (log["q_applied"][:, j] - log["q"][:, j]), color=c, ls=ls, lw=0.9)
    ax[0].set_ylabel("measured joint position [rad]")
    ax[0].set_title("joints")
    ax[0].legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=7)
    ax[1].set_ylabel("applied target − measured [mrad]")
    ax[1].set_title(
        "servo error (the applied target differs from the commanded one only where the plant clamped it)"
    )
    ax[1].set_xlabel("time [s]")
    _save(fig, path, dict(left=0.09, right=0.8, bottom=0.07, top=0.95, hspace=0.2), ax)


def plot_run(run_dir: str | Path) -> list[Path]:
    """Draw every plot of the run folder into ``run_dir/plots/``; returns the files written (none for a
    run that ended before its first tick)."""
    run_dir = Path(run_dir)
    log = load_log(run_dir / "log.npz")
    if log["t_s"].size == 0:
        return []
    out = run_dir / "plots"
    out.mkdir(exist_ok=True)
    paths = []
    for name, fn in (
        ("tracking", plot_tracking),
        ("forces", plot_forces),
        ("contacts", plot_contacts),
        ("timing", plot_timing),
        ("joints", plot_joints),
    ):
        p = out / f"{name}.png"
        fn(log, p)
        paths.append(p)
    return paths
