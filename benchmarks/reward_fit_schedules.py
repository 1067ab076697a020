"""Reward-fit schedules compared inside a run: time per fit and R's quality on the states that came next.

Takes two checkpoints of one ``train_imagine.py`` run (``--checkpoint-freq``), an earlier and a later one.
From the earlier one it restores R, its reward memory and its fit's optimiser and generator, exactly as the
run had them before its next fit; then, for each schedule, it runs that fit and scores R against the oracle
on the final states the run collected between the two checkpoints (the states R judges next, in the agent):
macro F1 on the train goals and on the test goals without ``flower`` (zero-shot). Every schedule starts from
the same weights, memory and random state, in one process, so their times compare.

Schedules (each with the rest of the agent's recipe, ``RewardFitConfig``'s defaults):

- ``reference``: the 2020 release's: epochs of 200 batches, patience 15 (at most 100 epochs, as every schedule but the
  capped ones);
- ``paper``: the paper's (Supp. Section 11.1): epochs of 100 batches, patience 10;
- ``paper_no_drop``: the same without the learning-rate drop (the fit ends at its first plateau);
- ``short_epochs``: the paper's epochs with the release's patience;
- ``short_patience``: the release's epochs with a patience of 5;
- ``paper_30`` and ``paper_20``: the paper's schedule with at most 30 or 20 epochs (3,000 or 2,000 batches) a fit;
- ``gain_1pc`` and ``gain_half_pc``: the release's schedule, where an epoch counts as an improvement only if it raises
  the best held-out F1 by more than 0.01 or 0.005 (``min_improvement``);
- ``wide_batches``: the release's schedule with batches of 1,024 slots, half as many (the same examples an epoch,
  half the LSTM passes and optimiser steps);
- ``paper_held_240``: the paper's schedule with its held-out set, the 240 most recent states (Supp. Section 11.2:
  20% of the last 1,200 episodes) instead of the release's 120;
- ``warm_30``: the paper's epochs, at most 30, from a tenth of the learning rate and without a drop (a fit that
  refines the weights it starts from rather than restarting at the full rate).

The first row, ``before the fit``, scores R as the run left it, on the same states.

Usage: python benchmarks/reward_fit_schedules.py RUN/checkpoints/model_1200_episodes RUN/checkpoints/model_2400_episodes
"""

from __future__ import annotations

import argparse
import copy
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

import playground_env
from playground_env.grammar import holds
from sb3_imagine import ImagineDDPG
from sb3_imagine.checkpoint import read_checkpoint_state
from sb3_imagine.evaluation import reward_function_scores
from sb3_imagine.language import Vocabulary
from sb3_imagine.reward.trainer import RewardFitConfig, RewardTrainer

SCHEDULES: dict[str, dict[str, Any]] = {
    "reference": {"n_batches_per_epoch": 200, "patience": 15, "max_epochs": 100},
    "paper": {"n_batches_per_epoch": 100, "patience": 10, "max_epochs": 100},
    "paper_no_drop": {"n_batches_per_epoch": 100, "patience": 10, "lr_drops": 0, "max_epochs": 100},
    "short_epochs": {"n_batches_per_epoch": 100, "patience": 15, "max_epochs": 100},
    "short_patience": {"n_batches_per_epoch": 200, "patience": 5, "max_epochs": 100},
    "paper_30": {"n_batches_per_epoch": 100, "patience": 10, "max_epochs": 30},
    "paper_20": {"n_batches_per_epoch": 100, "patience": 10, "max_epochs": 20},
    "gain_1pc": {"n_batches_per_epoch": 200, "patience": 15, "max_epochs": 100, "min_improvement": 0.01},
    "gain_half_pc": {"n_batches_per_epoch": 200, "patience": 15, "max_epochs": 100, "min_improvement": 0.005},
    "wide_batches": {"batch_size": 1024, "n_batches_per_epoch": 100, "patience": 15, "max_epochs": 100},
    "paper_held_240": {"n_batches_per_epoch": 100, "patience": 10, "max_epochs": 100, "n_held_out": 240},
    "warm_30": {"n_batches_per_epoch": 100, "patience": 10, "max_epochs": 30, "learning_rate": 3e-4, "lr_drops": 0},
}


def reward_state(checkpoint: Path) -> dict[str, Any]:
    """The saved state of the run's ``LearnedRewardCallback`` (memory, trainer, goals)."""
    state = read_checkpoint_state(checkpoint)
    return next(callback_state for name, callback_state in state["callbacks"] if name == "LearnedRewardCallback")


def labelled_states(states: np.ndarray, goals: list[str]) -> np.ndarray:
    """(n_states, n_goals) bool oracle labels: the grammar's truth of every goal in every state."""
    n_states, n_goals = len(states), len(goals)
    return holds(np.repeat(states, n_goals, axis=0), goals * n_states).reshape(n_states, n_goals)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("earlier", type=Path, help="checkpoint folder to fit from")
    parser.add_argument("later", type=Path, help="a later checkpoint of the same run: its newer states are the test set")
    parser.add_argument("--schedules", nargs="+", choices=sorted(SCHEDULES), default=list(SCHEDULES), help="schedules to run")
    parser.add_argument("--torch-threads", type=int, default=1, help="torch threads")
    args = parser.parse_args()
    th.set_num_threads(args.torch_threads)

    before, after = reward_state(args.earlier), reward_state(args.later)
    n_new = after["n_episodes"] - before["n_episodes"]
    test_states = after["memory"].states[after["memory"].recent_ids(min(n_new, len(after["memory"])))]
    train_goals = list(playground_env.TRAIN_GOALS)
    zero_shot = [goal for goal in playground_env.TEST_GOALS if "flower" not in goal]
    goals = train_goals + zero_shot
    labels = labelled_states(test_states, goals)
    encode = Vocabulary(playground_env.VOCABULARY).encode_batch
    saved = ImagineDDPG.load(args.earlier / "model.zip", device="cpu").policy.reward_network
    print(f"machine: {platform.machine()} ({platform.processor() or 'cpu'}), {th.get_num_threads()} torch threads")
    print(
        f"fit at {before['n_episodes']} episodes: {len(before['memory'])} states, {len(before['memory'].known_goals)} "
        f"known goals; test set: the {len(test_states)} final states of episodes {before['n_episodes']}-"
        f"{after['n_episodes']}"
    )
    print("| schedule | epochs | seconds | held-out F1 | F1 train goals | F1 test goals without flower |")
    print("| --- | --- | --- | --- | --- | --- |")
    subsets = {"train": train_goals, "zero_shot": zero_shot}
    scores = reward_function_scores(saved, encode, test_states, goals, labels, subsets)
    print(f"| before the fit | 0 | 0 | | {scores['train'].f1:.3f} | {scores['zero_shot'].f1:.3f} |")
    for name in args.schedules:
        network = copy.deepcopy(saved)
        trainer = RewardTrainer(network, copy.deepcopy(before["memory"]), encode, RewardFitConfig(), **SCHEDULES[name])
        trainer.load_state_dict(copy.deepcopy(before["trainer"]))
        start = time.process_time()
        metrics = trainer.fit()
        cpu = time.process_time() - start
        scores = reward_function_scores(network, encode, test_states, goals, labels, subsets)
        print(
            f"| {name} | {metrics.n_epochs} | {metrics.seconds:.1f} ({cpu:.1f} CPU) | {metrics.f1:.3f} | "
            f"{scores['train'].f1:.3f} | {scores['zero_shot'].f1:.3f} |"
        )


if __name__ == "__main__":
    main()
