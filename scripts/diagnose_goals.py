"""Is a goal family held back by the reward function or by the policy?

    python scripts/diagnose_goals.py                                    # the shipped agent on the train goals
    python scripts/diagnose_goals.py --model runs/demo/model.zip --goals test --episodes 10

On the same scenes (each goal's social-partner scene, reset seeds from ``--seed`` on, as in
``sb3_imagine.evaluation.goal_episodes``), per goal family (go, grasp, grow): the scripted expert's success rate (is
the goal achievable there), the agent's, and the agent's reward function R judging the final states of both: its
recall on the expert's successes (does R see the goal reached?) and its false-positive rate on the agent's failures
(does R reward what is not?). A family where R sees the expert's successes and the agent still fails is the
policy's to learn; one where R misses them is R's. Success is the env's judgement (``is_success``).

For the grow family, one more column says whether the first of its two stages is done: the share of the agent's
episodes that end with a supply in hand (the fetch).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import gymnasium as gym
import numpy as np
import torch as th
import tyro

import playground_env  # noqa: F401 (registers Playground-v1)
from playground_env import TEST_GOALS, TRAIN_GOALS, VOCABULARY
from playground_env.expert import ExpertPolicy
from sb3_imagine import ImagineDDPG
from sb3_imagine.evaluation import goal_episodes, reward_predictions
from sb3_imagine.language import Vocabulary
from sb3_imagine.play import EpisodeEnd
from sb3_imagine.reward.network import RewardNetwork

PRETRAINED = Path(__file__).resolve().parent.parent / "pretrained" / "imagine.zip"


@dataclass
class Args:
    model: Path = PRETRAINED
    """the agent (a model.zip written by examples/train_imagine.py)"""
    goals: Literal["train", "test"] = "train"
    """the goals to diagnose"""
    episodes: int = 4
    """episodes per goal, for the expert and for the agent"""
    seed: int = 1_000
    """reset seed of the first episode (the evaluations of train_imagine.py start at 0)"""
    torch_threads: int = 1
    """torch threads"""


@dataclass(frozen=True)
class FamilyDiagnosis:
    """What the expert, the agent and R did on one goal family's episodes (rates are NaN over no episode)."""

    n_goals: int
    n_episodes: int  # per actor
    expert_success: float
    agent_success: float
    reward_recall: float  # R's verdict on the expert's successful final states
    reward_false_positives: float  # R's verdict on the agent's failed final states
    agent_ends_with_supply: float = math.nan  # grow goals: the agent's episodes that end with a supply in hand


def _rate(values: Sequence[bool]) -> float:
    return float(np.mean(values)) if len(values) else math.nan


def _verdicts(model: ImagineDDPG, encode: Callable, goals: Sequence[str], ends: Sequence[EpisodeEnd], n: int) -> np.ndarray:
    """R's verdict on each episode's final state for that episode's goal (episodes laid out goal by goal)."""
    reward_network: RewardNetwork = model.policy.reward_network  # type: ignore[assignment]
    verdicts = []
    for i, goal in enumerate(goals):
        states = np.stack([end.observation["observation"] for end in ends[i * n : (i + 1) * n]])
        verdicts.append(reward_predictions(reward_network, encode, states, [goal])[:, 0])
    return np.concatenate(verdicts)


def diagnose(
    model: ImagineDDPG,
    env_fn: Callable[[], gym.Env],
    goals: Sequence[str],
    n_episodes: int = 4,
    seed: int = 1_000,
) -> dict[str, FamilyDiagnosis]:
    """Per family (a goal's first word), the expert's and the agent's success on the same scenes, and R's verdicts.

    :param model: the agent, with its reward network (``model.policy.reward_network``)
    :param env_fn: builds one Playground env
    :param goals: the goals, each played ``n_episodes`` times by the expert and by the agent
    :param n_episodes: episodes per goal and actor
    :param seed: reset seed of the first episode
    """
    goals = list(goals)
    encode = Vocabulary(VOCABULARY).encode_batch
    expert = goal_episodes(ExpertPolicy(), env_fn, goals, n_episodes, seed)  # type: ignore[arg-type]
    agent = goal_episodes(model, env_fn, goals, n_episodes, seed)
    expert_verdicts = _verdicts(model, encode, goals, expert, n_episodes)
    agent_verdicts = _verdicts(model, encode, goals, agent, n_episodes)
    families: dict[str, FamilyDiagnosis] = {}
    for family in dict.fromkeys(goal.split()[0] for goal in goals):
        rows = [i * n_episodes + k for i, goal in enumerate(goals) if goal.split()[0] == family for k in range(n_episodes)]
        expert_ok = [bool(expert[j].info["is_success"]) for j in rows]
        agent_ok = [bool(agent[j].info["is_success"]) for j in rows]
        fetched = math.nan
        if family == "grow":
            fetched = _rate(["grasp any supply" in agent[j].info["oracle_descriptions"] for j in rows])
        families[family] = FamilyDiagnosis(
            n_goals=len(rows) // n_episodes,
            n_episodes=len(rows),
            expert_success=_rate(expert_ok),
            agent_success=_rate(agent_ok),
            reward_recall=_rate([bool(expert_verdicts[j]) for j, ok in zip(rows, expert_ok, strict=True) if ok]),
            reward_false_positives=_rate([bool(agent_verdicts[j]) for j, ok in zip(rows, agent_ok, strict=True) if not ok]),
            agent_ends_with_supply=fetched,
        )
    return families


def table(families: dict[str, FamilyDiagnosis]) -> str:
    """The diagnosis as a markdown table ("-" where a rate does not apply, as the grow columns of other families)."""
    lines = [
        "| family | goals | episodes | expert SR | agent SR | R's recall on the expert's successes "
        "| R's false positives on the agent's failures | agent's episodes ending with a supply in hand |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, d in families.items():
        rates = (
            d.expert_success,
            d.agent_success,
            d.reward_recall,
            d.reward_false_positives,
            d.agent_ends_with_supply,
        )
        cells = ["-" if math.isnan(rate) else f"{rate:.2f}" for rate in rates]
        lines.append(f"| {name} | {d.n_goals} | {d.n_episodes} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(args: Args) -> None:
    if args.episodes < 1:
        raise SystemExit(f"--episodes must be positive, got {args.episodes}")
    if not args.model.is_file():
        raise SystemExit(f"no model at {args.model}")
    th.set_num_threads(args.torch_threads)
    model = ImagineDDPG.load(args.model, device="cpu")
    goals = TRAIN_GOALS if args.goals == "train" else TEST_GOALS
    print(table(diagnose(model, lambda: gym.make("Playground-v1"), goals, args.episodes, args.seed)))


if __name__ == "__main__":
    main(tyro.cli(Args))
