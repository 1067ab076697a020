"""Steps per second of the Playground: reset + 50 steps + the social partner's descriptions, one env.

Usage: python benchmarks/env_throughput.py [--episodes 400] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import platform
import pstats
import time

import numpy as np

from playground_env import PlaygroundEnv
from playground_env.expert import expert_action
from playground_env.grammar import TRAIN_GOALS


def run(env: PlaygroundEnv, n_episodes: int, expert: bool, seed: int = 0) -> float:
    """Env steps per second over ``n_episodes`` episodes (expert or uniform random actions)."""
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, size=(n_episodes, 50, 3))
    goals = [TRAIN_GOALS[i] for i in rng.integers(len(TRAIN_GOALS), size=n_episodes)]
    env.reset(seed=seed)
    n_steps = 0
    start = time.perf_counter()
    for episode in range(n_episodes):
        obs, _ = env.reset(options={"goal": goals[episode]})
        truncated = False
        while not truncated:
            action = expert_action(obs["observation"], goals[episode]) if expert else actions[episode, n_steps % 50]
            obs, _, _, truncated, info = env.step(action)
            n_steps += 1
        assert "descriptions" in info
    return n_steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=400, help="episodes per timed repeat (3 repeats)")
    parser.add_argument("--profile", action="store_true", help="print where the time goes (random actions)")
    args = parser.parse_args()
    env = PlaygroundEnv()
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}")
    for name, expert in (("random actions", False), ("expert actions", True)):
        rates = [run(env, args.episodes, expert, seed) for seed in range(3)]
        print(f"{name:15s}: {np.median(rates):8.0f} steps/s (median of 3 x {args.episodes} episodes)")
    if args.profile:
        profiler = cProfile.Profile()
        profiler.runcall(run, env, args.episodes, False)
        pstats.Stats(profiler).sort_stats("tottime").print_stats(12)


if __name__ == "__main__":
    main()
