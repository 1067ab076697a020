"""What the agent's episodes show to come before each goal, and acting on a goal through a subgoal until it holds.

A grow goal takes two skills in a row: grasp a supply, then bring it to the animal or plant. The agent learns both
as goals of their own ("grasp any supply" is a train goal) but, in 7,200 episodes, not their composition
(docs/defaults.md, "Two-step skills: grow goals"). The stepping stones (:mod:`sb3_imagine.stepping_stones`) compose
them by trial, from two pieces defined here:

- **What comes before a goal** (:func:`precondition_counts`, over a replay buffer :func:`replay_counts`): in the
  stored episodes, for every goal ``g``, the first step of each episode where ``g`` becomes true (false at the
  episode's start; in the episodes the social partner said ``g`` of, since R alone mistakes where a goal holds until it
  is well fitted), and which goals held one step before, having been false at the start (reached on the way; a goal R
  says holds almost everywhere holds from the start too). Whether a goal held is read from the replay buffer's
  decision cache: R's verdicts (or the env's oracle with ``reward_source="oracle"``).
- **Acting on a subgoal** (:class:`SubgoalMap.redirect`, :func:`act_on`): while a goal's subgoal does not hold, by the
  agent's own judgement (its reward function), the policy is given the subgoal instead of the goal; once it holds, the
  goal. One redirection per step, no chains of subgoals. What the replay memory stores, and what the critic learns, is
  the episode's goal.

Not in the paper (docs/departures.md).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch as th

if TYPE_CHECKING:
    from sb3_imagine.buffers import ImagineReplayBuffer


@dataclass(frozen=True)
class PreconditionCounts:
    """What held one step before each goal first became true, summed over episodes.

    :param before: (n_goals, n_goals): ``before[g, h]``, the events of goal g (first step it holds, false at step 0)
        where goal h held one step earlier, and not at step 0
    :param events: (n_goals,) events of each goal
    :param episodes_held: (n_goals,) episodes where each goal holds at some step
    :param n_episodes: episodes counted
    """

    before: np.ndarray
    events: np.ndarray
    episodes_held: np.ndarray
    n_episodes: int = 0

    def __add__(self, other: PreconditionCounts) -> PreconditionCounts:
        return PreconditionCounts(
            self.before + other.before,
            self.events + other.events,
            self.episodes_held + other.episodes_held,
            self.n_episodes + other.n_episodes,
        )


def precondition_counts(bits: th.Tensor, lengths: th.Tensor, confirmed: np.ndarray | None = None) -> PreconditionCounts:
    """Count, in a batch of episodes, what held one step before each goal first became true.

    :param bits: (n_episodes, T + 1, n_goals) bool: whether each goal holds in each state (step 0 the reset state)
    :param lengths: (n_episodes,) steps of each episode (states after ``length`` are not read)
    :param confirmed: (n_episodes, n_goals) bool: count a goal's event only in the episodes where this is true (the
        social partner said the goal at the end); None: in every episode
    """
    if bits.ndim != 3:
        raise ValueError(f"bits must be (n_episodes, T + 1, n_goals), got shape {tuple(bits.shape)}")
    n_rows = bits.shape[1]
    valid = th.arange(n_rows, device=bits.device)[None, :] <= lengths[:, None]  # (n, T + 1)
    held = bits & valid[:, :, None]
    became = held[:, 1:] & ~held[:, :-1]  # (n, T, n_goals): false at t - 1, true at t
    first = became & (th.cumsum(became.to(th.int32), dim=1) == 1) & ~held[:, :1]
    if confirmed is not None:
        first &= th.as_tensor(np.asarray(confirmed, dtype=bool), device=bits.device)[:, None, :]
    n_goals = bits.shape[2]
    # before[g, h] = sum over episodes and steps of first[., t, g] * held[., t - 1, h] * (not held[., 0, h]): h reached
    # on the way to g, not true from the start (as a goal R says holds almost everywhere is)
    reached_before = held[:, :-1] & ~held[:, :1]
    before = first.reshape(-1, n_goals).T.float() @ reached_before.reshape(-1, n_goals).float()
    return PreconditionCounts(
        before=before.cpu().numpy().astype(np.int64),
        events=first.sum(dim=(0, 1)).cpu().numpy().astype(np.int64),
        episodes_held=held.any(dim=1).sum(dim=0).cpu().numpy().astype(np.int64),
        n_episodes=int(bits.shape[0]),
    )


Holds = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""(states (n, state_dim), goal ids (n, L)) -> (n,) bool: whether each goal holds in its state, by the agent's judge."""


