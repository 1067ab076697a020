"""Which stored episodes reached which goal, by the social partner's word: the index of goal-balanced sampling.

The paper, Section 3.2 (modular batch generator): a batch draws a goal uniformly among the goals some stored episode
reached, then an episode that reached it. :class:`~sb3_imagine.buffers.ImagineReplayBuffer` keeps one.
"""

from __future__ import annotations

import numpy as np

STALE_PREFIX = 4096
"""Overwritten episodes a goal's list keeps at its start before they are dropped (skipping them is cheaper)."""


class ReachedGoals:
    """Per goal the social partner said of an episode's final state, the episodes that reached it, oldest first.

    Episodes are numbered in the order they started; those overwritten in the replay buffer's ring (numbers below
    ``oldest_valid``) are a prefix of each list, skipped as they are met and dropped now and then.
    """

    def __init__(self) -> None:
        self.episodes: dict[str, list[int]] = {}
        self.start: dict[str, int] = {}  # each list's first episode still stored

    def add(self, episode: int, goals: list[str]) -> None:
        """Episode ``episode`` reached ``goals``."""
        for goal in goals:
            self.episodes.setdefault(goal, []).append(episode)
            self.start.setdefault(goal, 0)

    def clear(self) -> None:
        self.episodes.clear()
        self.start.clear()

    def sample(self, batch_size: int, oldest_valid: int, rng: np.random.Generator) -> np.ndarray | None:
        """``batch_size`` episodes: a goal uniformly among the reached ones, then an episode that reached it; None when
        no stored episode reached a goal."""
        reached = [goal for goal in self.episodes if self._prune(goal, oldest_valid)]
        if not reached:
            return None
        chosen = rng.integers(len(reached), size=batch_size)
        episodes = np.empty(batch_size, dtype=np.int64)
        for index in np.unique(chosen):
            where = np.flatnonzero(chosen == index)
            candidates, start = self.episodes[reached[index]], self.start[reached[index]]
            episodes[where] = [candidates[i] for i in rng.integers(start, len(candidates), size=len(where))]
        return episodes

    def said(self, sentences: list[str], oldest_valid: int, n_slots: int) -> np.ndarray:
        """(n_slots, len(sentences)) bool: whether each sentence was said of the episode stored in each slot (episode
        e in slot e % n_slots)."""
        said = np.zeros((n_slots, len(sentences)), dtype=bool)
        for column, sentence in enumerate(sentences):
            episodes = np.asarray(self.episodes.get(sentence, []), dtype=np.int64)
            episodes = episodes[episodes >= oldest_valid]
            said[episodes % n_slots, column] = True
        return said

    def _prune(self, goal: str, oldest_valid: int) -> bool:
        """Skip the episodes of this goal that were overwritten; whether one is left."""
        episodes, start = self.episodes[goal], self.start[goal]
        while start < len(episodes) and episodes[start] < oldest_valid:
            start += 1
        if start > STALE_PREFIX:
            del episodes[:start]
            start = 0
        self.start[goal] = start
        return start < len(episodes)


__all__ = ["STALE_PREFIX", "ReachedGoals"]
