"""The decision cache of the replay buffer: whether the reward function holds, per stored state and goal, as bits.

R changes only when it is refitted (every 1,200 episodes), so its verdict "R(s, g) > 0.5" on every stored state and
every candidate goal is computed once and kept, one bit per (episode slot, step, goal column); a batch reads bits
instead of running R on batch x candidates pairs. Each slot remembers the scorer version its bits hold for (the
reward network's ``version``, bumped by every fit and load) and how many goal columns they cover: :meth:`refresh`
rescores what is stale, so nobody has to invalidate the cache by hand. :class:`~sb3_imagine.buffers.ImagineReplayBuffer`
keeps one and says how to score (R, or the env's oracle).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch as th

# Goal columns are allocated in blocks of this many (one byte holds 8).
COLUMN_BLOCK = 64
# Episodes scored per pass when the cache is refreshed.
SCORE_CHUNK_EPISODES = 40

Goal = tuple[int, ...]  # a goal's word ids


class DecisionCache:
    """One bit per stored state and goal column: whether the goal holds there, by the scorer of some version.

    Goals get columns in the order first seen (:meth:`columns_of`); the bits of one slot and step are packed in
    bytes, bit j of byte k holding column 8k + j: with 315 goals, 40 bytes a state.

    :param n_slots: episode slots of the buffer
    :param n_rows: states per episode (T + 1)
    :param goal_length: word ids per goal
    :param device: torch device of the bits
    """

    def __init__(self, n_slots: int, n_rows: int, goal_length: int, device: th.device) -> None:
        self.n_slots = n_slots
        self.n_rows = n_rows
        self.goal_length = goal_length
        self.device = device
        self.clear()

    def clear(self) -> None:
        """Forget every column and every bit."""
        self.column_of: dict[Goal, int] = {}
        self.column_goals: list[Goal] = []
        self.n_columns_allocated = 0
        self.bits = th.zeros((self.n_slots, self.n_rows, 0), dtype=th.uint8, device=self.device)
        # Per slot: the scorer version its bits were computed at (-1: never) and how many columns they cover.
        self.scored_version = np.full(self.n_slots, -1, dtype=np.int64)
        self.scored_columns = np.zeros(self.n_slots, dtype=np.int64)

    def forget_scores(self, slots: int | slice | np.ndarray = slice(None)) -> None:
        """Mark the bits of ``slots`` (default: all) as never computed: the next :meth:`refresh` scores them anew."""
        self.scored_version[slots] = -1

    def columns_of(self, goals: Sequence[Goal]) -> np.ndarray:
        """The columns of ``goals`` (n_goals,), giving new goals new columns. When the columns of goals no longer
        asked for pile up, the cache starts over with these goals only."""
        new = [goal for goal in dict.fromkeys(goals) if goal not in self.column_of]
        if len(self.column_goals) + len(new) > self.n_columns_allocated:
            if len(self.column_goals) + len(new) > 2 * len(goals) + COLUMN_BLOCK:
                self.clear()
                new = list(dict.fromkeys(goals))
            self._grow(len(self.column_goals) + len(new))
        for goal in new:
            self.column_of[goal] = len(self.column_goals)
            self.column_goals.append(goal)
        return np.array([self.column_of[goal] for goal in goals], dtype=np.int64)

    def _grow(self, n_columns: int) -> None:
        n_bytes = -(-max(n_columns, 1) // COLUMN_BLOCK) * COLUMN_BLOCK // 8
        grown = th.zeros((self.n_slots, self.n_rows, n_bytes), dtype=th.uint8, device=self.device)
        grown[:, :, : self.bits.shape[2]] = self.bits
        self.bits = grown
        self.n_columns_allocated = n_bytes * 8

    def refresh(self, slots: np.ndarray, version: int, score: Callable[[np.ndarray, np.ndarray], th.Tensor]) -> None:
        """Score, for the episodes in ``slots``, every state against the goal columns it lacks at ``version``.

        :param slots: episode slots about to be read
        :param version: the scorer's version now
        :param score: (slots (n,), goal ids (n_goals, L)) -> (n * n_rows, n_goals) bool, the states of each slot in
            step order
        """
        n_columns = len(self.column_goals)
        stale = np.unique(slots[(self.scored_version[slots] != version) | (self.scored_columns[slots] < n_columns)])
        if len(stale) == 0:
            return
        # Slots scored at this version only lack the newest columns; the others are scored from column 0.
        first_column = np.where(self.scored_version[stale] == version, self.scored_columns[stale], 0)
        for start in np.unique(first_column):
            group = stale[first_column == start]
            for chunk in np.array_split(group, -(-len(group) // SCORE_CHUNK_EPISODES)):
                self._score(chunk, int(start), n_columns, score)
        self.scored_version[stale] = version
        self.scored_columns[stale] = n_columns

    def _score(
        self, slots: np.ndarray, first_column: int, n_columns: int, score: Callable[[np.ndarray, np.ndarray], th.Tensor]
    ) -> None:
        # Whole bytes: a byte holding both old and new columns is recomputed whole.
        first_byte = first_column // 8
        goal_ids = np.array(self.column_goals[first_byte * 8 : n_columns], dtype=np.int64).reshape(-1, self.goal_length)
        # (len(slots) * n_rows, n_goals) bool -> (len(slots), n_rows, n_bytes)
        packed = pack_bits(score(slots, goal_ids)).view(len(slots), self.n_rows, -1)
        self.bits[th.as_tensor(slots, device=self.device), :, first_byte : first_byte + packed.shape[2]] = packed

    def holds(self, slots: th.Tensor, steps: th.Tensor | None, columns: th.Tensor) -> th.Tensor:
        """The bits of ``columns`` at (``slots``, ``steps``): (batch,), (batch,) -> (batch, n_columns) bool; with
        ``steps`` None, every step of each slot: (batch, n_rows, n_columns)."""
        packed = self.bits[slots] if steps is None else self.bits[slots, steps]
        return column_bits(packed, columns)

    @property
    def nbytes(self) -> int:
        """Bytes held by the bits and the per-slot scores."""
        return self.bits.nelement() * self.bits.element_size() + int(self.scored_version.nbytes + self.scored_columns.nbytes)

    def state_dict(self, n_stored: int) -> dict[str, Any]:
        """The bits of the first ``n_stored`` slots and what they hold for, for a checkpoint (the pickled cache leaves
        the bits out)."""
        return {
            "decisions": self.bits[:n_stored].cpu().clone(),
            "scored_version": self.scored_version.copy(),
            "scored_columns": self.scored_columns.copy(),
        }

    def load_state_dict(self, state: dict[str, Any], saved_version: int, version: int) -> None:
        """Put back a :meth:`state_dict`: the slots scored at ``saved_version`` count as scored at ``version``."""
        decisions = state["decisions"]
        if decisions.shape[1:] != self.bits.shape[1:] or len(state["scored_version"]) != self.n_slots:
            raise ValueError("the decision cache does not fit this buffer: restore it into the buffer it was taken from")
        self.bits[: len(decisions)] = decisions.to(self.device)
        self.scored_version = np.where(state["scored_version"] == saved_version, version, -1).astype(np.int64)
        self.scored_columns = state["scored_columns"].copy()

    def __getstate__(self) -> dict[str, Any]:
        # The bits are recomputed by the scorer after a load (a checkpoint keeps them with state_dict).
        return {**self.__dict__, "bits": None}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.bits = th.zeros((self.n_slots, self.n_rows, self.n_columns_allocated // 8), dtype=th.uint8, device=self.device)
        self.forget_scores()


def column_bits(packed: th.Tensor, columns: th.Tensor) -> th.Tensor:
    """(..., n_bytes) uint8 packed by :func:`pack_bits` -> (..., len(columns)) bool: the bits of these columns."""
    return ((packed[..., columns // 8] >> (columns % 8).to(th.uint8)) & 1).bool()


def pack_bits(bits: th.Tensor) -> th.Tensor:
    """(n, n_bits) bool -> (n, ceil(n_bits / 8)) uint8, bit j of byte k holding column 8k + j."""
    n, n_bits = bits.shape
    padded = th.zeros((n, -(-n_bits // 8) * 8), dtype=th.uint8, device=bits.device)
    padded[:, :n_bits] = bits
    weights = (2 ** th.arange(8, device=bits.device)).to(th.uint8)
    # (n, n_bytes, 8) * (8,) summed over the bits -> (n, n_bytes)
    return (padded.view(n, -1, 8) * weights).sum(dim=2, dtype=th.uint8)


__all__ = ["DecisionCache", "column_bits", "pack_bits"]
