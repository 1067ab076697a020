"""Can an agent compose two skills it has? Its success rates acting on each goal directly, and through a subgoal.

    python scripts/compose_skills.py                                          # the shipped agent
    python scripts/compose_skills.py --model runs/demo/model.zip --episodes 10 --subgoal "grasp any water"

Plays the final evaluation of ``examples/train_imagine.py`` (every train and test goal on its social-partner scenes,
reset seeds from ``--seed`` on, success by the env's oracle) three ways, with no training in between:

- **as trained**: the model as saved (with its own subgoals if it learned some, ``--subgoal-chaining``);
- **goals only**: acting on every goal directly (the paper's agent);
- **given subgoal**: every grow goal acted on through ``--subgoal`` until the agent's reward function says it holds
  (``sb3_imagine.subgoals``), the other goals directly.

The third is a probe, not a learned behaviour: it tells how far the agent's grasp and carry skills would go if it
chained them, the ceiling of what subgoal chaining can learn from its own episodes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
import tyro

import playground_env
from sb3_imagine import ImagineDDPG
from sb3_imagine.evaluation import evaluate_agent, goal_sets
from sb3_imagine.language import Vocabulary
from sb3_imagine.subgoals import SubgoalMap

PRETRAINED = Path(__file__).resolve().parent.parent / "pretrained" / "imagine.zip"


@dataclass
class Args:
    model: Path = PRETRAINED
    """the agent (a model.zip written by examples/train_imagine.py)"""
    subgoal: str = "grasp any supply"
    """the sentence every grow goal is acted on through in the third evaluation"""
    episodes: int = 10
    """episodes per goal"""
    seed: int = 1
    """reset seed of the first episode (1: the final evaluation's)"""
    torch_threads: int = 1
    """torch threads"""


def success_by_family(success_rates: dict[str, float]) -> dict[str, float]:
    """Mean success rate per (set, predicate), e.g. ``train grow``; test goals are those of ``playground_env.TEST_GOALS``."""
    families: dict[str, list[float]] = {}
    test = set(playground_env.TEST_GOALS)
    for goal, rate in success_rates.items():
        families.setdefault(f"{'test' if goal in test else 'train'} {goal.split()[0]}", []).append(rate)
    return {family: float(np.mean(rates)) for family, rates in sorted(families.items())}


def compose(model: ImagineDDPG, subgoal: str, n_episodes: int, seed: int) -> dict[str, dict[str, float]]:
    """Success rates per goal set and per (set, predicate): as trained, goals only, and through ``subgoal``."""
    vocabulary = Vocabulary(playground_env.VOCABULARY)
    vocabulary.encode(subgoal)  # an unknown word raises, naming it
    sets = goal_sets(playground_env.TRAIN_GOALS, playground_env.TEST_GOALS, playground_env.TEST_FAMILIES)
    grow = [goal for goal in [*playground_env.TRAIN_GOALS, *playground_env.TEST_GOALS] if goal.split()[0] == "grow"]
    own = model.policy.subgoals
    ways = {
        "as trained": own,
        "goals only": None,
        f"grow through '{subgoal}'": SubgoalMap.from_sentences(dict.fromkeys(grow, subgoal), vocabulary.encode_batch),
    }
    results = {}
    try:
        for name, subgoals in ways.items():
            model.set_subgoals(subgoals)
            evaluation = evaluate_agent(model, lambda: gym.make("Playground-v1"), sets, n_episodes=n_episodes, seed=seed)
            results[name] = {**{f"SR {key}": value for key, value in evaluation.sr.items()}}
            results[name].update(success_by_family(evaluation.success_rates))
    finally:
        model.set_subgoals(own)
    return results


def table(results: dict[str, dict[str, float]]) -> str:
    columns = ["SR train", "SR test", "train go", "train grasp", "train grow", "test grasp", "test grow"]
    lines = ["| acting | " + " | ".join(columns) + " |", "| --- |" + " --- |" * len(columns)]
    for name, row in results.items():
        lines.append(f"| {name} | " + " | ".join(f"{row.get(column, float('nan')):.2f}" for column in columns) + " |")
    return "\n".join(lines)


def main(args: Args) -> None:
    th.set_num_threads(args.torch_threads)
    model = ImagineDDPG.load(args.model, device="cpu")
    print(table(compose(model, args.subgoal, args.episodes, args.seed)))


if __name__ == "__main__":
    main(tyro.cli(Args))
