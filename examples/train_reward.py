"""Train IMAGINE's learned reward function offline on social-partner feedback, then score it against the oracle.

    python examples/train_reward.py                                  # the defaults: 50,000 episodes, one fit
    python examples/train_reward.py --imagination none               # goals from the heard (train) goals only
    python examples/train_reward.py --n-fits 5 --output-dir runs/reward   # writes reward.json and reward.pt there

The episodes stand in for an agent's (the paper, Algorithm 1). A goal generator picks the target as
the agent's does: the empty goal until something is heard, then uniformly among the goals heard so
far, or with imagination half of the time among the goals that the construction-grammar heuristic
(CGH) imagines from them. The social partner (SP) organises the scene for the target; a scripted
expert pursues it, with random actions mixed in (and some episodes acted entirely at random) so
that the final states also show near-misses and accidents. The SP describes each final state in
train sentences only; the reward memory stores it as the agent's does (positives: what was said;
negatives: every other goal heard, inferred from the exhaustive SP's silence) and the reward
function is fitted on it (the paper, Supp. Section 11.2), with three departures from the reference's fit that docs/defaults.md
measures: AdamW weight decay, a tenfold learning-rate drop at the first held-out plateau, and 1,000 held-out states.

The score is the macro F1 over goals against the oracle on fresh episodes collected the same way
(another seed), plus episodes whose scenes the SP organised for each test goal, so that test
positives exist: (a) train goals, (b) test goals without ``flower``, which the reward function has
never heard (zero-shot), (c) the 8 ``flower`` goals, whose word it has never even read. The 2020
reference checkpoint measures 0.996 and 0.95 on (a) and (b) (docs/defaults.md, "Learning the reward function").
"""

from __future__ import annotations

import itertools
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch as th
import tyro

import playground_env
from playground_env.expert import expert_action
from playground_env.grammar import true_sentences
from sb3_imagine.defaults import defaults_of
from sb3_imagine.evaluation import oracle_labels, reward_predictions
from sb3_imagine.imagination import GoalImagination
from sb3_imagine.language import Vocabulary
from sb3_imagine.metrics import macro_f1, per_goal_metrics
from sb3_imagine.reward.memory import RewardMemory
from sb3_imagine.reward.network import RewardNetwork
from sb3_imagine.reward.trainer import RewardFitConfig, RewardTrainer


@dataclass
class Args:
    total_episodes: int = 50_000
    """training episodes collected (the reference's reward memory holds the last 50,000 final states)"""
    imagination: Literal["cgh", "none"] = "cgh"
    """the goal generator: half of the targets imagined by CGH from the heard goals (as IMAGINE), or only heard goals"""
    random_action_prob: float = 0.2
    """probability that an expert step is replaced by a random action, uniform in [-1, 1]^3"""
    random_episode_prob: float = 0.1
    """fraction of episodes acted entirely at random"""
    memory_capacity: int = defaults_of(RewardMemory)["capacity"]
    """final states kept in the reward memory"""
    n_fits: int = 1
    """reward updates, one after each equal share of the episodes (the agent refits every 1,200 episodes)"""
    eval_episodes: int = 5_000
    """fresh episodes in all, collected like the training ones, to score the reward function on"""
    n_test_episodes_per_goal: int = 20
    """fresh episodes per test goal, in scenes the SP organised for it"""
    seed: int = 0
    """seed of the training episodes and of the fit"""
    eval_seed: int = 1
    """seed of the fresh scoring episodes"""
    torch_threads: int = 1
    """torch threads (0: torch's default, one per core)"""
    output_dir: Path | None = None
    """if given, write the figures (reward.json) and the trained network's state_dict (reward.pt) there"""
    # The fit: the agent's (RewardFitConfig's defaults), but with 1,000 held-out states, where the agent's 120 are too few
    # to show most goals' errors offline.
    fit: tyro.conf.OmitArgPrefixes[RewardFitConfig] = field(default_factory=lambda: RewardFitConfig(n_held_out=1_000))


def play_episode(
    env: playground_env.PlaygroundEnv, goal: str | None, args: Args, rng: np.random.Generator
) -> tuple[np.ndarray, list[str]]:
    """One 50-step episode for ``goal`` (None: drawn from the env's goal pool): (final state (240,), SP descriptions)."""
    obs, info = env.reset(options=None if goal is None else {"goal": goal})
    random_episode = rng.random() < args.random_episode_prob
    truncated = False
    while not truncated:
        if random_episode or rng.random() < args.random_action_prob:
            action = rng.uniform(-1.0, 1.0, size=3)
        else:
            action = expert_action(obs["observation"], info["goal"])
        obs, _, _, truncated, info = env.step(action)
    return obs["observation"], info["descriptions"]


