"""``compare_models --robot legged``: the legged robot's transitions, calibration, transfer."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from qdsega.io import read_csv, read_json, write_csv
from qdsega.policy import load_policy, policy_path
from qdsega.tasks.legged.config import LeggedConfig, parse_legs
from qdsega.tasks.legged.crosscheck import (
    calibrated,
    distinct,
    errors,
    family_pairs,
    fit_minimal,
    random_pairs,
    transition_rows,
)
from qdsega.tasks.legged.presets import PRESETS

NUMERIC = ("minimal_dx", "minimal_dy", "minimal_dtheta", "minimal_tumbled",
           "minimal_support_margin", "physics_dx", "physics_dy", "physics_dtheta",
           "physics_tumbled", "physics_fall_s", "physics_duration_s", "physics_stance_fell")


def typed(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows as read back from CSV, their numeric columns as numbers."""
    out = []
    for r in rows:
        r = dict(r)
        for k in NUMERIC:
            r[k] = float(r[k])
        r["minimal_tumbled"], r["physics_tumbled"] = int(r["minimal_tumbled"]), \
            int(r["physics_tumbled"])
        out.append(r)
    return out


def recorded_episodes(runs: list[Path]) -> list[dict[str, Any]]:
    """The legged greedy episodes the runs recorded: run, generation, body, leg states."""
    out = []
    for run in runs:
        config = read_json(run / "config.json")
        if config.get("experiment") != "legged_leg_failure":
            raise ValueError(f"--runs {run} is not a legged run")
        for path in sorted((run / "episodes").glob("gen*.json")):
            record = read_json(path)
            out.append({"run": run, "generation": int(record["generation"]),
                        "backend": config["experiment_config"]["backend"],
                        "preset": config["preset"]["name"],
                        "body": tuple(record["broken_legs"]),
                        "legs": np.array(record["leg_states"], dtype=np.int64)})
    return out


