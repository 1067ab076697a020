"""What a finished training run reports: the figures of its ``final.json``, and their printout.

``examples/train_imagine.py`` writes :func:`run_summary` to ``final.json`` (:mod:`sb3_imagine.run_folder`) and prints
it with :func:`print_summary`; ``scripts/report.py`` reads the files back.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_imagine.behaviour import InteractionCountCallback
from sb3_imagine.callbacks import LearnedRewardCallback
from sb3_imagine.checkpoint import EpisodeCheckpointCallback
from sb3_imagine.evaluation import Evaluation


def run_summary(
    model: OffPolicyAlgorithm,
    final: Evaluation,
    reward: LearnedRewardCallback,
    interactions: InteractionCountCallback,
    checkpoints: EpisodeCheckpointCallback,
    resumed_from: Path | None = None,
) -> dict[str, Any]:
    """The run's figures: its size and time, what it learned (goals, R's held-out F1), the final evaluation
    (``final``: success rates, R against the oracle, behaviour, imagination) and IC over the last training episodes.

    :param model: the trained model
    :param final: the final evaluation (:func:`sb3_imagine.evaluation.evaluate_agent`)
    :param reward: the run's IMAGINE loop
    :param interactions: the run's interaction counts
    :param checkpoints: the run's checkpoints (they keep its clock)
    :param resumed_from: the checkpoint the run was last resumed from, if any
    """
    metrics = reward.last_reward_metrics
    return {
        "episodes": reward.n_episodes,
        "env_steps": model.num_timesteps,
        "gradient_steps": model._n_updates,
        # Training only, every stretch of a resumed run (None: resumed from a checkpoint without the clock)
        "train_seconds": checkpoints.train_seconds,
        # CPU time of this process (all its threads; subprocess envs excluded)
        "train_cpu_seconds": checkpoints.train_cpu_seconds,
        "resumed_from": None if resumed_from is None else resumed_from.name,
        "n_known": len(reward.known_goals),
        "n_imagined": len(reward.imagined_goals),
        "reward_f1": None if metrics is None else metrics.f1,
        "sr": final.sr,
        "sr_per_goal": final.success_rates,
        "imagined_goals": reward.imagined_goals,
        # IC over the last training episodes (raw counts, the paper's), and per episode
        "ic": interactions.counter.counts(),
        "ic_rate": interactions.counter.rates(),
        "ic_n_episodes": interactions.counter.n_episodes,
        "reward_vs_oracle": {name: {k: _finite(v) for k, v in m._asdict().items()} for name, m in final.reward.items()},
        "behaviour": final.behaviour,
        "imagination": final.imagination,
    }


def print_summary(summary: dict[str, Any]) -> None:
    """Print a :func:`run_summary` (or a run's ``final.json``) for a reader."""
    minutes = "an unknown time" if summary["train_seconds"] is None else f"{summary['train_seconds'] / 60:.1f} min"
    print(
        f"\ntrained {summary['episodes']} episodes ({summary['env_steps']} steps, {summary['gradient_steps']} "
        f"gradient steps) in {minutes}"
    )
    f1 = summary["reward_f1"]
    print(
        f"known goals: {summary['n_known']}, imagined goals: {summary['n_imagined']}, reward F1 (held-out): "
        f"{f1 if f1 is None else round(f1, 3)}"
    )
    flat = summary.get("flat", {}).get("sr", {})
    for name, rate in summary["sr"].items():
        print(
            f"  success rate on {name:15s} {rate:.2f}"
            + (f" (flat policy, no stones: {flat[name]:.2f})" if name in flat else "")
        )
    print("interesting interactions (last 600 episodes): " + ", ".join(f"{k} {v}" for k, v in summary["ic"].items()))
    for name, scores in summary["reward_vs_oracle"].items():
        print(f"  reward vs oracle on {name:15s} " + ", ".join(f"{k} {_shown(v)}" for k, v in scores.items()))
    if summary["behaviour"]:
        shares = summary["behaviour"]
        print(f"grow-plant test goals: water brought in {shares['water_share']:.2f}, food in {shares['food_share']:.2f}")
    if summary["imagination"]:
        print("imagined set: " + ", ".join(f"{k} {v:.3g}" for k, v in summary["imagination"].items()))
    ranked = sorted(summary["sr_per_goal"].items(), key=lambda item: -item[1])
    print("best goals:  " + ", ".join(f"{g} ({r:.2f})" for g, r in ranked[:5]))
    print("worst goals: " + ", ".join(f"{g} ({r:.2f})" for g, r in ranked[-5:]))


def _finite(value: float) -> float | None:
    return None if math.isnan(value) else value


def _shown(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3f}"


__all__ = ["print_summary", "run_summary"]
