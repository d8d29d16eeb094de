"""The paper's claims as tests of one run: how its words are read (``ClaimReading``), the
rows of an arm seed and of a legged run, and the claims and means the report tabulates."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from experiments import legged_sweep
from qdsega.io import read_csv, read_json
from qdsega.rundir import CONFIG, METRICS, SUMMARY


@dataclass(frozen=True)
class ClaimReading:
    """How the report reads the paper's words as a test of one run; each number once."""

    #: "positive again after a few generations" (goal change): it starts within this many
    #: generations of the change (issue 11's bar: a median recovery by generation 35)
    few_generations: int = 5
    #: "positive again" = this many generations in a row (one can be a lucky generation)
    in_a_row: int = 3
    #: the legged ratios are means over this many generations (issue 13's windows 91-100
    #: and 191-200: one greedy trial is noisy)
    window: int = legged_sweep.WINDOW
    #: "almost optimal" / "optimal": at least this share of the body's optimum (issue 13)
    near_optimal: float = legged_sweep.BAR_RATIO
    #: "straight": the lateral drift at most this share of the forward progress (issue 13)
    straight: float = legged_sweep.BAR_DRIFT


READING = ClaimReading()


# -- rows of runs --------------------------------------------------------------------------

def _gains(path: Path) -> dict[int, float]:
    return {int(r["generation"]): float(r["gain"]) for r in read_csv(path / METRICS)}


def again_at(gains: dict[int, float], before: int, in_a_row: int) -> int | None:
    """The first generation after the change that starts ``in_a_row`` positive gains."""
    for g in sorted(k for k in gains if k > before):
        if all(gains.get(g + i, -math.inf) > 0 for i in range(in_a_row)):
            return g
    return None


def arm_row(goal: Path, orbit: Path, reading: ClaimReading = READING) -> dict[str, Any]:
    """One seed of the arm (both cases): the gains at the generations the paper discusses,
    the generation the goal change is positive again, and its claims (None: not decided,
    e.g. the normal task not learned or the other case unfinished)."""
    before = int(read_json(goal / CONFIG)["experiment_config"]["generations_before"])
    g = _gains(goal)
    o = _gains(orbit) if (orbit / SUMMARY).exists() else {}
    learned = g[before] > 0
    dropped = learned and g.get(before + 1, math.inf) < 0
    again = again_at(g, before, reading.in_a_row) if dropped else None
    row = {"gain_before": g[before], "goal_gain_after": g.get(before + 1, math.nan),
           "orbit_gain_after": o.get(before + 1, math.nan),
           "goal_gain_end": g[max(g)], "orbit_gain_end": o[max(o)] if o else math.nan,
           "again_at": again if again is not None else "",
           "learned": learned,
           "orbit_stays_positive": (o[before + 1] > 0) if learned and o else None,
           "goal_turns_negative": (g[before + 1] < 0) if learned else None,
           # positive *again*: decided where it was learned and turned negative
           "goal_positive_again": (again is not None
                                   and again <= before + reading.few_generations)
           if dropped else None}
    return row


def _decided(value: float, holds: bool) -> bool | None:
    """A claim on a ratio: not decided where the ratio is NaN."""
    return bool(holds) if math.isfinite(value) else None


