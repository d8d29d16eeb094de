"""Configuration of the 12-legged robot task (paper 3.2): the paper's numbers, our choices.

Legs are numbered 1-12: odd on the left, even on the right, front to back (the paper's
text puts legs 1 and 3 on the left and 2 and 8 on the right). Leg ``i`` sits in pair
``(i - 1) // 2`` (0 = front). Body frame: +x forward (toward the light), +y left.
Leg states (the genes' symbols 0-3 are states 1-4):

    1 forward + down    2 back + down    3 forward + up    4 back + up
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal

from qdsega.config import choice

N_LEGS = 12
FORWARD_DOWN, BACK_DOWN, FORWARD_UP, BACK_UP = 1, 2, 3, 4


def leg_side(leg: int) -> str:
    """'left' for odd legs, 'right' for even ones (1-based numbering)."""
    return "left" if leg % 2 == 1 else "right"


def leg_pair(leg: int) -> int:
    """0 for the front pair (legs 1, 2) .. 5 for the back pair (legs 11, 12)."""
    return (leg - 1) // 2


def parse_legs(text: str) -> tuple[int, ...]:
    """``"1,3"`` -> ``(1, 3)``; raises ValueError on anything but distinct legs 1-12."""
    if text.strip() == "":
        return ()
    try:
        legs = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"legs must be comma-separated numbers 1-{N_LEGS}, got {text!r}") from None
    bad = [leg for leg in legs if not 1 <= leg <= N_LEGS]
    if bad:
        raise ValueError(f"no such leg {bad[0]}: legs are numbered 1-{N_LEGS}")
    if len(set(legs)) != len(legs):
        raise ValueError(f"a leg is named twice in {text!r}")
    return tuple(sorted(legs))


@dataclass(frozen=True)
class LeggedConfig:
    """Svinin's minimal model (7)-(16), reward (17), body geometry and tumbling."""

    u: float = choice(1.0, "drive of one leg in (7): the unit of force")
    v: float = choice(1.0, "resistance of one standing leg in (8): a foot that stays put "
                      "holds as much as a stepping foot pushes")
    c_u: float = choice(
        0.015, "metres per unit force in (12): in the intact optimal gait 4 legs drive each "
        "step (F = 4), and the body then moves one foot stroke (2 x swing = 0.06 m), as a "
        "rigid stance would")
    c_theta: float = choice(
        0.1, "radians per unit moment in (13): 2 c_u / track width (0.30 m), so the feet of a "
        "side that pushes move that side by 2 c_u F^side, as in a differential drive")
    pair_spacing: float = choice(0.10, "distance between neighbouring leg pairs [m]")
    foot_lateral: float = choice(0.15, "|y| of every foot [m]: track width 0.30 m")
    swing: float = choice(0.03, "foot ahead (states 1, 3) or behind (2, 4) its hip [m]")
    stability_margin: float = choice(
        0.0, "the centre of gravity must lie strictly inside the support polygon (by this "
        "much [m]); fewer than 3 non-collinear feet hold nothing")
    light_distance: float = choice(100.0, "the light on +x [m]: 'far enough' that its "
                                   "bearing barely changes within a trial")
    tumble_penalty: float = choice(-100.0, "paper: -100 and the trial ends", paper=True)
    reward_scale: float = choice(100.0, "paper: 100 (d(t-1) - d(t)) in (17)", paper=True)
    lateral_weight: float = choice(1.0, "paper: - |y(t) - y(t-1)| in (17), weight 1",
                                   paper=True)
    turn_weight: float = choice(
        0.0, "paper: (17) has no turn term; a variant adds - w |theta(t) - theta(t-1)| "
        "[rad] (issue 12): a step's turn depends on (leg state, action) alone, so the learner "
        "sees it in every heading state, where the lateral term grows only with the heading",
        paper=True)
    heading_weight: float = choice(
        0.0, "paper: (17) has no heading term; a variant adds - w (|theta(t)| - |theta(t-1)|) "
        "[rad], the heading wrapped to [-pi, pi): a trial's plain sum of it is - w |theta(end)|; "
        "in the discounted return it is Ng, Harada and Russell's (1999) policy-invariant "
        "shaping plus - (1 - gamma) w |theta(t)| a step, a charge on the heading itself, so a "
        "wobble out and back costs (1 - gamma) w its angle, where the turn term charges 2 w "
        "(every MuJoCo step turns a little either way; issue 12)",
        paper=True)
    initial_leg_state: int = choice(FORWARD_DOWN, "every leg forward and down at the start "
                                    "of a trial: a stable stance, ready to drive")
    heading_bins_deg: tuple[float, ...] = choice(
        (-45.0, -15.0, 15.0, 45.0), "paper: 'from -45 to 45 deg each 30 deg' (angles of the "
        "light's bearing, one exterior state each; heading_states says how they are read)",
        paper=True)
    heading_states: Literal["outside", "centred"] = choice(
        "outside", "how the exterior states read heading_bins_deg (one state per angle): "
        "'outside' = a state between each two neighbouring boundaries and the last for both "
        "sides beyond them (the paper's four: [-45, -15), [-15, 15), [15, 45), |b| >= 45; "
        "the presets paper, selective, elitist); 'centred' = states centred on the angles, "
        "bounded at their midpoints (the paper's four: -30, 0, 30) and open beyond: each side of "
        "straight ahead is a state, and a robot turned far still knows which way")

    def __post_init__(self) -> None:
        if self.heading_states not in ("outside", "centred"):
            raise ValueError(f"heading_states must be 'outside' or 'centred', got "
                             f"{self.heading_states!r}")
        if not (math.isfinite(self.turn_weight) and self.turn_weight >= 0.0):
            raise ValueError(f"turn_weight must be a finite number >= 0, got {self.turn_weight}")
        if not (math.isfinite(self.heading_weight) and self.heading_weight >= 0.0):
            raise ValueError(f"heading_weight must be a finite number >= 0, got "
                             f"{self.heading_weight}")
        if self.u <= 0 or self.v < 0 or self.c_u <= 0 or self.c_theta < 0:
            raise ValueError("u, c_u must be > 0 and v, c_theta >= 0")
        if self.initial_leg_state not in (1, 2, 3, 4):
            raise ValueError(f"initial_leg_state must be 1-4, got {self.initial_leg_state}")
        bins = self.heading_bins_deg
        if len(bins) < 2 or any(b >= c for b, c in zip(bins, bins[1:], strict=False)):
            raise ValueError("heading_bins_deg must be at least 2 increasing angles")

    @property
    def n_exterior(self) -> int:
        return len(self.heading_bins_deg)


