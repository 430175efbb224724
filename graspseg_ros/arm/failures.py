"""Why a pick or a motion failed: the reasons (the values of ``ExecuteGrasp.Result.REASON_*``) and the exception
that carries one out of a stage."""
from __future__ import annotations

REASON_NONE = ""
REASON_NO_IK = "no_ik"
REASON_UNREACHABLE = "unreachable"
REASON_COLLISION = "collision_on_approach"
REASON_EMPTY_GRASP = "empty_grasp"
REASON_SLIP = "slip_while_carrying"
REASON_TIMEOUT = "timeout"
REASON_INVALID_GOAL = "invalid_goal"
REASON_STUCK_IN_HAND = "stuck_in_hand"  # the object reached the bin but stays on the open fingers
REASON_CANCELED = "canceled"  # the caller canceled the goal: the arm stopped where it was, the jaws held

REASONS = (REASON_NONE, REASON_NO_IK, REASON_UNREACHABLE, REASON_COLLISION, REASON_EMPTY_GRASP, REASON_SLIP,
           REASON_TIMEOUT, REASON_INVALID_GOAL, REASON_STUCK_IN_HAND, REASON_CANCELED)


class StageFailure(Exception):
    """A stage that cannot go on: ``reason`` (one of `REASONS`) and the message."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason
