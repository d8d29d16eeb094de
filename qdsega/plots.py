"""The paper's figures in spirit: gains (Fig. 11), acquired arm behaviour (Fig. 10)."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")  # headless: never needs a display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from qdsega.io import read_csv, read_json  # noqa: E402
from qdsega.rundir import METRICS  # noqa: E402


def load_metrics(run_dir: Path) -> list[dict[str, str]]:
    return read_csv(Path(run_dir) / METRICS)


def column(rows: list[dict[str, str]], name: str) -> np.ndarray:
    return np.array([float(r[name]) for r in rows])


def _plot_runs(ax: plt.Axes, runs: dict[str, list[dict[str, str]]], name: str,
               mean: bool) -> None:
    """Column ``name`` of every run over generations (thin with ``mean``) and their mean."""
    curves = []
    for label, rows in runs.items():
        values = column(rows, name)
        curves.append(values)
        ax.plot(column(rows, "generation"), values, lw=1.0 if mean else 1.6,
                alpha=0.55 if mean else 1.0, label=label)
    if mean and curves:
        n = min(len(c) for c in curves)
        ax.plot(np.arange(1, n + 1), np.mean([c[:n] for c in curves], axis=0), color="k",
                lw=2.4, label="mean")


def _finish(ax: plt.Axes, fig, path: Path | None, *, ylabel: str, title: str) -> Path | None:
    ax.set_xlabel("generation")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=2)
    if fig is None:
        return None
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def plot_gain(runs: dict[str, list[dict[str, str]]], *, change_after: int, path: Path | None,
              title: str, ax: plt.Axes | None = None, mean: bool = False) -> Path | None:
    """Gain per generation of several runs and, with ``mean``, their mean (Fig. 11)."""
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 4))
    _plot_runs(ax, runs, "gain", mean)
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.axvline(change_after + 0.5, color="tab:red", ls="--", lw=1.0, label="change")
    return _finish(ax, fig, path, ylabel="gain (total reward / total steps)", title=title)


def _arm_limits(env: dict, poses: np.ndarray) -> tuple[tuple[float, float], ...]:
    """The paper's view (-0.6..1.6 x -0.5..1.4), grown to hold the poses, the goal and the
    whole orbit with its obstacle (``check_feasible`` keeps these within a few metres)."""
    (cx, cy), (gx, gy) = env["orbit_center"], env["goal_center"]
    orbit = env["orbit_radius"] + env["obstacle_radius"]
    goal = env["goal_radius"]
    points = np.asarray(poses, float).reshape(-1, 2)
    xs = [-0.6, 1.6, cx - orbit, cx + orbit, gx - goal, gx + goal, *points[:, 0]]
    ys = [-0.5, 1.4, cy - orbit, cy + orbit, gy - goal, gy + goal, *points[:, 1]]
    return (min(xs), max(xs)), (min(ys), max(ys))


def _draw_arm_record(ax: plt.Axes, record: dict) -> None:
    env = record["arm"]
    cx, cy = env["orbit_center"]
    ax.add_patch(plt.Circle((cx, cy), env["orbit_radius"], fill=False, ls=":", color="0.5"))
    ax.add_patch(plt.Circle(env["goal_center"], env["goal_radius"], color="tab:green",
                            alpha=0.3, label="goal"))
    poses = np.array(record["poses_xy"])
    phases = np.array(record["episode"]["env"])[:, 0]
    # the step is the colour, read off a colour bar: a legend entry a step (up to the trial's
    # length) covered the plot
    steps = matplotlib.colors.Normalize(0, max(len(poses) - 1, 1))
    for k, (pose, phase) in enumerate(zip(poses, phases, strict=True)):
        colour = plt.cm.viridis(steps(k))
        ax.plot(pose[:, 0], pose[:, 1], "-o", ms=2, lw=2, color=colour)
        ox, oy = cx + env["orbit_radius"] * np.cos(phase), cy + env["orbit_radius"] * np.sin(phase)
        ax.add_patch(plt.Circle((ox, oy), env["obstacle_radius"], color=colour, alpha=0.35))
    bar = ax.figure.colorbar(matplotlib.cm.ScalarMappable(steps, plt.cm.viridis), ax=ax,
                             fraction=0.04, pad=0.02)
    bar.set_label("step: the pose, and the obstacle where it ended", fontsize=7)
    bar.ax.yaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    bar.ax.tick_params(labelsize=7)
    ax.set_aspect("equal")
    (x0, x1), (y0, y1) = _arm_limits(env, poses)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_title(f"generation {record['generation']} ({record['phase']}): "
                 f"{record['episode']['outcome'].lower()}, greedy success "
                 f"{record['greedy_success_rate']:.0%}", fontsize=9)
    ax.legend(fontsize=6, loc="lower left")


def plot_arm_behaviour(records: list[Path], path: Path) -> Path:
    """The arm's poses along a greedy episode, the obstacle where each step ended (Fig. 10)."""
    fig, axes = plt.subplots(1, max(len(records), 1), figsize=(5.5 * max(len(records), 1), 5),
                             squeeze=False)
    for ax, rec in zip(axes[0], records, strict=False):
        _draw_arm_record(ax, read_json(rec))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def plot_distance(
    runs: dict[str, list[dict[str, str]]], *, change_after: int, path: Path | None,
    ax: plt.Axes | None = None, mean: bool = False,
    title: str = "Legged robot: distance per step of the greedy trial",
) -> Path | None:
    """Greedy distance per step over generations, with the model's optimum of each body."""
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(8, 4))
    _plot_runs(ax, runs, "distance_per_step", mean)
    rows = next(iter(runs.values()))
    label = "optimum of the body"
    if any(r.get("reference_kind") == "scaled" for r in rows):  # runs before 2026-12-17
        label += " (after the failure: minimal bound x intact physics efficiency)"
    ax.plot(column(rows, "generation"), column(rows, "optimal_distance_per_step"), "--",
            color="tab:red", lw=1.2, label=label)
    ax.axvline(change_after + 0.5, color="0.4", ls=":", lw=1.0, label="legs break")
    return _finish(ax, fig, path, ylabel="distance per step [m]", title=title)


