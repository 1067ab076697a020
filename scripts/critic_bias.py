"""Does the critic know what the policy will get? Its values against the returns of the policy's own episodes.

    python scripts/critic_bias.py                                   # the shipped agent, every goal family
    python scripts/critic_bias.py --model runs/demo/model.zip --episodes 4

Plays the greedy policy on each train goal's social-partner scenes (reset seeds from ``--seed`` on) and compares, per
goal family, the critic's Q(s_0, pi(s_0)) with the discounted return the episode then got: r_t = 0 where the goal
holds in s_t and -1 elsewhere (the reward of the replay memory, judged here by the env), gamma the model's, bootstrapped
after the last step with the critic's own value of the final state. A critic that overrates the policy (Q above the
return) gives its actor no reason to act otherwise; the bootstrap makes the printed gap a lower bound when it does.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch as th
import tyro

from playground_env import TRAIN_GOALS, PlaygroundEnv
from playground_env.objects import EPISODE_LENGTH
from sb3_imagine import ImagineDDPG
from sb3_imagine.goals import FAMILIES, family_of

PRETRAINED = Path(__file__).resolve().parent.parent / "pretrained" / "imagine.zip"


@dataclass
class Args:
    model: Path = PRETRAINED
    """the agent (a model.zip written by examples/train_imagine.py)"""
    episodes: int = 2
    """episodes per train goal"""
    seed: int = 5_000
    """reset seed of the first episode"""
    torch_threads: int = 1
    """torch threads"""


@dataclass(frozen=True)
class FamilyBias:
    """The critic's start values and the returns of one family's episodes."""

    n_episodes: int
    success: float  # share of episodes whose goal holds at the end
    start_value: float  # mean Q(s_0, pi(s_0))
    start_return: float  # mean discounted return from s_0
    overrated_steps: float  # share of all steps whose Q(s_t, pi(s_t)) exceeds the return from s_t


def discounted_returns(rewards: np.ndarray, bootstrap: np.ndarray, gamma: float) -> np.ndarray:
    """G_t = r_t + gamma G_{t+1} for rewards (T, n), with G_T = ``bootstrap`` (n,): the returns from each step (T, n)."""
    returns = np.empty(rewards.shape)
    following = np.asarray(bootstrap, dtype=float)
    for t in reversed(range(len(rewards))):
        following = rewards[t] + gamma * following
        returns[t] = following
    return returns


def critic_bias(model: ImagineDDPG, goals: list[str], n_episodes: int, seed: int) -> dict[str, FamilyBias]:
    """Per goal family, the critic's values against the returns of the greedy policy's episodes."""
    episode_goals = [goal for goal in goals for _ in range(n_episodes)]
    envs = [PlaygroundEnv() for _ in episode_goals]
    starts = [
        env.reset(seed=seed + i, options={"goal": goal}) for i, (env, goal) in enumerate(zip(envs, episode_goals, strict=True))
    ]
    observations, infos = [obs for obs, _ in starts], [info for _, info in starts]
    states, goal_ids, rewards = [], np.stack([o["desired_goal"] for o in observations]), []
    for _ in range(EPISODE_LENGTH):
        batch = {key: np.stack([o[key] for o in observations]) for key in ("observation", "desired_goal")}
        states.append(batch["observation"])
        rewards.append([0.0 if info["is_success"] else -1.0 for info in infos])  # the goal judged in s_t
        actions, _ = model.predict(batch, deterministic=True)
        steps = [env.step(action) for env, action in zip(envs, actions, strict=True)]
        observations, infos = [step[0] for step in steps], [step[4] for step in steps]
    states.append(np.stack([o["observation"] for o in observations]))
    success = np.array([info["is_success"] for info in infos])
    all_states = th.as_tensor(np.stack(states))  # (T + 1, n, state_dim)
    n_steps, n = all_states.shape[:2]
    obs = {"observation": all_states.reshape(n_steps * n, -1), "desired_goal": th.as_tensor(np.tile(goal_ids, (n_steps, 1)))}
    with th.no_grad():
        values = model.critic.q1_forward(obs, model.actor(obs)).reshape(n_steps, n).numpy()
    returns = discounted_returns(np.asarray(rewards), values[-1], model.gamma)
    families = np.array([family_of(goal) for goal in episode_goals])
    result = {}
    for family in FAMILIES:
        where = families == family
        if where.any():
            result[family] = FamilyBias(
                n_episodes=int(where.sum()),
                success=float(success[where].mean()),
                start_value=float(values[0, where].mean()),
                start_return=float(returns[0, where].mean()),
                overrated_steps=float((values[:-1, where] > returns[:, where]).mean()),
            )
    return result


def table(families: dict[str, FamilyBias]) -> str:
    lines = [
        "| family | episodes | success | Q(s_0, pi(s_0)) | return from s_0 | steps the critic overrates |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for family, bias in families.items():
        lines.append(
            f"| {family} | {bias.n_episodes} | {bias.success:.2f} | {bias.start_value:.1f} | {bias.start_return:.1f} | "
            f"{bias.overrated_steps:.2f} |"
        )
    return "\n".join(lines)


def main(args: Args) -> None:
    th.set_num_threads(args.torch_threads)
    model = ImagineDDPG.load(args.model, device="cpu")
    print(table(critic_bias(model, list(TRAIN_GOALS), args.episodes, args.seed)))


if __name__ == "__main__":
    main(tyro.cli(Args))
