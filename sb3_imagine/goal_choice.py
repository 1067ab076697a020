"""How the goal of each episode is chosen, and which goal the agent acts on while it pursues it.

The paper, Section 3.2 (the goal generator): each episode targets a known goal half of the time and an imagined goal
the other half once some goal is imagined, uniformly within each half, and the empty goal while nothing is known.
The envs draw that goal at reset from the pool a chooser gives them (``set_goal_pool``: an auto-reset episode takes no
reset options, so the goal must come from inside the env).

:class:`GoalChooser` is that goal generator, and the interface a
:class:`~sb3_imagine.callbacks.LearnedRewardCallback` is given (``goal_chooser``). :class:`SteppingStoneChooser`
(not in the paper; docs/departures.md) chooses the same goals, and for each episode a known goal to act on first, a
stepping stone (:mod:`sb3_imagine.stepping_stones`), learned by trial; the policy is given the stone until it holds.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from sb3_imagine.buffers import ImagineReplayBuffer
from sb3_imagine.goals import FAMILIES, GoalRepertoire, family_of
from sb3_imagine.language import Vocabulary
from sb3_imagine.policies import ImaginePolicy
from sb3_imagine.stepping_stones import NO_STONE, SteppingStones, propose_stones
from sb3_imagine.subgoals import Holds, SubgoalMap, act_on, replay_counts


class GoalChooser:
    """The paper's goal generator: the goal of each episode uniformly among the known goals half of the time, among
    the imagined goals the other half once some goal is imagined; the empty goal while nothing is known.

    The callback calls :meth:`pool` whenever the repertoire changes and gives its result to every env;
    :meth:`start`, :meth:`episodes_ended` and :meth:`reward_fitted` are the points where a chooser with a rule of its
    own (:class:`SteppingStoneChooser`) learns, and :meth:`acted_goals` what ``ImagineDDPG`` acts on (None: the
    episodes' goals, as here).

    :param target_goals: if given, only these sentences are drawn (every heard goal is still known, a candidate for
        hindsight and a stepping stone)
    """

    def __init__(self, target_goals: Iterable[str] | None = None) -> None:
        if isinstance(target_goals, str):
            raise ValueError(f"target_goals must be a list of sentences, got the string {target_goals!r}; wrap it in a list")
        self.target_goals = None if target_goals is None else frozenset(target_goals)

    def pool(self, repertoire: GoalRepertoire) -> tuple[list[str], list[float] | None]:
        """The goals the envs draw targets from and their weights (None: uniform)."""
        known, imagined = repertoire.known_goals, repertoire.imagined_goals
        if self.target_goals is not None:
            known = [goal for goal in known if goal in self.target_goals]
            imagined = [goal for goal in imagined if goal in self.target_goals]
        if not known:
            return [], None
        if not imagined:
            return list(known), None
        weights = [weight / 2 for goals in (known, imagined) for weight in [1.0 / len(goals)] * len(goals)]
        return known + imagined, weights

    @staticmethod
    def family_shares(goals: list[str], weights: list[float] | None) -> dict[str, float]:
        """The share of the draws each goal family gets from a pool (logged as ``imagine/target_share_<family>``)."""
        shares = dict.fromkeys(FAMILIES, 0.0)
        for goal, weight in zip(goals, weights or [1.0 / max(len(goals), 1)] * len(goals), strict=True):
            if family_of(goal) in shares:
                shares[family_of(goal)] += weight
        return shares

    def start(
        self,
        buffer: ImagineReplayBuffer,
        policy: ImaginePolicy,
        vocabulary: Vocabulary,
        set_subgoals: Callable[[SubgoalMap | None], None],
    ) -> None:
        """Training starts: the replay buffer (whose scorer judges), the policy, the env's words, and how to make the
        policy act through subgoals (``ImagineDDPG.set_subgoals``), kept for a rule of the chooser's own."""
        self._buffer, self._policy, self._vocabulary, self._set_subgoals = buffer, policy, vocabulary, set_subgoals

    def episodes_ended(self, new_obs: dict[str, np.ndarray], dones: np.ndarray, infos: list[dict[str, Any]]) -> None:
        """Episodes ended (``dones``); ``new_obs`` holds the next episodes' first observations and goals."""

    def reward_fitted(self) -> None:
        """R was fitted anew."""

    def acted_goals(self, observation: dict[str, np.ndarray], holds: Holds) -> np.ndarray | None:
        """The goal ids the policy acts on at this step, or None for the episodes' own goals."""
        return None

    def logged(self) -> dict[str, float]:
        """What the chooser logs at the end of every rollout (name -> value)."""
        return {}

    def state_dict(self) -> dict[str, Any]:
        """What an exact resume needs of the chooser (a checkpoint keeps it)."""
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Take back a :meth:`state_dict`."""


class SteppingStoneChooser(GoalChooser):
    """The paper's goals, each pursued through a stepping stone learned by trial (:mod:`sb3_imagine.stepping_stones`).

    Not in the paper (docs/departures.md; docs/defaults.md, "Stepping stones"). After every reward fit each goal's
    candidate stones are proposed from the replay memory as R judges it; once R has been fitted, each episode's stone
    is drawn by Thompson sampling, the policy acts on it while neither it nor the goal holds (by R), and the episode's
    outcome, judged on its final state as hindsight judges (R, or the oracle with ``reward_source="oracle"``), is a
    trial of that stone. ``predict`` acts through each goal's best stone (the greedy table, set as the policy's
    ``subgoals``; ``policy.use_subgoals = False``: the flat policy).

    :param target_goals: as :class:`GoalChooser`'s
    :param seed: seed of the stones' Thompson sampling
    """

    def __init__(self, target_goals: Iterable[str] | None = None, seed: int = 0) -> None:
        super().__init__(target_goals)
        self.stones = SteppingStones(seed=seed)
        self.episode_stones: np.ndarray | None = None  # (n_envs, L) word ids of each env's stone, zeros: none

    def episodes_ended(self, new_obs: dict[str, np.ndarray], dones: np.ndarray, infos: list[dict[str, Any]]) -> None:
        """Record the ended episodes' trials and draw the next episodes' stones."""
        vocabulary, fitted = self._vocabulary, self._policy.reward_network.version > 0
        ended = np.flatnonzero(dones)
        if self.episode_stones is None:
            self.episode_stones = np.zeros_like(np.asarray(new_obs["desired_goal"], dtype=np.int64))
        finals = np.stack([infos[i]["terminal_observation"]["observation"] for i in ended])
        goal_ids = np.stack([infos[i]["terminal_observation"]["desired_goal"] for i in ended]).astype(np.int64)
        reached = self._buffer.judge(finals, goal_ids)
        for index, goal_row, success in zip(ended, goal_ids, reached, strict=True):
            goal = vocabulary.decode(goal_row)
            if goal and fitted:
                self.stones.record(goal, vocabulary.decode(self.episode_stones[index]), bool(success))
        for index in ended:
            goal = vocabulary.decode(new_obs["desired_goal"][index])
            stone = self.stones.choose(goal) if goal and fitted else NO_STONE
            self.episode_stones[index] = vocabulary.encode(stone) if stone else 0
        self.act_through_stones()

    def reward_fitted(self) -> None:
        """Each goal's candidate stones from the replay memory as R now judges it (:func:`propose_stones`)."""
        goals, counts = replay_counts(self._buffer, self._vocabulary.decode)
        if counts is not None:
            self.stones.propose(propose_stones(counts, goals, self._buffer.n_known))
        self.act_through_stones()

    def act_through_stones(self) -> None:
        """Make each goal's best stone (the stones' :meth:`~SteppingStones.table`) what ``predict`` acts through."""
        table = {goal: stone for goal, (stone, _, _) in self.stones.table().items()}
        self._set_subgoals(SubgoalMap.from_sentences(table, self._vocabulary.encode_batch) if table else None)

    def acted_goals(self, observation: dict[str, np.ndarray], holds: Holds) -> np.ndarray | None:
        """Each env's stone while neither it nor the episode's goal holds (:func:`~sb3_imagine.subgoals.act_on`)."""
        if self.episode_stones is None or not self.episode_stones.any():
            return None
        return act_on(observation["observation"], observation["desired_goal"], self.episode_stones, holds)

    def logged(self) -> dict[str, float]:
        table = self.stones.table()
        logged: dict[str, float] = {
            "stones/n_goals_through_a_stone": len(table),
            "stones/n_distinct_stones": len({stone for stone, _, _ in table.values()}),
        }
        if table:
            logged["stones/estimated_success"] = float(np.mean([s for _, s, _ in table.values()]))
            logged["stones/estimated_success_without"] = float(np.mean([s for _, _, s in table.values()]))
        return logged

    def state_dict(self) -> dict[str, Any]:
        return {"stones": self.stones.state_dict(), "episode_stones": self.episode_stones}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.stones = SteppingStones.from_state_dict(state["stones"])
        self.episode_stones = state["episode_stones"]


__all__ = ["GoalChooser", "SteppingStoneChooser"]
