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
  refines the weights it starts from rather than restarting at the full rate);
- ``recent_1000``: the release's schedule with the 1,000 most recent states held out (at most a fifth of the memory);
- ``spread_1000``, ``spread_1000_paper``, ``spread_1000_p5``, ``spread_1000_30``: 1,000 states held out, drawn over
  the whole memory (``held_out="spread"``), with the release's schedule, the paper's, the paper's epochs with a
  patience of 5, and the paper's capped at 30 epochs; ``spread_300_p5``: 300 such states, the paper's epochs with a
  patience of 5.

With ``--replay-states N`` R is also scored on N states drawn from every step of the episodes the run stored between
the two checkpoints (the later one's replay buffer), the states whose rewards R decides in hindsight relabelling.

The first row, ``before the fit``, scores R as the run left it, on the same states.

Usage: python benchmarks/reward_fit_schedules.py RUN/checkpoints/model_1200_episodes RUN/checkpoints/model_2400_episodes
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import pickle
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

# A held-out set of 1,000 final states drawn over the whole memory (at most a fifth of it), not the most recent ones.
SPREAD: dict[str, Any] = {"n_held_out": 1000, "held_out": "spread"}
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
    "recent_1000": {"n_batches_per_epoch": 200, "patience": 15, "max_epochs": 100, "n_held_out": 1000},
    "spread_1000": {"n_batches_per_epoch": 200, "patience": 15, "max_epochs": 100, **SPREAD},
    "spread_1000_paper": {"n_batches_per_epoch": 100, "patience": 10, "max_epochs": 100, **SPREAD},
    "spread_1000_p5": {"n_batches_per_epoch": 100, "patience": 5, "max_epochs": 100, **SPREAD},
    "spread_1000_30": {"n_batches_per_epoch": 100, "patience": 10, "max_epochs": 30, **SPREAD},
    "spread_300_p5": {"n_batches_per_epoch": 100, "patience": 5, "max_epochs": 100, "n_held_out": 300, "held_out": "spread"},
}


def reward_state(checkpoint: Path) -> dict[str, Any]:
    """The saved state of the run's ``LearnedRewardCallback`` (memory, trainer, goals)."""
    state = read_checkpoint_state(checkpoint)
    return next(callback_state for name, callback_state in state["callbacks"] if name == "LearnedRewardCallback")


def labelled_states(states: np.ndarray, goals: list[str], chunk: int = 500) -> np.ndarray:
    """(n_states, n_goals) bool oracle labels: the grammar's truth of every goal in every state."""
    n_goals = len(goals)
    parts = [
        holds(np.repeat(part, n_goals, axis=0), goals * len(part)).reshape(len(part), n_goals)
        for part in np.array_split(states, max(1, -(-len(states) // chunk)))
    ]
    return np.concatenate(parts)


def replay_states(checkpoint: Path, n_episodes: int, n_states: int, seed: int = 0) -> np.ndarray:
    """``n_states`` states drawn uniformly from every step of the last ``n_episodes`` complete episodes of the
    checkpoint's replay buffer."""
    with open(checkpoint / "replay_buffer.pkl", "rb") as file:
        buffer = pickle.load(file)
    episodes = np.arange(max(buffer.n_allocated - n_episodes, 0), buffer.n_allocated)
    slots = episodes % buffer.n_slots
    slots = slots[buffer.lengths[slots] > 0]
    rng = np.random.default_rng(seed)
    chosen = rng.choice(len(slots) * (buffer.max_episode_steps + 1), size=n_states, replace=False)
    picked_slots, steps = slots[chosen // (buffer.max_episode_steps + 1)], chosen % (buffer.max_episode_steps + 1)
    return buffer._states(th.as_tensor(picked_slots), th.as_tensor(steps)).numpy()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("earlier", type=Path, help="checkpoint folder to fit from")
    parser.add_argument("later", type=Path, help="a later checkpoint of the same run: its newer states are the test set")
    parser.add_argument("--schedules", nargs="+", choices=sorted(SCHEDULES), default=list(SCHEDULES), help="schedules to run")
    parser.add_argument("--torch-threads", type=int, default=1, help="torch threads")
    parser.add_argument(
        "--replay-states", type=int, default=0, help="also score R on this many states of the later replay buffer"
    )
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
    subsets = {"train": train_goals, "zero_shot": zero_shot}
    test_sets = [(test_states, labels)]
    header = "| schedule | epochs | seconds | held-out F1 | F1 train goals | F1 test goals without flower |"
    if args.replay_states:
        replay = replay_states(args.later, n_new, args.replay_states)
        test_sets.append((replay, labelled_states(replay, goals)))
        header += " replay states: F1 train goals | zero-shot |"
        print(f"replay states: {len(replay)} drawn from every step of the last {n_new} episodes of the later buffer")

    def scored(network: Any) -> str:
        scores = [reward_function_scores(network, encode, states, goals, truth, subsets) for states, truth in test_sets]
        return " | ".join(f"{score['train'].f1:.3f} | {score['zero_shot'].f1:.3f}" for score in scores)

    print(header)
    print("|" + " --- |" * (header.count("|") - 1))
    print(f"| before the fit | 0 | 0 | | {scored(saved)} |")
    for name in args.schedules:
        network = copy.deepcopy(saved)
        fit = dataclasses.replace(RewardFitConfig(), **SCHEDULES[name])
        trainer = RewardTrainer(network, copy.deepcopy(before["memory"]), encode, fit)
        trainer.load_state_dict(copy.deepcopy(before["trainer"]))
        start = time.process_time()
        metrics = trainer.fit()
        cpu = time.process_time() - start
        print(
            f"| {name} | {metrics.n_epochs} | {metrics.seconds:.1f} ({cpu:.1f} CPU) | {metrics.f1:.3f} | {scored(network)} |"
        )


if __name__ == "__main__":
    main()