@dataclass(frozen=True)
class SubgoalMap:
    """Goals and their subgoals, as sentences and as word ids (the rows the policy reads).

    :param goals: the goals that have a subgoal
    :param subgoals: each one's subgoal
    :param goal_ids: (n, L) word ids of ``goals``
    :param subgoal_ids: (n, L) word ids of ``subgoals``
    """

    goals: tuple[str, ...]
    subgoals: tuple[str, ...]
    goal_ids: np.ndarray
    subgoal_ids: np.ndarray

    @classmethod
    def from_sentences(cls, subgoals: dict[str, str], encode: Callable[[list[str]], np.ndarray]) -> SubgoalMap:
        goals = tuple(subgoals)
        firsts = tuple(subgoals[goal] for goal in goals)
        return cls(
            goals, firsts, np.asarray(encode(list(goals)), dtype=np.int64), np.asarray(encode(list(firsts)), dtype=np.int64)
        )

    def __post_init__(self) -> None:
        if not (len(self.goals) == len(self.subgoals) == len(self.goal_ids) == len(self.subgoal_ids)):
            raise ValueError("a SubgoalMap needs as many goals, subgoals and rows of word ids of each")

    def __len__(self) -> int:
        return len(self.goals)

    def as_dict(self) -> dict[str, str]:
        """goal -> subgoal"""
        return dict(zip(self.goals, self.subgoals, strict=True))

    def to_json(self) -> dict[str, list]:
        """Plain lists, for a model's saved data (:meth:`from_json` reads them back)."""
        return {
            "goals": list(self.goals),
            "subgoals": list(self.subgoals),
            "goal_ids": self.goal_ids.tolist(),
            "subgoal_ids": self.subgoal_ids.tolist(),
        }

    @classmethod
    def from_json(cls, data: dict[str, list]) -> SubgoalMap:
        length = len(data["goal_ids"][0]) if data["goal_ids"] else 0
        return cls(
            tuple(data["goals"]),
            tuple(data["subgoals"]),
            np.asarray(data["goal_ids"], dtype=np.int64).reshape(-1, length),
            np.asarray(data["subgoal_ids"], dtype=np.int64).reshape(-1, length),
        )

    def redirect(self, observation: dict[str, Any], holds: Holds) -> dict[str, Any]:
        """The observation with each goal replaced by its subgoal where neither holds yet (:func:`act_on`; a copy, the
        input is not changed). Goals without a subgoal pass unchanged."""
        goal_ids = np.asarray(observation["desired_goal"])
        flat = goal_ids.reshape(-1, goal_ids.shape[-1]).astype(np.int64)
        # (n, n_mapped): which mapped goal each row is
        match = (flat[:, None, :] == self.goal_ids[None, :, :]).all(axis=2)
        if not match.any():
            return observation
        stone_ids = np.where(match.any(axis=1)[:, None], self.subgoal_ids[match.argmax(axis=1)], 0)
        states = np.asarray(observation["observation"]).reshape(len(flat), -1)
        acted = act_on(states, flat, stone_ids, holds)
        return {**observation, "desired_goal": acted.reshape(goal_ids.shape).astype(goal_ids.dtype)}


def act_on(states: np.ndarray, goal_ids: np.ndarray, stone_ids: np.ndarray, holds: Holds) -> np.ndarray:
    """The goal each row is acted on: its stone while neither the stone nor the goal holds, by ``holds``; else its goal.

    :param states: (n, state_dim)
    :param goal_ids: (n, L) word ids of the episodes' goals
    :param stone_ids: (n, L) word ids of their stones, all padding (zeros) for no stone
    :return: (n, L) word ids
    """
    rows = np.flatnonzero(np.any(stone_ids != 0, axis=1))
    acted = np.array(goal_ids, dtype=np.int64, copy=True)
    if len(rows) == 0:
        return acted
    # one call for both: (2 * n_rows, state_dim), (2 * n_rows, L) -> (2 * n_rows,)
    verdicts = np.asarray(
        holds(np.concatenate([states[rows], states[rows]]), np.concatenate([stone_ids[rows], goal_ids[rows]])), dtype=bool
    )
    pending = ~verdicts[: len(rows)] & ~verdicts[len(rows) :]
    acted[rows[pending]] = stone_ids[rows[pending]]
    return acted


def total_counts(batches: Iterable[tuple[th.Tensor, th.Tensor, np.ndarray | None]]) -> PreconditionCounts | None:
    """:func:`precondition_counts` summed over batches of (bits, lengths, confirmed); None without a batch."""
    total: PreconditionCounts | None = None
    for bits, lengths, confirmed in batches:
        counts = precondition_counts(bits, lengths, confirmed)
        total = counts if total is None else total + counts
    return total


def replay_counts(
    buffer: ImagineReplayBuffer, decode: Callable[[np.ndarray], str]
) -> tuple[list[str], PreconditionCounts | None]:
    """A replay buffer's candidate goals (known, then imagined) and their :class:`PreconditionCounts` over its
    episodes, as its scorer judges them, a goal's events counted in the episodes the partner said it of.

    :param decode: word ids (L,) -> sentence (``Vocabulary.decode``)
    """
    goals = [decode(ids) for ids in buffer.candidate_ids]
    said = buffer.described(goals)
    return goals, total_counts((bits, lengths, said[slots]) for slots, bits, lengths in buffer.candidate_bits())


__all__ = ["PreconditionCounts", "SubgoalMap", "act_on", "precondition_counts", "replay_counts", "total_counts"]