def tumble_rules(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Where the minimal rule (the polygon once, after the step, of the feet down then) and
    the physics rule (every 4 ms, the feet held down on the floor, with persistence; a
    lifted foot that carries load; the tilt) disagree, and why."""
    why: dict[str, int] = {}
    for r in rows:
        if r["minimal_tumbled"] == r["physics_tumbled"]:
            continue
        b = np.array([int(c) for c in r["before"]])
        a = np.array([int(c) for c in r["after"]])
        if r["minimal_tumbled"]:
            key = "minimal only: the polygon after the step misses the centre, physics holds"
        elif r["physics_fall_kind"] in ("torso_contact", "tilt"):
            key = f"physics only: the body fell ({r['physics_fall_kind']})"
        elif r["physics_fall_kind"] == "lifted_foot":
            key = "physics only: the body fell onto a lifted foot"
        elif r["physics_stance_fell"]:
            key = "physics only: the start stance does not stand"
        elif np.any((b <= 2) != (a <= 2)):
            key = "physics only: feet lifting or landing are in the air during the swing"
        else:
            key = "physics only: centre outside the feet on the floor with every foot down"
        why[key] = why.get(key, 0) + 1
    return {"n": len(rows), "disagree": sum(why.values()), "why": why}


def _heading_deg(poses: np.ndarray) -> float:
    return float(np.degrees(poses[-1, 2]))


def transfer_rows(episodes: list[dict[str, Any]], physics_for, configs: dict[str, LeggedConfig]
                  ) -> list[dict[str, Any]]:
    """Each recorded greedy gait replayed (its actions, open loop) on every backend."""
    from qdsega.tasks.legged.gait import simulate
    from qdsega.tasks.legged.reference import continuous_run
    from qdsega.tasks.legged.task import LeggedTask

    out = []
    for ep in episodes:
        targets = ep["legs"][1:]
        n = len(targets)
        base = {"run": ep["run"].name, "learned_on": ep["backend"], "preset": ep["preset"],
                "generation": ep["generation"], "broken_legs": ",".join(map(str, ep["body"])),
                "steps": n, "policy": "recorded actions (open loop)"}
        for name, config in configs.items():
            task = LeggedTask.minimal(config, ep["body"], evaluation_steps=n)
            run = simulate(task, targets)
            out.append({**base, "evaluated_on": name, **_gait_metrics(run["poses"], n,
                                                                   run["tumbled_at"])})
        run = continuous_run(physics_for(ep["body"]), targets)
        out.append({**base, "evaluated_on": "physics",
                    **_gait_metrics(run["poses"], n, run["stopped_at"])})
        path = policy_path(ep["run"], ep["generation"])
        if path.exists():
            out += closed_loop_rows(base, path, ep["body"], physics_for, configs)
    return out


def closed_loop_rows(base: dict[str, Any], path: Path, body: tuple[int, ...], physics_for,
                     configs: dict[str, LeggedConfig]) -> list[dict[str, Any]]:
    """A saved policy's greedy trial on every backend: argmax Q of the heading state it
    meets there (physics: on cached steps, then the chosen actions run continuously)."""
    from qdsega.layered import Outcome
    from qdsega.tasks.legged.reference import continuous_run
    from qdsega.tasks.legged.task import LeggedTask

    subset, q = load_policy(path)
    n = base["steps"]
    base = {**base, "policy": "Q-table (closed loop)"}
    out = []
    tasks = {name: LeggedTask.minimal(c, body, evaluation_steps=n) for name, c in configs.items()}
    phys = physics_for(body)
    tasks["physics"] = LeggedTask(configs["minimal"], body, phys, evaluation_steps=n)
    for name, task in tasks.items():
        episode = task.greedy(subset, q)
        if name == "physics":
            legs = subset.states[[int(subset.next_state[a]) for a in episode.actions]] + 1
            run = continuous_run(phys, legs)
            metrics = _gait_metrics(run["poses"], n, run["stopped_at"])
        else:
            poses = np.asarray(episode.env)
            stopped = len(episode.actions) if episode.outcome == Outcome.PENALTY else None
            metrics = _gait_metrics(poses, n, stopped)
        out.append({**base, "evaluated_on": name, **metrics})
    return out


def _gait_metrics(poses: np.ndarray, n: int, stopped: int | None) -> dict[str, Any]:
    return {"distance_per_step": float(poses[-1, 0]) / n,
            "lateral_per_step": float(poses[-1, 1]) / n, "heading_deg": _heading_deg(poses),
            "stopped_at": int(stopped or 0)}


def transfer_table(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Mean distance per step and how many gaits walked all their steps, per (learned on,
    body, policy, evaluated on)."""
    groups: dict[tuple, list] = {}
    for r in rows:
        kind = "broken" if r["broken_legs"] else "intact"
        groups.setdefault((r["learned_on"], kind, r["policy"], r["evaluated_on"]), []).append(r)
    return [{"learned_on": k[0], "body": k[1], "policy": k[2], "evaluated_on": k[3],
             "gaits": len(v),
             "mean_distance_per_step": float(np.mean([r["distance_per_step"] for r in v])),
             "walked_all_steps": sum(1 for r in v if r["stopped_at"] == 0),
             "mean_abs_heading_deg": float(np.mean([abs(r["heading_deg"]) for r in v]))}
            for k, v in sorted(groups.items())]


def transfer_markdown(rows: list[dict[str, Any]], *, policy: str = "Q-table (closed loop)"
                      ) -> str:
    """The transfer rows of one ``policy`` as two Markdown tables, one column per run: the
    distance per step (the step it stopped at in brackets) and the heading after the
    episode; one row per (learned on, body, generation, evaluated on), for the generations
    every run of its kind (learned on, preset) recorded. A physics run also records every
    generation whose cache disagreed, which would give a row per run; those stay in
    ``transfer.csv``."""
    rows = [r for r in rows if r["policy"] == policy]
    runs = sorted({str(r["run"]) for r in rows})
    order = {"minimal": 0, "minimal_calibrated": 1, "physics": 2}

    def key(r: dict[str, Any]) -> tuple:
        return (r["learned_on"], r["preset"], r["broken_legs"], int(r["generation"]),
                r["evaluated_on"])

    kind_runs: dict[tuple, set[str]] = {}
    key_runs: dict[tuple, set[str]] = {}
    for r in rows:
        kind_runs.setdefault((r["learned_on"], r["preset"]), set()).add(str(r["run"]))
        key_runs.setdefault(key(r), set()).add(str(r["run"]))
    keys = sorted((k for k, have in key_runs.items() if have == kind_runs[k[:2]]),
                  key=lambda k: (order.get(k[0], 9), *k[1:4], order.get(k[4], 9)))
    cell = {(*key(r), str(r["run"])): r for r in rows}

    def table(fmt) -> list[str]:
        lines = ["| learned on | broken legs | generation | evaluated on | "
                 + " | ".join(runs) + " |",
                 "| --- | --- | --- | --- | " + " | ".join("---" for _ in runs) + " |"]
        for k in keys:
            vals = [fmt(cell[(*k, run)]) if (*k, run) in cell else "-" for run in runs]
            lines.append(f"| {k[0]} ({k[1]}) | {k[2] or 'none'} | {k[3]} | {k[4]} | "
                         + " | ".join(vals) + " |")
        return lines

    def distance(r: dict[str, Any]) -> str:
        stopped = int(r["stopped_at"])
        return f"{float(r['distance_per_step']):.3f}" + (f" ({stopped})" if stopped else "")

    return "\n".join([f"Greedy distance per step [m] (the step it stopped at), {policy}; the "
                      "generations every run of its kind recorded (all of them: "
                      "`transfer.csv`):", "",
                      *table(distance), "",
                      f"Heading after the episode [deg], {policy}:", "",
                      *table(lambda r: f"{float(r['heading_deg']):+.0f}"), ""])


def figures(rows: list[dict[str, Any]], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (out / "figures").mkdir(parents=True, exist_ok=True)
    both = [r for r in rows if not r["physics_tumbled"] and not r["minimal_tumbled"]]
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.3))
    for ax, (q, unit, scale) in zip(axes, (("dx", "m", 1.0), ("dy", "m", 1.0),
                                            ("dtheta", "deg", 180 / math.pi)), strict=True):
        for source in sorted({r["source"].split(":")[0] for r in both}):
            sel = [r for r in both if r["source"].split(":")[0] == source]
            ax.scatter([r[f"minimal_{q}"] * scale for r in sel],
                       [r[f"physics_{q}"] * scale for r in sel], s=8, alpha=0.6, label=source)
        lim = ax.get_xlim() + ax.get_ylim()
        lo, hi = min(lim), max(lim)
        ax.plot([lo, hi], [lo, hi], "k:", lw=1)
        ax.set_xlabel(f"minimal {q} [{unit}]")
        ax.set_ylabel(f"physics {q} [{unit}]")
    axes[0].legend()
    fig.suptitle("One step on both backends (steps that stand in both)")
    fig.tight_layout()
    fig.savefig(out / "figures" / "transitions.png", dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(7, 4))
    margins = np.array([r["minimal_support_margin"] for r in rows])
    tumbled = np.array([r["physics_tumbled"] for r in rows], dtype=bool)
    finite = np.isfinite(margins)
    bins = np.linspace(-0.16, 0.16, 33)
    ax.hist(np.clip(margins[finite & ~tumbled], -0.16, 0.16), bins, alpha=0.6,
            label="stands in physics")
    ax.hist(np.clip(margins[finite & tumbled], -0.16, 0.16), bins, alpha=0.6,
            label="tumbles in physics")
    ax.axvline(0.0, color="k", lw=1)
    ax.set_xlabel("minimal model's support margin after the step [m] (< 0: it tumbles)")
    ax.set_ylabel("transitions")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "figures" / "tumble_vs_margin.png", dpi=110)
    plt.close(fig)