def collect_as_agent(n_episodes: int, args: Args, seed: int) -> tuple[np.ndarray, list[list[str]]]:
    """Episodes whose targets come from the goals heard so far (and those imagined from them), as the agent's do."""
    env = playground_env.PlaygroundEnv()
    env.reset(seed=seed)
    env.set_goal_pool([])  # nothing heard yet: the empty goal
    rng = np.random.default_rng(seed)
    imaginer = GoalImagination("cgh", seed=seed) if args.imagination == "cgh" else None
    known: dict[str, None] = {}  # heard goals, in order
    states, descriptions = [], []
    for _ in range(n_episodes):
        state, said = play_episode(env, None, args, rng)
        states.append(state)
        descriptions.append(said)
        if any(goal not in known for goal in said):
            known.update(dict.fromkeys(said))
            imagined = [] if imaginer is None else imaginer.update(known)
            # Half known, half imagined once there is something to imagine (the paper, Section 3.2).
            weights = [0.5 / len(known)] * len(known) + [0.5 / len(imagined)] * len(imagined) if imagined else None
            env.set_goal_pool([*known, *imagined], weights)
    return np.stack(states), descriptions


def collect_for_goals(goals: list[str], args: Args, seed: int) -> np.ndarray:
    """Final states (len(goals), 240) of one episode per goal, in a scene the SP organised for it."""
    env = playground_env.PlaygroundEnv()
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    return np.stack([play_episode(env, goal, args, rng)[0] for goal in goals])


def main(args: Args) -> dict:
    if args.torch_threads:
        th.set_num_threads(args.torch_threads)
    th.manual_seed(args.seed)
    vocabulary = Vocabulary(playground_env.VOCABULARY)
    network = RewardNetwork(vocabulary.size)
    memory = RewardMemory(args.memory_capacity)
    trainer = RewardTrainer(network, memory, vocabulary.encode_batch, args.fit, seed=args.seed)

    # 1. Collect the agent-like episodes.
    start = time.perf_counter()
    states, descriptions = collect_as_agent(args.total_episodes, args, args.seed)
    collect_seconds = time.perf_counter() - start

    # 2. Fill the memory as the agent does (exhaustive SP: negatives=None) and fit after each share of it.
    fits = []
    bounds = np.linspace(0, args.total_episodes, args.n_fits + 1).astype(int)
    for begin, end in itertools.pairwise(bounds):
        for state, said in zip(states[begin:end], descriptions[begin:end], strict=True):
            memory.add(state, said)
        metrics = trainer.fit()
        fits.append(metrics._asdict())
        print(
            f"fit {len(fits)}/{args.n_fits}: {len(memory)} states, {metrics.n_goals} goals, {metrics.n_epochs} epochs, "
            f"held-out F1 {metrics.f1:.3f}, {metrics.seconds:.0f} s"
        )

    # 3. Score against the oracle: train goals on fresh agent-like episodes, test goals also on scenes set up for them.
    start = time.perf_counter()
    test_goals = list(playground_env.TEST_GOALS)
    eval_states, _ = collect_as_agent(args.eval_episodes, args, args.eval_seed)
    test_states = collect_for_goals(np.repeat(test_goals, args.n_test_episodes_per_goal).tolist(), args, args.eval_seed)
    eval_seconds = time.perf_counter() - start
    goal_sets = {
        "train": (list(playground_env.TRAIN_GOALS), eval_states),
        "test (no flower)": ([g for g in test_goals if "flower" not in g], np.concatenate([eval_states, test_states])),
        "flower": ([g for g in test_goals if "flower" in g], np.concatenate([eval_states, test_states])),
    }
    results, worst = {}, {}
    for name, (goals, scored) in goal_sets.items():
        predictions = reward_predictions(network, vocabulary.encode_batch, scored, goals)
        labels = oracle_labels([true_sentences(state) for state in scored], goals)
        results[name] = macro_f1(predictions, labels)._asdict()
        f1 = per_goal_metrics(predictions, labels)[0]
        # Goals without a positive (NaN) are left out of the macro average and of this list.
        worst[name] = {goals[j]: round(float(f1[j]), 3) for j in np.argsort(np.where(np.isnan(f1), np.inf, f1))[:5]}

    summary = {
        "args": asdict(args),
        "memory_size": len(memory),
        "n_known_goals": len(memory.known_goals),
        "fits": fits,
        "collect_seconds": collect_seconds,
        "train_seconds": sum(fit["seconds"] for fit in fits),
        "eval_seconds": eval_seconds,
        "n_eval_states": {name: len(scored) for name, (_, scored) in goal_sets.items()},
        "metrics": results,
        "worst_goals": worst,
    }
    report(summary)
    if args.output_dir is not None:
        args.output_dir.mkdir(parents=True, exist_ok=True)
        (args.output_dir / "reward.json").write_text(json.dumps(summary, indent=2, default=str))
        th.save(network.state_dict(), args.output_dir / "reward.pt")
    return summary


def report(summary: dict) -> None:
    print(
        f"\nmemory: {summary['memory_size']} states, {summary['n_known_goals']} goals heard; "
        f"collection {summary['collect_seconds']:.0f} s, training {summary['train_seconds']:.0f} s "
        f"({sum(fit['n_epochs'] for fit in summary['fits'])} epochs), evaluation {summary['eval_seconds']:.0f} s"
    )
    print(f"{'goals':18s} {'F1':>6s} {'precision':>10s} {'recall':>7s}   worst goals (F1)")
    for name, metrics in summary["metrics"].items():
        worst = ", ".join(f"{goal} ({f1})" for goal, f1 in summary["worst_goals"][name].items())
        print(f"{name:18s} {metrics['f1']:6.3f} {metrics['precision']:10.3f} {metrics['recall']:7.3f}   {worst}")


if __name__ == "__main__":
    main(tyro.cli(Args))
