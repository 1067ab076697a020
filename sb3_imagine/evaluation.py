"""Evaluating an IMAGINE agent: success rates per goal, judged by the env's oracle.

imagine.md section 7: 30 deterministic episodes per goal, scenes organised by the social partner,
success = the oracle on the final state.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_imagine.play import run_episodes


def success_rates(
    model: BaseAlgorithm,
    env_fn: Callable[[], gym.Env],
    goals: Sequence[str],
    n_episodes: int = 30,
    seed: int = 0,
    n_parallel: int = 256,
) -> dict[str, float]:
    """Success rate of ``model`` on each goal over ``n_episodes`` deterministic episodes.

    Episode k of goal i is reset with seed ``seed + i * n_episodes + k``, so two models are
    compared on the same scenes.

    :param model: the agent
    :param env_fn: builds one evaluation env (e.g. ``lambda: gym.make("Playground-v1")``)
    :param goals: the goals to evaluate
    :param n_episodes: episodes per goal
    :param seed: base seed of the scenes
    :param n_parallel: episodes run in lockstep
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be positive, got {n_episodes}")
    goals = list(goals)
    episode_goals = [goal for goal in goals for _ in range(n_episodes)]
    seeds = [seed + i for i in range(len(episode_goals))]
    infos = run_episodes(model, env_fn, episode_goals, seeds, n_parallel=n_parallel)
    successes = np.array([info["is_success"] for info in infos], dtype=float).reshape(len(goals), n_episodes)
    return {goal: float(rate) for goal, rate in zip(goals, successes.mean(axis=1), strict=True)}


def mean_success(rates: dict[str, float], goals: Sequence[str] | None = None) -> float:
    """Mean success rate over ``goals`` (default: all evaluated goals)."""
    selected = list(rates) if goals is None else list(goals)
    return float(np.mean([rates[goal] for goal in selected])) if selected else float("nan")