@dataclass(frozen=True)
class LeggedPhysicsConfig:
    """The lower agents' rule, the tumble rule and the transition cache."""

    lift_deg: float = choice(20.0, "lift of an up leg: its foot 3.9 cm clear of the floor "
                             "(README); a rolling body lands on it only past ~13 deg")
    lift_time_s: float = choice(0.10, "ramp time of the lift phase")
    swing_time_s: float = choice(0.20, "ramp time of the swing phase: a 35 deg turn, a 6 cm "
                                 "stroke, at ~0.3 m/s")
    lower_time_s: float = choice(0.10, "ramp time of the lower phase")
    still_step_order: Literal["lift_first", "support_first"] = choice(
        "support_first", "a step in which no planted leg swings moves the body nowhere: its "
        "feet land before others lift, so it always stands on the stance before or after it "
        "(lift_first: lift, swing, lower as in a drive; then a side of 4 working legs in 3 "
        "phase groups has no foot down in some step, and no gait of legs 1, 3 broken stands)")
    tolerance_deg: float = choice(2.0, "a joint has arrived within 2 deg of its target (a lift "
                                  "servo sags ~1 deg under a 10 N foot, README)")
    velocity_tolerance: float = choice(0.2, "... and turns slower than 0.2 rad/s")
    body_speed_tolerance: float = choice(0.02, "... and the torso moves slower than 2 cm/s: "
                                         "the robot stands (quasi-static; 1 cm/s cost 40 % "
                                         "more settling for the same gaits)")
    settle_timeout_s: float = choice(0.5, "time after the ramps for every joint to arrive, "
                                     "else the lower agents return the penalty")
    first_settle_s: float = choice(0.10, "the first stage of a batch runs this long past its "
                                   "ramps (measured arrival <= 0.104 s after them); a late "
                                   "step continues to the timeout")
    rest_settle_s: float = choice(0.3, "a stance settles this long from a 1 mm drop before "
                                  "its steps are simulated")
    saturation_fraction: float = choice(0.99, "a servo at >= 99 % of its force range counts "
                                        "as saturated when a step fails")
    load_threshold_n: float = choice(0.5, "a foot is in the support polygon while its floor "
                                     "contacts carry >= 0.5 N (1.5 % of the 32.6 N weight)")
    touch_clearance_m: float = choice(
        0.006, "a foot held down whose centre is within 6 mm of its radius above the floor "
        "is in the polygon, loaded or not: the body reaches it before it tilts 2.5 deg (0.15 m "
        "x tan 2.5 deg = 6.5 mm); a driving foot's force flickers 0-10 N from one step to the "
        "next, and after a walk lift errors of up to 1.5 deg leave held-down feet a few mm up "
        "(2 mm: a learned step's verdict hung on that, issue 12); lifted, a foot is 39 mm clear")
    cached_touch_clearance_m: float | None = choice(
        None, "a cached step (and whether the settled stance it starts from falls) reads feet "
        "on the floor within this band; None: touch_clearance_m, the continuous run's (a "
        "variant narrows it: the start a previous step leaves moves a learned step's tilt by "
        "up to 0.56 deg, 1.5 mm at a foot 0.15 m out, and a step at the band's edge then "
        "stands from a settled stance and falls from the last step's end; issue 12)")
    cached_starts: Literal["settled", "settled_and_arrived"] = choice(
        "settled", "where a cached step starts: its stance settled ('settled'), or, for a step "
        "that stands from there, also where one step from the initial stance into that stance "
        "left the robot, a tumble or failure there being the verdict, the displacement the "
        "settled start's ('settled_and_arrived', a variant: on the "
        "recorded greedy gaits of three physics runs each of the 9 continuous tumbles the "
        "cache missed stood from the settled stance and fell from the last step's end and "
        "from the arrived start, and 13 of 463 steps that stand were called tumbles; issue 12)")
    support_margin: float = choice(0.0, "the COM may come as close as this to the polygon's "
                                   "edge [m]")
    tumble_persist_s: float = choice(
        0.05, "the COM outside the polygon this long (12 steps of 4 ms), net of the steps "
        "back inside since, is a tumble: a real fall lasts, a flickering light foot does not")
    max_tilt_deg: float = choice(
        4.0, "a torso tilted past 4 deg has tipped over: of 395 random steps the 364 that "
        "stand tilt < 4 deg (95 % < 1), those that fall 3-10; learned steps that tip 5.7-6.8 "
        "deg and are caught by a foot stood or fell by where the last step left the robot "
        "(issue 12; 10 deg before, where a lifted foot touches at ~13)")
    cached_tumble_persist_s: float = choice(
        0.024, "a cached step (what learning meets) tumbles sooner than a continuous run: 6 "
        "steps of 4 ms, so that one whose count from a settled stance passes stays within the "
        "12 from where a previous step left the robot (learned gaits: the start moves the "
        "count by up to 6 steps, 4 in 99 %; issue 12)")
    cached_max_tilt_deg: float = choice(
        2.5, "... and tilts less: the start moves a step's tilt by 0.2 deg at most (learned "
        "gaits), a cached step that tips 2.5 deg is a tumble, a continuous one at 4")
    broken_fold_deg: float = choice(60.0, "a broken leg is folded up this far: out of the way")
    lower_agent_penalty: float = choice(-100.0, "a step the lower agents cannot finish ends "
                                        "the trial like a tumble")
    nthread: int = choice(2, "threads a batch of steps runs on: the machine's 2 cores")
    reference_search_physics: int = choice(
        128, "the search's candidates run in MuJoCo on cached steps, best screened first "
        "(search.search_reference): 128 of legs 1, 3's 86 k all stand")
    reference_search_continuous: int = choice(
        16, "... of which the farthest this many are run continuously (as the family's 4)")
    reference_climb_iterations: int = choice(
        100, "at most this many improving moves from each start of the reference's hill "
        "climb over periodic gaits (search.climb_reference): the six bodies measured stop "
        "after 4-11")
    reference_climb_continuous: int = choice(
        16, "the farthest this many gaits the climb met on cached steps are run "
        "continuously; the reference is the farthest there")
    batch_limit: int = choice(
        256, "steps simulated in one batch at most: a step holds its rows (~0.2 MB) until "
        "its batch ends, and the reference climb asks for thousands at once (the intact "
        "body's references peaked at 529 MB, 197 MB of it the process)")
    check_every_steps: int = choice(
        25, "with compiled_checks off: physics steps (100 ms) between checks of whether a "
        "step's verdict is known, during the ramps: half the learning's new steps fall, most "
        "within 80 ms; a check costs about 1.1-1.5 physics steps' time. Results depend on no "
        "check setting (tested)")
    first_check_steps: int = choice(
        19, "... but the first check comes after 19: half the learned steps that tumble have "
        "by then (straight seed 0's first 3 generations: 2426 tumbles, rows 14-19-90 at the "
        "minimum, median, 90th percentile; the cached count is 6 rows)")
    arrival_check_after_steps: int = choice(
        16, "from 16 physics steps past the ramps' end the check comes every "
        "arrival_check_every_steps: the same generations' 1778 arrivals came 15-19-21 "
        "steps after the ramps (10th, 50th, 90th percentile)")
    arrival_check_every_steps: int = choice(
        3, "... every 3 steps: on those 4204 steps this schedule simulates 7.1 % fewer rows "
        "for 28 % more checks (a check ~1.1 physics steps' time), 0.946 of the cost of "
        "checks every 25 (0.957 at 2 steps' time; an offline sum over their verdict rows)")
    simulate_ahead: bool = choice(
        True, "when the trials stop at a missing step, guess its verdict, run a copy of the "
        "loop to its next stop (look_ahead: its next few) and simulate those steps in the "
        "same batch on the two threads (qlearning.run_trials): the same results (tested); "
        "at one stop ahead 33 % less generation time in selective seed 2's first 5 "
        "generations alone, 1.5 % more physics steps (2026-12-22)")
    look_ahead: int = choice(
        6, "with simulate_ahead, how many of the trials' next stops a copy of the loop finds "
        "and guesses, all simulated in one batch (qlearning.run_trials), each thread taking the "
        "next step when free: straight seed 0's first 6 generations, alternated, took 0.92 "
        "of the time at 3 (2.1 % more physics steps; 10: no faster) with the compiled "
        "checks (README); under the Python checks 3 had beaten 1 and 5")
    compiled_checks: bool = choice(
        True, "each step is stepped and judged row by row in one compiled loop that holds no "
        "GIL (TransitionSimulator.simulate): the same rows and verdicts as the checks in "
        "Python every check_every_steps (tested on random steps), with no row simulated past "
        "the verdict and no rollout call or Python check per chunk; False: those checks (the "
        "arm's way). Where the Python checks' verdict hung on their schedule (a tumble and a "
        "physics failure within one check, or a warning that does not reset the state at a "
        "chunk's last row), the compiled one is that of a check every row")
    ahead_tumble_margin_m: float = choice(
        0.01, "the guess: a step whose support margin (search.support_margins) is below "
        "this tumbles, else it stands still: right for 95.6 % of the 3912 steps the first "
        "two generations of selective seed 1 asked for (0 m: 92.7 %, 20 mm: 95.3 %)")

    def __post_init__(self) -> None:
        if self.still_step_order not in ("lift_first", "support_first"):
            raise ValueError(f"still_step_order must be 'lift_first' or 'support_first', got "
                             f"{self.still_step_order!r}")
        cached = self.cached_touch_clearance_m
        if cached is not None and not 0.0 <= cached <= self.touch_clearance_m:
            raise ValueError(f"cached_touch_clearance_m must be in [0, touch_clearance_m = "
                             f"{self.touch_clearance_m}] (the cached rule is the stricter), "
                             f"got {self.cached_touch_clearance_m}")
        if self.cached_starts not in ("settled", "settled_and_arrived"):
            raise ValueError(f"cached_starts must be 'settled' or 'settled_and_arrived', got "
                             f"{self.cached_starts!r}")
        if min(self.lift_time_s, self.swing_time_s, self.lower_time_s) <= 0:
            raise ValueError("phase times must be > 0")
        if min(self.tolerance_deg, self.settle_timeout_s, self.rest_settle_s,
               self.first_settle_s) <= 0:
            raise ValueError("tolerances, settling times and the timeout must be > 0")
        for name in ("nthread", "check_every_steps", "first_check_steps",
                     "arrival_check_after_steps", "arrival_check_every_steps", "look_ahead",
                     "batch_limit"):
            least = 0 if name == "arrival_check_after_steps" else 1
            if getattr(self, name) < least:
                raise ValueError(f"{name} must be >= {least}, got {getattr(self, name)}")


#: settings added after runs were begun, at the value every run before them had (the
#: behaviour they add off), so that such a run still resumes and a sweep still keeps it
#: (``runner.Run.added_later``); literal, not read from the defaults, which may change
ADDED_LATER: Mapping[str, object] = MappingProxyType({
    "legged.heading_weight": 0.0,  # 2026-12-24: no heading term
    "physics.cached_touch_clearance_m": None,  # 2026-12-24: the continuous run's band
    "physics.cached_starts": "settled",  # 2026-12-24 (fifth session): the settled start alone
})

#: the physics section's fields that change how fast a result comes, never the result (each
#: tested: a step's batch and threads, the check interval, the steps simulated ahead), but
#: for the verdicts that hung on the Python checks' schedule (``compiled_checks``)
SPEED_ONLY_PHYSICS = ("nthread", "check_every_steps", "first_check_steps",
                      "arrival_check_after_steps", "arrival_check_every_steps", "simulate_ahead",
                      "look_ahead", "ahead_tumble_margin_m", "batch_limit", "compiled_checks")