def compare(args: argparse.Namespace) -> dict[str, Any]:
    from experiments.compare_models import simulate_in_chunks
    from qdsega.tasks.legged.physics import LeggedPhysics

    config = PRESETS["paper"].legged
    n = PRESETS["paper"].qdsega.max_steps_per_trial
    broken = parse_legs(args.broken_legs)
    episodes = recorded_episodes(args.runs)
    rng = np.random.default_rng(args.seed)
    pairs = []
    for body in dict.fromkeys([(), broken]):
        pairs += random_pairs(rng, args.random, body) + family_pairs(config, body, n)
    for ep in episodes:
        pairs += [(ep["body"], b, a, f"episode:{ep['run'].name}:gen{ep['generation']}")
                  for b, a in zip(ep["legs"][:-1], ep["legs"][1:], strict=True)]
    pairs = distinct(pairs)
    physics: dict[tuple, LeggedPhysics] = {}

    def physics_for(body):
        if body not in physics:
            physics[body] = LeggedPhysics(config, body, evaluation_steps=n)
        return physics[body]

    args.out.mkdir(parents=True, exist_ok=True)
    rows = simulate_in_chunks(pairs, lambda chunk: transition_rows(config, chunk, physics_for),
                              args.out, resume=args.resume, quiet=args.quiet)
    write_csv(args.out / "transitions.csv", rows)
    rows = typed(read_csv(args.out / "transitions.csv"))
    split = np.random.default_rng(args.seed + 1).permutation(len(rows))
    train = [rows[i] for i in split[: len(rows) // 2]]
    held_out = [rows[i] for i in split[len(rows) // 2:]]
    fit = fit_minimal(train)
    cal = calibrated(config, fit)
    summary: dict[str, Any] = {
        "robot": "legged", "transitions": len(rows),
        "sources": {s: sum(1 for r in rows if r["source"].split(":")[0] == s)
                    for s in ("random", "family", "episode")},
        "calibration": {"fit": fit, "trained_on": len(train), "held_out": len(held_out),
                        "held_out_before": errors(held_out, config),
                        "held_out_after": errors(held_out, cal)},
        "by_source": {s: errors([r for r in rows if r["source"].split(":")[0] == s], config)
                      for s in ("random", "family", "episode")},
        "tumble_rules": tumble_rules(rows),
    }
    if episodes:
        moved = transfer_rows(episodes, physics_for, {"minimal": config, "minimal_calibrated": cal})
        write_csv(args.out / "transfer.csv", moved)
        summary["transfer"] = transfer_table(moved)
        (args.out / "transfer.md").write_text(transfer_markdown(moved))
    figures(rows, args.out)
    return summary
