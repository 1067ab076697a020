"""Acting on sentences: one episode for a person to watch, or many in lockstep for evaluation.

Both drive envs that take their goal from ``reset(options={"goal": ...})``, as Playground-v1 does. A
sentence outside the env's grammar is still played (imagined goals need not be grammatical, so the env
takes any sentence of known words), with a warning: no state satisfies it, so it scores 0.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_imagine.language import Vocabulary


@dataclass
class Episode:
    """What happened when the agent pursued ``goal`` for one episode."""

    goal: str
    observations: list[dict[str, np.ndarray]] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    frames: list[np.ndarray] = field(default_factory=list)  # rgb frames, when the env renders rgb_array
    final_info: dict[str, Any] = field(default_factory=dict)
    # the goal the policy acted on at each step: ``goal``, or a stepping stone (``ImaginePolicy.subgoals``) on the way
    acted_goals: list[str] = field(default_factory=list)

    @property
    def success(self) -> bool:
        """The env's judgement of the goal on the final state (the oracle, in the Playground)."""
        return bool(self.final_info.get("is_success", False))

    @property
    def descriptions(self) -> list[str]:
        """What the social partner said at the end."""
        return list(self.final_info.get("descriptions", []))


def play(model: BaseAlgorithm, env: gym.Env, goal: str, seed: int | None = None, deterministic: bool = True) -> Episode:
    """Run ``model`` on ``env`` for one episode with the goal sentence ``goal``.

    With ``env`` created with ``render_mode="rgb_array"`` the frames are kept (one per step, the
    reset included), ready for ``imageio`` or ``matplotlib``; with ``"human"`` the env draws itself.

    :param model: a trained model (e.g. ``ImagineDDPG.load("imagine.zip")``)
    :param env: a single (non-vectorised) env taking ``options={"goal": ...}``
    :param goal: the sentence, e.g. ``"grasp red cat"``
    :param seed: seed of the reset
    :param deterministic: act without exploration noise
    """
    warn_outside_grammar(env, [goal])
    obs, _ = env.reset(seed=seed, options={"goal": goal})
    episode = Episode(goal=goal, observations=[obs])
    keep_frames = env.render_mode == "rgb_array"
    if keep_frames:
        episode.frames.append(np.asarray(env.render()))
    policy = getattr(model, "policy", None)  # any object with SB3's predict plays; only an ImaginePolicy has stones
    subgoals = getattr(policy, "subgoals", None) if getattr(policy, "use_subgoals", False) else None
    vocabulary = Vocabulary(env.get_wrapper_attr("vocabulary")) if subgoals is not None else None
    done = False
    while not done:
        if subgoals is not None and vocabulary is not None:
            acted = subgoals.redirect({key: value[None] for key, value in obs.items()}, policy.reward_holds)  # type: ignore[union-attr]
            episode.acted_goals.append(vocabulary.decode(acted["desired_goal"][0]))
        else:
            episode.acted_goals.append(goal)
        action, _ = model.predict(obs, deterministic=deterministic)
        obs, _, terminated, truncated, info = env.step(action)
        episode.observations.append(obs)
        episode.actions.append(action)
        if keep_frames:
            episode.frames.append(np.asarray(env.render()))
        done = terminated or truncated
    episode.final_info = info
    return episode


class EpisodeEnd(NamedTuple):
    """The last step of one episode run by :func:`run_episode_ends`."""

    info: dict[str, Any]  # the final info (``is_success``, ``descriptions``, ``oracle_descriptions``, ...)
    observation: dict[str, np.ndarray]  # the final observation


