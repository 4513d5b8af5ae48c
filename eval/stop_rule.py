"""The robot's stop, the success rule that needs it, and the columns and captions that record it.

Anderson et al. 2018 ("On Evaluation of Embodied Navigation Agents") count a success when the agent *stops*
within the radius of the goal, and the LoGoPlanner paper's NE is the distance between the robot's final stopping
position and the goal. The benchmark's default success rule, ``NavSettings.success_rule = "stop"``, follows them:

- **the stop** (:class:`StopRule`, per step): the robot stops when its planner returns
  :attr:`planners.base.PlanStatus.REACHED` (``"reached"``; the loop then commands ``(0, 0)`` for that step; in
  :class:`eval.gym_env.NavEnv` the agent's stop action), or when the commanded speeds ``|v| < standstill_v``
  and ``|w| < standstill_w`` have held for ``standstill_steps`` consecutive steps (``"standstill"``; 0.02 m/s,
  0.05 rad/s, 10 steps: :class:`eval.closed_loop.NavSettings`);
- the episode runs until that stop, a collision, stuck or the timeout (:func:`eval.nav_metrics.judge`); at the
  stop it is a ``"success"`` when the true position is within the success radius with the goal in sight, else
  ``"stopped"`` (a failure); an episode that starts inside the region must still stop there;
- ``"oracle-stop"`` keeps the rule before the stop for comparison: the episode ends as a success at the first
  step the true position is in the region with the goal in sight (the planner's own stop ends nothing).

The row records the stop (:func:`stop_fields`) and the final plan's horizon (:func:`plan_horizon`); every table
names the rule of its rows (:func:`rule_caption`, :func:`settings_caption`). The rule is a
:class:`~eval.closed_loop.NavSettings` field, so it is part of every episode's resume key and of the settings
stamp of an output folder: rows of the two rules never mix.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from eval.nav_settings import SUCCESS_RULES

if TYPE_CHECKING:
    from eval.nav_settings import NavSettings

__all__ = ["SUCCESS_RULES", "SR_05_RADIUS", "STOP_REASONS", "StopRule", "plan_horizon", "stop_fields",
           "rule_caption", "settings_caption"]

SR_05_RADIUS = 0.5
"""The radius of the second success rate, ``sr_05`` (metres), judged at the same stop as ``sr``."""

STOP_REASONS = ("reached", "standstill", "oracle")
"""A row's ``stop_reason``: the robot declared the stop (its planner's REACHED, the env's stop action), stood
still, or (the oracle-stop rule's success) the benchmark stopped it in the region."""


class StopRule:
    """The robot's stop, step by step (one per episode): :meth:`update` with each step's commanded ``(v, w)``
    and whether the robot declared a stop (its planner's ``REACHED``, the env's stop action).

    Returns ``"reached"`` at a declared stop, ``"standstill"`` once ``|v| < s.standstill_v`` and
    ``|w| < s.standstill_w`` have held for ``s.standstill_steps`` consecutive steps, else None. Only the
    ``"stop"`` success rule ends an episode at a stop (:func:`eval.nav_metrics.judge`)."""

    def __init__(self, s: NavSettings) -> None:
        self.s = s
        self.still = 0  # consecutive steps of standstill so far

    def update(self, v: float, w: float, declared: bool = False) -> str | None:
        s = self.s
        self.still = self.still + 1 if abs(v) < s.standstill_v and abs(w) < s.standstill_w else 0
        if declared:
            return "reached"
        return "standstill" if self.still >= s.standstill_steps else None


def plan_horizon(waypoints: np.ndarray) -> float:
    """The metres of path a plan covers: from the robot (the origin of the current chassis frame) to its first
    waypoint and on through the others (the pure-pursuit controller's "remaining" length)."""
    xy = np.asarray(waypoints, dtype=np.float64).reshape(-1, 3)[:, :2]
    return float(np.hypot(*xy[0]) + np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())


def stop_fields(outcome: str, stop: str | None, pose: np.ndarray, steps: int, goal: np.ndarray,
                s: NavSettings) -> dict[str, Any]:
    """The stop columns of an episode row (:mod:`eval.nav_metrics`) for its outcome, the stop that ended it (this step's
    :meth:`StopRule.update`; ignored unless the stop rule's outcome came from it), its final true pose and step
    count: ``stopped``, ``stop_reason``, ``stop_x``, ``stop_y``, ``stop_step``, ``success_05``."""
    if s.success_rule == "stop":
        reason = stop if outcome in ("success", "stopped") else None
    else:
        reason = "oracle" if outcome == "success" else None
    at = reason is not None
    p = np.asarray(pose, dtype=np.float64)
    near = math.hypot(*(p[:2] - np.asarray(goal, dtype=np.float64)[:2])) <= SR_05_RADIUS
    return {"stopped": at, "stop_reason": reason, "stop_x": float(p[0]) if at else None,
            "stop_y": float(p[1]) if at else None, "stop_step": int(steps) if at else None,
            "success_05": outcome == "success" and near}



_RULE_TEXT = {
    "stop": "`stop`: a success when the robot stops (its planner's REACHED, or a standstill) within the success "
            "radius with the goal in sight; NE at the stop; SR@0.5m at the same stop within 0.5 m",
    "oracle-stop": "`oracle-stop`: a success at the first step the true position is within the success radius "
                   "with the goal in sight, the benchmark stopping the robot there (the old rule, for comparison)",
}


def rule_caption(summary: Sequence[dict[str, Any]]) -> str:
    """``"success rule <rule>: <what it means>"`` for the rules of the summary rows (their ``success_rule``)."""
    rules = sorted({str(x) for r in summary for x in str(r.get("success_rule") or "").split(", ") if x})
    if not rules:
        return "success rule: not recorded"
    return "success rule " + "; ".join(_RULE_TEXT.get(r, f"`{r}`") for r in rules)


def settings_caption(s: NavSettings) -> str:
    """The success rule of the closed-loop settings in one sentence, with its numbers (for ``table.md``)."""
    if s.success_rule == "oracle-stop":
        return (f"success rule `oracle-stop` (the old rule, for comparison): a success at the first step the true "
                f"position is within {s.success_radius:g} m of the goal with the goal in sight")
    return (f"success rule `stop`: a success when the robot stops (its planner's REACHED, or |v| < "
            f"{s.standstill_v:g} m/s and |w| < {s.standstill_w:g} rad/s for {s.standstill_steps} steps) within "
            f"{s.success_radius:g} m of the goal with the goal in sight; NE at the stop; SR@0.5m: the same stop "
            f"within {SR_05_RADIUS:g} m")
