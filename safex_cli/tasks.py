"""The tasks with a short name, in one place: Gymnasium id, step cap and whether the paper ran
it, in the order of the paper's Table 1 (which the report keeps; an added task comes after).
No imports: help texts read it without loading Gymnasium. Any other registered Gymnasium id
with Box spaces runs too, with its registered step limit (``envs.episode_cap``)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class TaskSpec:
    env_id: str
    cap: int  # the step cap of its episodes: the paper's C ("the maximum length of their episodes")
    paper: bool = False  # in the paper's Table 1: `safex reproduce` runs it


TASKS: dict[str, TaskSpec] = {
    "hopper": TaskSpec("Hopper-v5", 500, paper=True),
    "humanoid": TaskSpec("Humanoid-v5", 500, paper=True),
    "idp": TaskSpec("InvertedDoublePendulum-v5", 500, paper=True),
    "walker2d": TaskSpec("Walker2d-v5", 500, paper=True),
}
TASK_HELP = ", ".join(TASKS) + ", or a Gymnasium id."