def run_episode_ends(
    model: BaseAlgorithm,
    env_fn: Callable[[], gym.Env],
    goals: Sequence[str],
    seeds: Sequence[int],
    n_parallel: int = 256,
    deterministic: bool = True,
    scenes: Sequence[Any] | None = None,
) -> list[EpisodeEnd]:
    """The final info and observation of one episode per (goal, seed) pair, episodes run in lockstep batches.

    Every env in a batch steps until it ends; the policy acts on the whole batch at once, which is
    what makes evaluating thousands of episodes affordable.

    :param model: the model whose ``predict`` picks actions
    :param env_fn: builds one env (e.g. ``lambda: gym.make("Playground-v1")``)
    :param goals: goal of each episode
    :param seeds: reset seed of each episode
    :param n_parallel: envs stepped together
    :param deterministic: act without exploration noise
    :param scenes: if given, the ``scene`` reset option of each episode (e.g. ``[("rose", "red"), ("water", "blue"),
        ("food", "green")]`` in the Playground); None (default) lets the env organise the scene
    """
    if len(goals) != len(seeds):
        raise ValueError(f"got {len(goals)} goals but {len(seeds)} seeds: give one seed per episode")
    if scenes is not None and len(scenes) != len(goals):
        raise ValueError(f"got {len(goals)} goals but {len(scenes)} scenes: give one scene per episode, or none")
    options = [{"goal": goal} if scenes is None else {"goal": goal, "scene": scenes[i]} for i, goal in enumerate(goals)]
    envs: list[gym.Env] = []
    results: list[EpisodeEnd] = []
    try:
        for start in range(0, len(goals), n_parallel):
            jobs = list(zip(options[start : start + n_parallel], seeds[start : start + n_parallel], strict=True))
            while len(envs) < len(jobs):
                envs.append(env_fn())
            if start == 0:
                warn_outside_grammar(envs[0], goals)
            results += _run_batch(model, envs[: len(jobs)], jobs, deterministic)
    finally:
        for env in envs:
            env.close()
    return results


def warn_outside_grammar(env: gym.Env, goals: Sequence[str]) -> None:
    """Warn about the goals that are none of the env's goal sentences (its ``train_goals`` and ``test_goals``, as
    Playground-v1 lists them); an env that lists none is not checked.

    The env accepts such a goal, e.g. ``"grasp red"``, but its oracle never holds, so it scores 0. A goal with words
    outside the env's ``vocabulary`` is left to the env, which refuses it.
    """
    grammar = {*getattr(env.unwrapped, "train_goals", ()), *getattr(env.unwrapped, "test_goals", ())}
    words = set(getattr(env.unwrapped, "vocabulary", ()))
    outside = [goal for goal in dict.fromkeys(goals) if goal not in grammar and (not words or set(goal.split()) <= words)]
    if grammar and outside:
        shown = ", ".join(repr(goal) for goal in outside[:5]) + (f" and {len(outside) - 5} more" if len(outside) > 5 else "")
        warnings.warn(
            f"{shown} {'is' if len(outside) == 1 else 'are'} outside the env's grammar (none of its train or test goals): "
            "the env takes such a goal, but no state satisfies it, so it scores 0",
            UserWarning,
            stacklevel=3,
        )


def _run_batch(
    model: BaseAlgorithm, envs: list[gym.Env], jobs: list[tuple[dict[str, Any], int]], deterministic: bool
) -> list[EpisodeEnd]:
    observations = [env.reset(seed=int(seed), options=options)[0] for env, (options, seed) in zip(envs, jobs, strict=True)]
    final_infos: list[dict[str, Any] | None] = [None] * len(envs)
    active = list(range(len(envs)))
    while active:
        batch = {key: np.stack([observations[i][key] for i in active]) for key in observations[0]}
        actions, _ = model.predict(batch, deterministic=deterministic)
        still_active = []
        for i, action in zip(active, actions, strict=True):
            observations[i], _, terminated, truncated, info = envs[i].step(action)
            if terminated or truncated:
                final_infos[i] = info
            else:
                still_active.append(i)
        active = still_active
    return [EpisodeEnd(info, obs) for info, obs in zip(final_infos, observations, strict=True) if info is not None]