def legged_row(path: Path, reading: ClaimReading = READING) -> dict[str, Any]:
    """One legged run: the windowed ratios (distance per step / the body's optimum), the
    drift and tumble at the end, legs 2 and 8, and its claims."""
    config = read_json(path / CONFIG)
    before = int(config["experiment_config"]["generations_before"])
    raw = legged_sweep.summarise_run(path, config["preset"]["name"], int(config["seed"]),
                                     policy=False, window=reading.window)
    rows = read_csv(path / METRICS)
    last = int(rows[-1]["generation"])
    w_before, w_after = min(reading.window, before), min(reading.window, last - before)
    ratio_before = raw[f"ratio_{before - w_before + 1}_{before}"]
    ratio_first = raw[f"ratio_{before + 1}"]
    ratio_after = raw[f"ratio_{last - w_after + 1}_{last}"]
    drift = raw[f"drift_{last}"]
    tumbled = float(rows[-1].get("greedy_tumbled", "nan") or "nan")
    leg2, leg8, others = raw["drives_leg2"], raw["drives_leg8"], raw["drives_others_mean"]
    straight = bool(drift <= reading.straight)
    return {"ratio_before": ratio_before, "ratio_first_after": ratio_first,
            "ratio_after": ratio_after, "drift": drift, "greedy_tumbled": tumbled,
            "heading_end": raw[f"heading_{last}"], "drivers_left": raw["drivers_left"],
            "drivers_right": raw["drivers_right"], "steps_driving": raw["steps_driving"],
            "path_ratio": raw["path_ratio"], "return_ratio": raw["return_ratio"],
            "drives_leg2": leg2, "drives_leg8": leg8, "drives_others_mean": others,
            "near_optimal_intact": _decided(ratio_before, ratio_before >= reading.near_optimal),
            "moves_broken": _decided(ratio_first, ratio_first > 0),
            "near_optimal_broken": _decided(ratio_after, ratio_after >= reading.near_optimal),
            # no forward progress makes the drift NaN: that walk is not straight
            "straight": straight,
            # the paper's sentence is one claim: "straight with optimal speed"; a ratio
            # above the straight reference can come from turning (README, issue 12)
            "optimal_and_straight": _decided(ratio_after, straight
                                             and ratio_after >= reading.near_optimal),
            "no_tumble": tumbled == 0 if math.isfinite(tumbled) else None,
            "legs_2_8_leave": bool(leg2 < others and leg8 < others)}


@dataclass(frozen=True)
class Claim:
    robot: str
    text: str  # the paper's claim as this report tests it
    key: str  # the row's boolean


def claims(reading: ClaimReading = READING) -> list[Claim]:
    r = reading
    return [
        Claim("arm", "normal task learned by the change (gain > 0 at generation 30)",
              "learned"),
        Claim("arm", "orbit change: the gain of generation 31 stays positive (of learned)",
              "orbit_stays_positive"),
        Claim("arm", "goal change: the gain of generation 31 turns negative (of learned)",
              "goal_turns_negative"),
        Claim("arm", f"goal change: positive again ({r.in_a_row} in a row) within "
                     f"{r.few_generations} generations (of learned that turned negative)",
              "goal_positive_again"),
        Claim("legged", f"generation 100: almost optimal (ratio >= {r.near_optimal}, mean of "
                        f"the last {r.window} intact generations)", "near_optimal_intact"),
        Claim("legged", "generation 101: moves with the broken body (ratio > 0)",
              "moves_broken"),
        Claim("legged", f"generation 200: optimal for the broken body (ratio >= "
                        f"{r.near_optimal}, mean of the last {r.window})",
              "near_optimal_broken"),
        Claim("legged", f"generation 200: straight (drift <= {r.straight} of the progress)",
              "straight"),
        Claim("legged", "generation 200: straight with optimal speed (both rows above in "
                        "the same seed: the paper's sentence)", "optimal_and_straight"),
        Claim("legged", "generation 200: the greedy trial does not tumble", "no_tumble"),
        Claim("legged", "legs 2 and 8 leave the cycle (fewer drives than the other working "
                        "legs' mean)", "legs_2_8_leave"),
    ]


#: the means the claims table gives beside the counts: (robot, label, row key, where)
MEANS: list[tuple[str, str, str, Callable[[dict], bool]]] = [
    ("arm", "gain at generation 30", "gain_before", lambda r: True),
    ("arm", "generation positive again after the goal change (where it is)", "again_at",
     lambda r: r["again_at"] != ""),  # only set where it turned negative
    ("legged", "ratio, last intact generations", "ratio_before", lambda r: True),
    ("legged", "ratio, last generations with the broken body", "ratio_after", lambda r: True),
    ("legged", "drift at the end", "drift", lambda r: math.isfinite(r["drift"])),
]
