"""Replay buffer: preallocated, raw transitions, with the episode bookkeeping safety labels need.

Each transition keeps its episode id and its step index in that episode. When an episode ends,
:meth:`ReplayBuffer.finish_episode` fills in the episode's length and the safety label of each of
its states (``safety/labels.py``), so a sampled batch says which states are labelled. Rewards are
not shaped here: the buffer stores the environment's reward, and reward functions act on batches.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np
import torch

from safex_cli.safety.labels import DEFAULT_C, DEFAULT_EPS, safety_of_steps, terminal_label

if TYPE_CHECKING:
    import gymnasium as gym


@dataclass
class Batch:
    """A sampled minibatch, as float32 tensors on the agent's device."""

    obs: torch.Tensor  # (B, obs_dim)
    action: torch.Tensor  # (B, act_dim)
    reward: torch.Tensor  # (B,) extrinsic
    next_obs: torch.Tensor  # (B, obs_dim)
    terminated: torch.Tensor  # (B,) 1.0 where the episode terminated at this transition
    safety: torch.Tensor  # (B,) label of obs, valid where labelled
    labelled: torch.Tensor  # (B,) 1.0 where obs belongs to a finished episode
    # (B,) label of next_obs where it ended a terminated episode, under the "formula" reading of
    # the final observation (safety/labels.py); None under "zero", where it is 0
    next_safety: torch.Tensor | None = None

    def to(self, device: torch.device) -> Batch:
        moved = {f.name: getattr(self, f.name) for f in fields(self)}
        return Batch(
            **{k: v if v is None else v.to(device, non_blocking=True) for k, v in moved.items()}
        )


class ReplayBuffer:
    """A ring of ``capacity`` transitions stored in torch tensors shared with numpy views."""

    _FLOAT_FIELDS = ("obs", "action", "reward", "next_obs", "terminated", "safety", "labelled")

    def __init__(
        self,
        capacity: int,
        obs_dim: int,
        act_dim: int,
        seed: int = 0,
        c: float = DEFAULT_C,
        eps: float = DEFAULT_EPS,
        terminal: str = "zero",
    ):
        """``c``, ``eps`` and ``terminal``: how finished episodes are labelled (the safety
        model's constants and its reading of the final observation)."""
        self.capacity, self.c, self.eps, self.terminal = capacity, c, eps, terminal
        self.fields = self._FLOAT_FIELDS + (("next_safety",) if terminal == "formula" else ())
        shapes = {"obs": (obs_dim,), "action": (act_dim,), "next_obs": (obs_dim,)}
        self.data = {k: torch.zeros(capacity, *shapes.get(k, ())) for k in self.fields}
        self.data["episode"] = torch.full((capacity,), -1, dtype=torch.int64)
        self.data["step"] = torch.zeros(capacity, dtype=torch.int64)
        self._np = {k: v.numpy() for k, v in self.data.items()}  # writes go through numpy views
        self.pos = 0  # next slot to write
        self.size = 0
        self.episode = 0  # id of the episode being written
        self.episode_start = 0  # total transitions added when the current episode began
        self.added = 0  # total transitions ever added
        self.generator = torch.Generator().manual_seed(seed)

    def __len__(self) -> int:
        return self.size

    def add(self, obs, action, reward: float, next_obs, terminated: bool) -> None:
        i, d = self.pos, self._np
        d["obs"][i] = obs
        d["action"][i] = action
        d["reward"][i] = reward
        d["next_obs"][i] = next_obs
        d["terminated"][i] = terminated
        d["labelled"][i] = 0.0
        if self.terminal == "formula":
            d["next_safety"][i] = 0.0
        d["episode"][i] = self.episode
        d["step"][i] = self.added - self.episode_start
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        self.added += 1

    def episode_slots(self) -> np.ndarray:
        """Buffer slots of the current episode's transitions still held (oldest first)."""
        n = min(self.added - self.episode_start, self.capacity)
        return (self.pos - n + np.arange(n)) % self.capacity

    def finish_episode(self) -> int:
        """Close the current episode: label its states; return its length."""
        length = self.added - self.episode_start
        slots = self.episode_slots()
        d = self._np
        d["safety"][slots] = safety_of_steps(d["step"][slots], length, self.c, self.eps)
        d["labelled"][slots] = 1.0
        last = (self.pos - 1) % self.capacity
        if self.terminal == "formula" and len(slots) and d["terminated"][last]:
            d["next_safety"][last] = terminal_label(length, self.c, self.eps)
        self.episode += 1
        self.episode_start = self.added
        return length

    def sample(self, batch_size: int) -> Batch:
        """A uniform minibatch (with replacement), drawn from the buffer's own generator."""
        return self.batch_at(torch.randint(self.size, (batch_size,), generator=self.generator))

    def batch_at(self, idx: torch.Tensor) -> Batch:
        """The transitions at buffer slots ``idx``."""
        return Batch(**{k: self.data[k].index_select(0, idx) for k in self.fields})

    # --- checkpoints ---------------------------------------------------------------------------
    # The counters go into the run's checkpoint; the transitions into their own .npz file, written
    # straight from the storage (no copy: a full Humanoid buffer is 2.8 GB) and read without pickle.

    def state_dict(self) -> dict:
        return {
            "pos": self.pos,
            "size": self.size,
            "episode": self.episode,
            "episode_start": self.episode_start,
            "added": self.added,
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        for k in ("pos", "size", "episode", "episode_start", "added"):
            setattr(self, k, int(state[k]))
        self.generator.set_state(state["generator"])

    def save_data(self, path) -> None:
        with open(path, "wb") as f:
            np.savez(f, **{k: v[: self.size] for k, v in self._np.items()})

    def load_data(self, path) -> None:
        with np.load(path, allow_pickle=False) as z:
            for k, v in self._np.items():
                v[: self.size] = z[k]


def random_buffer(env: gym.Env, steps: int, capacity: int | None = None, seed: int = 0):
    """A replay buffer (of ``capacity``, default ``steps``) holding ``steps`` transitions of the
    uniform random policy, each episode closed as it ends so that its states are labelled (for
    benches and tests)."""
    from safex_cli.envs import random_transitions

    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    buffer = ReplayBuffer(capacity or steps, obs_dim, act_dim, seed)
    for *transition, ended in random_transitions(env, steps, seed):
        buffer.add(*transition)
        if ended:
            buffer.finish_episode()
    return buffer
