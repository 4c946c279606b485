"""The tasks with a short name, in one place: Gymnasium id, step cap and whether the paper ran
it, in the order of the paper's Table 1 (which the report keeps; an added task comes after).
No imports: help texts read it without loading Gymnasium. Any other registered Gymnasium id
with Box spaces runs too, with its registered step limit (``episode_cap``)."""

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
EPISODE_CAP = 500  # the cap of an id registered without a step limit (the paper's C)


def episode_cap(env_id: str) -> int:
    """A task's own cap (500 for the paper's four); another id keeps its registered limit (or
    500)."""
    for spec in TASKS.values():
        if spec.env_id == env_id:
            return spec.cap
    import gymnasium as gym  # only for an id of no task here: help texts never get here

    return gym.spec(env_id).max_episode_steps or EPISODE_CAP
