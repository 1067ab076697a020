"""Evaluate a trained IMAGINE agent: success rates per goal set and family, and its reward function R against the oracle.

    python examples/evaluate.py runs/demo/model.zip                  # an agent of yours
    python examples/evaluate.py pretrained/imagine.zip --episodes 30 # the shipped agent, as its run's final.json did

The paper's measures (Section 4): deterministic episodes per goal, each in a scene the social partner
organises for it, success judged by the env's oracle on the final state; the success rate (SR) of a set is the
mean over its goals. R is scored on the same episodes' final states against the oracle's labels (macro F1,
precision and recall over the goals). The same episode seeds give the same scenes, so two agents evaluated
with the same ``--seed`` and ``--episodes`` meet the same scenes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
import tyro

import playground_env  # registers Playground-v1
from sb3_imagine import ImagineDDPG
from sb3_imagine.evaluation import evaluate_agent, goal_sets

REWARD_SETS = ("train", "test", "test_no_flower")


@dataclass
class Args:
    model: tyro.conf.Positional[Path]
    """the agent: a model.zip of examples/train_imagine.py, or pretrained/imagine.zip"""
    episodes: int = 10
    """episodes per goal (255 goals: 191 train, 64 test)"""
    seed: int = 1
    """seed of the first episode's scene (train_imagine.py's final evaluation uses 1)"""
    torch_threads: int = 1
    """torch threads (0: torch's default, one per core)"""
    flat: bool = False
    """act on every goal directly, without the stepping stones a model trained with --stepping-stones acts through
    (the flat policy: the paper's measure)"""


def main(args: Args) -> dict[str, float]:
    if args.episodes < 1:
        raise SystemExit(f"--episodes must be positive, got {args.episodes}")
    if args.torch_threads:
        th.set_num_threads(args.torch_threads)
    try:
        # Evaluating needs no env in the model and no replay memory: the smallest buffer instead of the saved capacity.
        model = ImagineDDPG.load(args.model, device="cpu", buffer_size=1)
    except (FileNotFoundError, IsADirectoryError) as error:
        raise SystemExit(str(error)) from None
    model.policy.use_subgoals = not args.flat
    sets = goal_sets(playground_env.TRAIN_GOALS, playground_env.TEST_GOALS, playground_env.TEST_FAMILIES)
    for predicate in ("go", "grasp", "grow"):  # the train goals of each predicate
        sets[f"train_{predicate}"] = [goal for goal in sets["train"] if goal.split()[0] == predicate]
    evaluation = evaluate_agent(
        model,
        lambda: gym.make("Playground-v1"),
        sets,
        n_episodes=args.episodes,
        seed=args.seed,
        reward_sets=REWARD_SETS,
        vocabulary=playground_env.VOCABULARY,
    )
    acting = ", the flat policy (no stepping stones)" if args.flat else ""
    print(f"{args.model}: {args.episodes} episode(s) per goal, seeds from {args.seed}{acting}")
    print(f"\n{'goal set':16s} {'goals':>5s}  SR")
    for name, rate in evaluation.sr.items():
        print(f"{name:16s} {len(sets[name]):5d}  {rate:.2f}")
    print(f"\n{'R vs the oracle':16s} {'F1':>5s}  precision  recall")
    for name, scores in evaluation.reward.items():
        print(f"{name:16s} {_shown(scores.f1):>5s}  {_shown(scores.precision):>9s}  {_shown(scores.recall):>6s}")
    return evaluation.row()


def _shown(value: float) -> str:
    return "n/a" if np.isnan(value) else f"{value:.2f}"


if __name__ == "__main__":
    main(tyro.cli(Args))
