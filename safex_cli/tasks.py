"""The paper's four tasks, in one place: short name, Gymnasium id and step cap, in the order of
the paper's Table 1 (which the report keeps). No imports: help texts read it without loading
Gymnasium. Any other registered Gymnasium id with Box spaces runs too, with its registered step
limit (``envs.episode_cap``)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class TaskSpec:
    env_id: str
    cap: int  # the step cap of its episodes: the paper's C ("the maximum length of their episodes")


TASKS: dict[str, TaskSpec] = {
    "hopper": TaskSpec("Hopper-v5", 500),
    "humanoid": TaskSpec("Humanoid-v5", 500),
    "idp": TaskSpec("InvertedDoublePendulum-v5", 500),
    "walker2d": TaskSpec("Walker2d-v5", 500),
}
TASK_HELP = ", ".join(TASKS) + ", or a Gymnasium id."
