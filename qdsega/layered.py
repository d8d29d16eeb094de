"""The layered structure (paper 2.3): an upper agent and one lower agent per actuator.

The upper agent issues a desired state (an action); each lower agent drives its actuator
there and either reports *reached* or returns a penalty to the upper agent with a reason.
On a penalty the upper agent withdraws the action: the trial ends with the penalty and the
next trial starts from the initial state (2.4).

The compiled trial loop speaks in small integers, defined here once:

* ``Outcome`` of one upper-agent step (what ended the step, or ``CONTINUE``);
* ``LowerAgentReason`` of a lower agent's report.

Robots supply the lower agents: ideal stepping motors in the minimal models (they can
only fail on a target outside the joint's range), MuJoCo position actuators in physics.
"""

from __future__ import annotations

from enum import IntEnum


class Outcome(IntEnum):
    """How one upper-agent step ended; all but CONTINUE end the trial."""

    CONTINUE = 0
    GOAL = 1  # task solved (arm tip in the goal)
    PENALTY = 2  # task penalty: the arm touched the obstacle, the robot tumbled
    LOWER_AGENT_PENALTY = 3  # a lower agent could not realise its desired state
    STEP_LIMIT = 4  # not returned by a step: the trial ran out of steps
    MISSING = -1  # not an outcome: the task has not computed this transition yet


class LowerAgentReason(IntEnum):
    """Why a lower agent did or did not realise its desired state."""

    REACHED = 0
    OUT_OF_RANGE = 1  # the desired state lies outside the actuator's range
    TIMEOUT = 2  # not within tolerance (and at rest) before the timeout: blocked, too slow
    SATURATED = 3  # the actuator sat at its force limit without getting there
    DIVERGED = 4  # the simulation went non-finite


# The same codes as plain module-level ints, which numba compiles in as constants: the
# kernels import these rather than each defining its own.
CONTINUE = int(Outcome.CONTINUE)
GOAL = int(Outcome.GOAL)
PENALTY = int(Outcome.PENALTY)
LOWER_AGENT_PENALTY = int(Outcome.LOWER_AGENT_PENALTY)
STEP_LIMIT = int(Outcome.STEP_LIMIT)
MISSING = int(Outcome.MISSING)
REACHED = int(LowerAgentReason.REACHED)
OUT_OF_RANGE = int(LowerAgentReason.OUT_OF_RANGE)
