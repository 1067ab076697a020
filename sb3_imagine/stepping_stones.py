"""Stepping stones: which of its own goals the agent reaches first on the way to a goal, learned by trial.

A goal such as a grow goal takes two skills in a row. The agent often has both as goals of its own (grasp a supply,
carry it) but not their composition. With stepping stones it may act on a known goal first, the *stone*, until its
reward function R says the stone holds, then on the goal itself; which stone, if any, is learned from the outcomes of
its own episodes, as R judges their final states (Help Me Explore, Akakzia et al. 2022, chains known goals the same
way; HAL, Jiang et al. 2019, uses language goals as a high level's actions).

- **Candidates** (:func:`propose_stones`, after every reward fit): for each goal, the known goals most often reached
  on the way to it in the replay memory (true one step before the goal first became true, false at the episode's
  start), among those that precede it 1.5 times as often as they hold in the episodes where it does not happen
  (a goal reached in most episodes, such as a place the agent passes, precedes everything and says nothing). Each goal
  is read together with the goals that share half its words, so that an imagined goal gets candidates and a stone
  that leads to many similar goals outranks one that leads to one.
- **Choice** (:meth:`SteppingStones.choose`): Thompson sampling per goal over its candidates and *no stone*, each
  arm's success a Beta posterior over its discounted trials (recent trials weigh more: the best stone changes as the
  policy learns), with a prior from the same stone's trials on goals that share words.
- **Acting** (:func:`sb3_imagine.subgoals.act_on`): while neither the stone nor the goal holds, by R, the policy is
  given the stone; then the goal. The replay memory stores the episode's goal, so hindsight pairs the stone's part of
  the episode with the final goal and the flat policy learns the whole skill from it.

The greedy table (each goal's best arm, :meth:`SteppingStones.table`) is what ``ImaginePolicy.predict`` acts through
(``ImaginePolicy.subgoals``); ``ImaginePolicy.use_subgoals = False`` gives the flat policy. Not in the paper
(docs/departures.md); how it was measured: docs/defaults.md, "Stepping stones".
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sb3_imagine.subgoals import PreconditionCounts

NO_STONE = ""
"""The arm of acting on the goal itself."""


def word_overlap(sentences: list[str], others: list[str] | None = None) -> np.ndarray:
    """(n, m) Jaccard overlap of the sentences' word sets with those of ``others`` (default: the sentences
    themselves, 1 on the diagonal): how much two goals share."""
    words = [set(sentence.split()) for sentence in sentences]
    other_words = words if others is None else [set(sentence.split()) for sentence in others]
    return np.array([[len(a & b) / max(len(a | b), 1) for b in other_words] for a in words]).reshape(
        len(words), len(other_words)
    )


def propose_stones(
    counts: PreconditionCounts,
    goals: list[str],
    n_known: int,
    n_candidates: int = 4,
    min_support: int = 2,
    min_lift: float = 1.5,
    min_overlap: float = 0.5,
) -> dict[str, list[str]]:
    """Each goal's candidate stones from what its replay memory reached on the way (the module's docstring): the known
    goals most often reached just before the goal first held, among those at least ``min_lift`` times as often there
    as in the episodes without the goal. Each goal is read together with its neighbours, the goals that share at least
    ``min_overlap`` of their words with it (the Jaccard index), their counts summed: a goal never reached (an imagined
    one) gets its neighbours' candidates, and a stone that leads to many similar goals outranks one that leads to one.

    :param counts: :func:`~sb3_imagine.subgoals.precondition_counts` over the replay memory, goal axes as ``goals``
    :param goals: the goals' sentences, the ``n_known`` known goals first (only they may be stones)
    :param n_known: how many of ``goals`` are known goals
    :param n_candidates: stones proposed per goal at most
    :param min_support: events a stone must have preceded
    :param min_lift: how many times more often a stone must precede the goal than hold in an episode where the goal
        does not happen (a goal reached in most episodes, such as a place the agent passes, precedes everything and
        tells nothing)
    :param min_overlap: the word overlap a neighbour needs
    :return: goal -> its candidates, the most frequent first (goals without candidates are left out)
    """
    n_goals = len(goals)
    if counts.before.shape != (n_goals, n_goals) or not 0 <= n_known <= n_goals:
        raise ValueError(f"counts are for {counts.before.shape[0]} goals, got {n_goals} sentences and n_known={n_known}")
    if counts.n_episodes == 0:
        return {}
    # (n_goals, n_goals): whose counts each goal is read from: itself and the goals sharing at least min_overlap of
    # their words with it, so that a stone that leads to many similar goals outranks one that leads to one
    sources = word_overlap(goals) >= min_overlap
    before = sources.astype(np.float64) @ counts.before  # (n_goals, n_goals) summed over each goal's sources
    events = sources.astype(np.float64) @ counts.events  # (n_goals,)
    share = before / np.maximum(events, 1)[:, None]  # of the events, the share each known goal preceded
    # The share of the episodes without those events where h holds at some step (an episode has one first event of a
    # goal at most, so before[g, h] of the episodes where h held had g's event too).
    base = np.maximum(counts.episodes_held[None, :] - before, 0) / np.maximum(counts.n_episodes - events, 1)[:, None]
    telling = (share >= min_lift * base) & (before >= min_support)
    telling[:, n_known:] = False
    np.fill_diagonal(telling, False)
    share = np.where(telling, share, 0.0)
    proposed: dict[str, list[str]] = {}
    for g in range(n_goals):
        ranked = [h for h in np.argsort(-share[g], kind="stable")[:n_candidates] if share[g, h] > 0]
        if ranked:
            proposed[goals[g]] = [goals[h] for h in ranked]
    return proposed


class SteppingStones:
    """Each goal's stepping stones, their trials and the choice among them (the module's docstring).

    :param n_candidates: stones proposed per goal at most (besides no stone)
    :param decay: each trial of a goal through a stone multiplies the earlier trials of that pair by this (recent
        outcomes weigh more; about ``1 / (1 - decay)`` trials count)
    :param prior_strength: trials at most that the same stone's outcomes on goals sharing words weigh as a prior (before
        the goal has trials of its own with it)
    :param seed: seed of the choices' generator
    """

    def __init__(self, n_candidates: int = 4, decay: float = 0.95, prior_strength: float = 10.0, seed: int = 0) -> None:
        if n_candidates < 1 or not 0.0 < decay <= 1.0 or prior_strength < 0.0:
            raise ValueError(
                f"n_candidates must be >= 1, decay in (0, 1] and prior_strength >= 0, got {n_candidates}, {decay} and "
                f"{prior_strength}"
            )
        self.n_candidates = n_candidates
        self.decay = decay
        self.prior_strength = prior_strength
        self.rng = np.random.default_rng(seed)
        self.goals: list[str] = []  # the rows: every goal with candidates or trials
        self.stones: list[str] = [NO_STONE]  # the columns: no stone, then every stone ever proposed
        self._goal_row: dict[str, int] = {}
        self._stone_column: dict[str, int] = {NO_STONE: 0}
        self.candidates = np.zeros((0, 1), dtype=bool)  # (n_goals, n_stones): the arms of each goal
        self.successes = np.zeros((0, 1))  # (n_goals, n_stones): discounted successful trials
        self.trials = np.zeros((0, 1))  # (n_goals, n_stones): discounted trials
        self._overlap = np.zeros((0, 0))  # (n_goals, n_goals) word overlap, 0 on the diagonal
        self._stone_kernel = np.ones((1, 1))  # (n_stones, n_stones) word overlap, 1 on the diagonal (no stone: itself)

    def _row(self, goal: str) -> int:
        if goal not in self._goal_row:
            self._goal_row[goal] = len(self.goals)
            self.goals.append(goal)
            self.candidates = np.vstack([self.candidates, np.eye(1, len(self.stones), dtype=bool)])
            self.successes = np.vstack([self.successes, np.zeros((1, len(self.stones)))])
            self.trials = np.vstack([self.trials, np.zeros((1, len(self.stones)))])
            row = word_overlap([goal], self.goals)  # (1, n_goals), the new goal last
            row[0, -1] = 0.0
            self._overlap = np.block([[self._overlap, row[:, :-1].T], [row]])
        return self._goal_row[goal]

    def _column(self, stone: str) -> int:
        if stone not in self._stone_column:
            self._stone_column[stone] = len(self.stones)
            self.stones.append(stone)
            for name in ("candidates", "successes", "trials"):
                array = getattr(self, name)
                setattr(self, name, np.hstack([array, np.zeros((len(array), 1), dtype=array.dtype)]))
            row = word_overlap([stone], self.stones)  # (1, n_stones), the new stone last
            row[0, -1] = 1.0
            self._stone_kernel = np.block([[self._stone_kernel, row[:, :-1].T], [row]])
        return self._stone_column[stone]

    def propose(self, proposed: dict[str, list[str]]) -> None:
        """Replace every goal's candidates by ``proposed`` (:func:`propose_stones`); their trials are kept."""
        for goal, stones in proposed.items():
            self._row(goal)
            for stone in stones:
                self._column(stone)
        self.candidates[:] = False
        self.candidates[:, 0] = True
        for goal, stones in proposed.items():
            row = self._goal_row[goal]
            for stone in stones:
                if stone != goal:
                    self.candidates[row, self._stone_column[stone]] = True

    def posterior(self) -> tuple[np.ndarray, np.ndarray]:
        """Beta parameters (alpha, beta), each (n_goals, n_stones): a pair's own discounted trials, plus up to
        ``prior_strength`` trials at the rate of the pairs that share words with it, weighted by the product of the
        goals' and the stones' word overlaps (the same stone on similar goals, similar stones on the same goal),
        fewer as the pair's own trials grow (``prior_strength / (prior_strength + own trials)`` of them)."""
        goal_kernel = self._overlap + np.eye(len(self.goals))  # (n_goals, n_goals), 1 on the diagonal
        stone_kernel = self._stone_kernel  # (n_stones, n_stones); no stone resembles only itself
        # (n_goals, n_goals) @ (n_goals, n_stones) @ (n_stones, n_stones), less the pair's own trials
        shared_successes = goal_kernel @ self.successes @ stone_kernel - self.successes
        shared_trials = goal_kernel @ self.trials @ stone_kernel - self.trials
        rate = np.where(shared_trials > 1e-9, shared_successes / np.maximum(shared_trials, 1e-9), 0.5)
        # the neighbours' weight fades as the pair's own trials grow: (n_goals, n_stones)
        weight = np.minimum(shared_trials, self.prior_strength) * self.prior_strength / (self.prior_strength + self.trials)
        alpha = 1.0 + self.successes + weight * rate
        beta = 1.0 + (self.trials - self.successes) + weight * (1.0 - rate)
        return alpha, beta

    def choose(self, goal: str) -> str:
        """A stone for an episode on ``goal`` (or :data:`NO_STONE`): Thompson sampling over its arms."""
        row = self._goal_row.get(goal)
        if row is None or self.candidates[row].sum() <= 1:
            return NO_STONE
        alpha, beta = self.posterior()
        arms = np.flatnonzero(self.candidates[row])
        draws = self.rng.beta(alpha[row, arms], beta[row, arms])
        return self.stones[int(arms[int(draws.argmax())])]

    def record(self, goal: str, stone: str, success: bool) -> None:
        """One trial: an episode on ``goal`` through ``stone`` ended with the goal holding or not, by R."""
        row, column = self._row(goal), self._column(stone)
        # Each arm's own trials decay: an arm left untried keeps its estimate (and its uncertainty).
        self.successes[row, column] *= self.decay
        self.trials[row, column] *= self.decay
        self.successes[row, column] += float(success)
        self.trials[row, column] += 1.0

    def arms(self, goal: str) -> dict[str, tuple[float, float]]:
        """A goal's arms (:data:`NO_STONE` first) -> (estimated success, discounted trials of its own)."""
        row = self._goal_row.get(goal)
        if row is None:
            return {}
        alpha, beta = self.posterior()
        return {
            self.stones[column]: (
                float(alpha[row, column] / (alpha[row, column] + beta[row, column])),
                float(self.trials[row, column]),
            )
            for column in np.flatnonzero(self.candidates[row])
        }

    def table(self) -> dict[str, tuple[str, float, float]]:
        """goal -> (its best stone, that stone's estimated success, no stone's), for the goals whose best arm is a
        stone: the posterior mean, ties going to no stone."""
        if not self.goals:
            return {}
        alpha, beta = self.posterior()
        mean = np.where(self.candidates, alpha / (alpha + beta), -1.0)
        best = mean.argmax(axis=1)  # the first maximum: no stone on a tie
        return {
            self.goals[row]: (self.stones[int(best[row])], float(mean[row, best[row]]), float(mean[row, 0]))
            for row in np.flatnonzero(best > 0)
        }

    def state_dict(self) -> dict[str, Any]:
        """Plain data (lists and numbers) that :meth:`from_state_dict` reads back, the generator's state included."""
        return {
            "n_candidates": self.n_candidates,
            "decay": self.decay,
            "prior_strength": self.prior_strength,
            "goals": list(self.goals),
            "stones": list(self.stones),
            "candidates": self.candidates.tolist(),
            "successes": self.successes.tolist(),
            "trials": self.trials.tolist(),
            "rng": self.rng.bit_generator.state,
        }

    @classmethod
    def from_state_dict(cls, state: dict[str, Any]) -> SteppingStones:
        stones = cls(int(state["n_candidates"]), float(state["decay"]), float(state["prior_strength"]))
        for stone in state["stones"]:
            stones._column(stone)
        for goal in state["goals"]:
            stones._row(goal)
        shape = (len(stones.goals), len(stones.stones))
        stones.candidates = np.asarray(state["candidates"], dtype=bool).reshape(shape)  # type: ignore[assignment]
        stones.successes = np.asarray(state["successes"], dtype=np.float64).reshape(shape)  # type: ignore[assignment]
        stones.trials = np.asarray(state["trials"], dtype=np.float64).reshape(shape)  # type: ignore[assignment]
        stones.rng.bit_generator.state = state["rng"]
        return stones

    def __getstate__(self) -> dict[str, Any]:
        # Pickled (as a model's saved data is) as plain data, so that a model saved now loads with later versions.
        return self.state_dict()

    def __setstate__(self, state: dict[str, Any]) -> None:
        if "_goal_row" in state:  # pickled with its attributes (models saved before the plain-data state)
            state = {**state, "rng": state["rng"].bit_generator.state}
        self.__dict__.update(SteppingStones.from_state_dict(state).__dict__)

    def __repr__(self) -> str:
        n_through = len(self.table())
        return f"SteppingStones({len(self.goals)} goals, {len(self.stones) - 1} stones, {n_through} goals acting through one)"


__all__ = ["NO_STONE", "SteppingStones", "propose_stones", "word_overlap"]