def plot_tracks(records: list[Path], path: Path) -> Path:
    """Tracks of the greedy trials at several generations (Fig. 14)."""
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for rec_path in records:
        rec = read_json(rec_path)
        env = np.array(rec["episode"]["env"])
        label = f"gen {rec['generation']}" + (" (broken)" if rec["broken_legs"] else "")
        ending = {"PENALTY": ", tumbled", "LOWER_AGENT_PENALTY": ", lower agents failed"}
        fell = rec["episode"]["outcome"] in ending
        line, = ax.plot(env[:, 0], env[:, 1], "-o", ms=2,
                        label=label + ending.get(rec["episode"]["outcome"], ""))
        if fell:
            ax.plot(env[-1, 0], env[-1, 1], "x", ms=9, color=line.get_color())
    ax.set_xlabel("x (toward the light) [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("Tracks of the greedy trials (Fig. 14)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def plot_leg_patterns(records: list[Path], path: Path, steps: int = 15) -> Path:
    """Per-leg state over the first steps of the greedy trial, broken legs in red (Fig. 15)."""
    fig, axes = plt.subplots(12, max(len(records), 1), figsize=(5.5 * max(len(records), 1), 8),
                             sharex=True, squeeze=False)
    for col, rec_path in enumerate(records):
        rec = read_json(rec_path)
        states = np.array(rec["leg_states"])[: steps + 1]
        broken = set(rec["broken_legs"])
        for leg in range(1, 13):
            ax = axes[leg - 1, col]
            colour = "tab:red" if leg in broken else "tab:blue"
            ax.step(np.arange(states.shape[0]), states[:, leg - 1], where="post", color=colour)
            ax.set_ylim(0.5, 4.5)
            ax.set_yticks([1, 2, 3, 4])
            ax.tick_params(labelsize=5)
            ax.set_ylabel(f"{leg}" + (" x" if leg in broken else ""), rotation=0, labelpad=12,
                          fontsize=7, color=colour)
        axes[0, col].set_title(f"generation {rec['generation']}: leg states (1 fwd+down, 2 back"
                               f"+down, 3 fwd+up, 4 back+up); broken in red", fontsize=7)
        axes[-1, col].set_xlabel("step")
    # fixed margins: tight_layout over 12 x n axes took 2-3 s of the legged run's ~6 s of
    # figures, for the same layout
    fig.subplots_adjust(left=0.07 / max(len(records), 1) + 0.02, right=0.99, top=0.965,
                        bottom=0.05, hspace=0.25, wspace=0.12)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def plot_sweep(presets: dict[str, list[list[dict[str, str]]]], path: Path, *,
               change_after: int) -> Path:
    """Per preset, the mean over seeds of the greedy ratio (distance per step / the body's
    bound) and, where the runs were diagnosed, of the structure ceiling (dashed)."""
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for k, (name, runs) in enumerate(presets.items()):
        color = f"C{k}"
        ratio = np.mean([column(r, "distance_per_step") / column(r, "optimal_distance_per_step")
                         for r in runs], axis=0)
        generations = column(runs[0], "generation")
        ax.plot(generations, ratio, color=color, lw=1.4, label=f"{name} ({len(runs)} seeds)")
        if "ceiling_ratio" in runs[0][0]:
            marked = [i for i, row in enumerate(runs[0]) if row["ceiling_ratio"] != ""]
            ceiling = np.mean([[float(r[i]["ceiling_ratio"]) for i in marked] for r in runs],
                              axis=0)
            ax.plot(generations[marked], ceiling, "--", color=color, lw=1.0,
                    label=f"{name}: structure ceiling")
    ax.axhline(1.0, color="0.5", lw=0.8)
    ax.axvline(change_after + 0.5, color="0.4", ls=":", lw=1.0, label="legs break")
    return _finish(ax, fig, path, ylabel="greedy distance / bound (mean of seeds)",
                   title="Legged robot, minimal backend")
