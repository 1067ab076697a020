"""Evaluating an IMAGINE agent: success rates per goal, judged by the env's oracle.

imagine.md section 7: 30 deterministic episodes per goal, scenes organised by the social partner,
success = the oracle on the final state.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback

from sb3_imagine.play import run_episodes

# The paper's test families (supplementary Table 1), as patterns over test sentences.
_T1 = ("grasp red tree", "grasp blue door", "grasp green dog", "grow green dog")


def test_families(test_goals: Sequence[str]) -> dict[str, list[str]]:
    """The test set split into the paper's families T1-T5 (T5: grow plants; flower goals only in T2)."""
    families: dict[str, list[str]] = {"T1": [], "T2": [], "T3": [], "T4": [], "T5": []}
    for goal in test_goals:
        words = goal.split()
        if "flower" in words:
            families["T2"].append(goal)
        elif goal in _T1:
            families["T1"].append(goal)
        elif words[0] == "grasp" and words[-1] == "animal":
            families["T3"].append(goal)
        elif words[0] == "grasp" and words[-1] == "fly":
            families["T4"].append(goal)
        elif words[0] == "grow":
            families["T5"].append(goal)
    return families


def goal_sets(train_goals: Sequence[str], test_goals: Sequence[str]) -> dict[str, list[str]]:
    """The goal sets the paper reports: train, test, test without flower, and T1-T5."""
    sets = {"train": list(train_goals), "test": list(test_goals)}
    sets["test_no_flower"] = [g for g in test_goals if "flower" not in g.split()]
    sets.update(test_families(test_goals))
    return sets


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


class GoalEvalCallback(BaseCallback):
    """Evaluates success rates on goal sets every ``eval_freq`` episodes; logs ``eval/sr_<set>``.

    Each evaluation also appends a row (episodes, env steps, seconds since training start, one
    column per set) to ``csv_path`` when given.

    :param env_fn: builds one evaluation env
    :param goal_sets: named goal sets, e.g. :func:`goal_sets` of the env's train and test goals
    :param eval_freq: training episodes (all envs together) between two evaluations
    :param n_episodes: episodes per goal
    :param seed: base seed of the evaluation scenes (the same at every evaluation)
    :param csv_path: file to append rows to
    :param verbose: 1 to print each evaluation
    """

    def __init__(
        self,
        env_fn: Callable[[], gym.Env],
        goal_sets: dict[str, list[str]],
        eval_freq: int,
        n_episodes: int = 5,
        seed: int = 10_000,
        csv_path: str | Path | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if eval_freq < 1:
            raise ValueError(f"eval_freq must be a positive number of episodes, got {eval_freq}")
        self.env_fn = env_fn
        self.goal_sets = goal_sets
        self.eval_freq = eval_freq
        self.n_episodes = n_episodes
        self.seed = seed
        self.csv_path = None if csv_path is None else Path(csv_path)
        self.n_training_episodes = 0
        self.history: list[dict[str, float]] = []

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()

    def _on_step(self) -> bool:
        n_done = int(np.sum(self.locals["dones"]))
        before = self.n_training_episodes
        self.n_training_episodes += n_done
        if n_done and self.n_training_episodes // self.eval_freq > before // self.eval_freq:
            self.evaluate()
        return True

    def evaluate(self) -> dict[str, float]:
        """Run one evaluation now, log it and return its row."""
        goals = sorted({goal for goals in self.goal_sets.values() for goal in goals})
        rates = success_rates(self.model, self.env_fn, goals, self.n_episodes, seed=self.seed)
        row = {
            "episodes": float(self.n_training_episodes),
            "timesteps": float(self.num_timesteps),
            "seconds": time.perf_counter() - self._start,
        }
        for name, selected in self.goal_sets.items():
            row[f"sr_{name}"] = mean_success(rates, selected)
            self.logger.record(f"eval/sr_{name}", row[f"sr_{name}"])
        self.history.append(row)
        if self.csv_path is not None:
            self.csv_path.parent.mkdir(parents=True, exist_ok=True)
            new_file = not self.csv_path.exists()
            with self.csv_path.open("a", newline="") as file:
                writer = csv.DictWriter(file, fieldnames=list(row))
                if new_file:
                    writer.writeheader()
                writer.writerow(row)
        if self.verbose >= 1:
            shown = ", ".join(f"{k} {v:.2f}" for k, v in row.items() if k.startswith("sr_"))
            print(f"eval at {self.n_training_episodes} episodes: {shown}")
        return row
