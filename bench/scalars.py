"""What the training scalars cost per training step: diagnostics on (as ``safex train`` runs)
against off, for SAC, Proto, L2E and SAC with the safety model. The target: at most +2%.

A training step is one environment step (action, MuJoCo step, buffer write) and one update at
batch 256 on real Hopper-v5 transitions. "On" is what train.py does: the update returns its
values and they are added on the device, the exploration module's reward statistics and loss
are kept, the safety shaping sums its loss and prediction, and every 1000 steps the means are
read (one host synchronisation) and written. "Off" is the same step with none of it. A step
of each is timed in pairs (on and off, in alternating order), many times, and the median of the
differences counts: this machine's timing drifts by more than the cost measured. SB3's SAC
step is timed in the same loop as the reference.

    python bench/scalars.py [--pairs 1500] [--only sac,proto,l2e,safety] [--compile]
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import time
from collections.abc import Callable

import torch

from safex_cli.agents.base import learning_reward
from safex_cli.agents.sac_fast import FastSAC as SAC
from safex_cli.buffer import ReplayBuffer, random_buffer
from safex_cli.config import RunConfig
from safex_cli.envs import make_env
from safex_cli.machine import cpu_model
from safex_cli.rewards import Rewards, reward_step, training_step
from safex_cli.safety.learner_fast import FastSafetyLearner, FastSafetyModel
from safex_cli.safety.shaping import SafetyShaping
from safex_cli.scalars import OwnStates, StepStats

TARGET = 0.02
LOG_EVERY = 1000


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=1500)
    ap.add_argument("--warmup", type=int, default=30, help="untimed steps of each first")
    ap.add_argument("--only", default="sac,proto,l2e,safety")
    ap.add_argument("--compile", action="store_true", help="torch.compile the updates")
    args = ap.parse_args()
    names = args.only.split(",")
    torch.set_num_threads(1)  # one run per core, as a grid runs them
    torch.set_flush_denormal(True)
    torch.manual_seed(0)

    env = make_env("hopper")
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    low, high = env.action_space.low, env.action_space.high
    buffer = random_buffer(env, 5000, capacity=20_000)
    obs, _ = env.reset(seed=1)
    batches = itertools.cycle([buffer.sample(256) for _ in range(20)])

    def env_step() -> None:
        nonlocal obs
        act = env.action_space.sample()
        nxt, r, term, trunc, _ = env.step(act)
        buffer.add(obs, act, r, nxt, term)
        if term or trunc:
            buffer.finish_episode()
            nxt, _ = env.reset()
        obs = nxt

    def variant(name: str, on: bool) -> Callable[[], None]:
        """One training step of ``name`` with the diagnostics on or off."""
        agent = SAC(obs_dim, act_dim, low, high)
        stats, count = StepStats(agent.STATS), itertools.count(1)
        reward_fn: Callable = reward_step  # the environment's reward
        read: Callable[[], object] = stats.take
        if name in ("proto", "l2e"):
            rewards = Rewards(RunConfig("hopper", "Hopper-v5", algo=name), obs_dim, act_dim, "cpu")
            rewards.explorer.track_loss = on
            module = rewards.explorer
            off = torch.compiler.disable(lambda b: learning_reward(module, b)[0])
            reward_fn = rewards.step if on else off

            def read() -> None:
                stats.take()
                rewards.scalars(LOG_EVERY)

        if name == "safety":
            sums = torch.zeros(2)
            learner = FastSafetyLearner(FastSafetyModel(obs_dim))
            reward_fn = SafetyShaping(learner, torch.tensor(0.5), True, sums if on else None)
        step_of = training_step(agent, reward_fn)
        update = torch.compile(step_of) if args.compile else step_of

        def step() -> None:
            env_step()
            out = update(next(batches), diagnostics=on)
            if on:
                stats.add(out)
                if next(count) % LOG_EVERY == 0:
                    read()

        return step

    def sb3_step() -> Callable[[], None]:
        from stable_baselines3 import SAC as SB3SAC

        model = SB3SAC("MlpPolicy", make_env("hopper"), batch_size=256, learning_starts=0)
        model.learn(257)  # its buffer holds a batch, its logger is set up

        def step() -> None:  # the same environment step, then SB3's gradient step
            env_step()
            model.train(gradient_steps=1, batch_size=256)

        return step

    print(f"CPU: {cpu_model()}, 1 thread, {'compiled' if args.compile else 'eager'} updates")
    print(f"{'':8s}{'off':>10s}{'on':>10s}{'cost':>9s}   (target <= +{TARGET:.0%})")
    sb3 = sb3_step()
    for name in names:
        off, on = variant(name, False), variant(name, True)
        for _ in range(args.warmup):  # warm up (and compile)
            off(), on(), sb3()
        # paired single steps, in alternating order: the machine's slow spells hit both alike
        diffs, steps, sb3_ms = [], [], []
        for k in range(args.pairs):
            first, second = (off, on) if k % 2 else (on, off)
            t0 = time.perf_counter()
            first()
            t1 = time.perf_counter()
            second()
            t2 = time.perf_counter()
            t_on, t_off = (t1 - t0, t2 - t1) if first is on else (t2 - t1, t1 - t0)
            diffs.append(t_on - t_off)
            steps.append(t_off)
            if k % 10 == 0:
                t3 = time.perf_counter()
                sb3()
                sb3_ms.append(time.perf_counter() - t3)
        step, extra = statistics.median(steps) * 1e3, statistics.median(diffs) * 1e3
        ref = statistics.median(sb3_ms) * 1e3
        print(
            f"{name:8s}{step:8.2f}ms{step + extra:8.2f}ms{extra / step:+8.1%}   "
            f"(SB3's SAC step: {ref:.2f} ms; safex's with scalars {(step + extra) / ref:.2f}x)"
        )
        if name == "safety":
            own_states_cost(buffer, obs_dim, step)


def own_states_cost(buffer: ReplayBuffer, obs_dim: int, step_ms: float) -> None:
    """What ``safety/rank_corr``, ``pred_min`` and ``pred_max`` add: once per episode, at its
    end, on the predictions the episode's ``mean_safety`` already made (their copy to the host,
    a Spearman correlation, a min and a max), per step of an episode of ``n`` states."""
    model = FastSafetyModel(obs_dim)
    for n in (20, 100, 500):
        with torch.no_grad():
            pred = model(buffer.sample(n).obs)
        own, times = OwnStates(), []
        for _ in range(300):
            t0 = time.perf_counter()
            own.add(pred.cpu().numpy())
            times.append(time.perf_counter() - t0)
        per_step = statistics.median(times) * 1e3 / n
        print(
            f"  own-states diagnostics, episodes of {n:3d} states: {per_step * 1e3:6.1f} us per "
            f"step ({per_step / step_ms:+.2%} of the safety step)"
        )


if __name__ == "__main__":
    main()
