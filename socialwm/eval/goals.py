"""The four goal settings (paper Table "goal settings"), the one registry every part reads: the
stages that run them, the planner's task cost, the episode runner, the ablations and the report.

- final_position / position_subgoal: the goal is a position; the task cost is the distance of the
  integrated pose to the goal / to the next topological-memory node (eq. 9);
- final_image / image_subgoal: the goal is an image rendered at the goal / at each node; the task
  cost is the latent cosine distance of the imagined future to it (eq. 10).
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class GoalSetting:
    """name: artifacts/<p>/eval/<name>/ and `make eval GOAL=<name>`; label: the paper's row name;
    target: 'position' or 'image'; subgoals: the robot heads for the next node of the topological
    memory along the route instead of the final goal; stage: the stage that evaluates it."""

    name: str
    label: str
    target: str
    subgoals: bool
    stage: str


# in the paper's table order
SETTINGS = (
    GoalSetting("final_image", "Final Image", "image", False, "eval_image"),
    GoalSetting("image_subgoal", "Image Subgoal", "image", True, "eval_image"),
    GoalSetting("final_position", "Final Position", "position", False, "eval_position"),
    GoalSetting("position_subgoal", "Position Subgoal", "position", True, "eval_position"),
)
BY_NAME = {g.name: g for g in SETTINGS}
GOALS = tuple(BY_NAME)
IMAGE_GOALS = tuple(g.name for g in SETTINGS if g.target == "image")
POSITION_GOALS = tuple(g.name for g in SETTINGS if g.target == "position")
SUBGOAL_GOALS = tuple(g.name for g in SETTINGS if g.subgoals)


def stage_goals(stage: str) -> tuple[str, ...]:
    """The goal settings a stage evaluates, e.g. 'eval_image' -> ('final_image', 'image_subgoal')."""
    return tuple(g.name for g in SETTINGS if g.stage == stage)
