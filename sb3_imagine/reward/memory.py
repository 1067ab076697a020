"""The reward memory of IMAGINE: final states labelled by what the social partner said.

The paper, Supp. Section 11.1 ("Data") and 11.2: a FIFO of at most 50,000 final states and, per known goal,
which states are positives and which are negatives.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

MEMORY_CAPACITY = 50_000  # the paper's: RewardMemory's capacity and LearnedRewardCallback's memory_capacity by default


class RewardMemory:
    """FIFO memory of final states labelled with the goals that do (+1) or do not (-1) hold there.

    At most ``capacity`` states; when full, the oldest state is overwritten and its labels go with
    it. Labels form an int8 matrix (state id, goal) of +1 / -1 / 0 (unknown); a state's id is its
    slot, stable until the state is evicted.

    Two ways to label (the social partner's modes, docs/environment.md):

    - exhaustive social partner (``negatives=None``): the partner names every true goal, so its
      silence is a negative. Every known goal not named is -1 for the state, and so is every goal
      discovered later, for all exhaustively labelled states still in memory: the partner would
      have named it, had it held.
    - explicit negatives (``one_pos_one_neg``): only the goals named are labelled; nothing is
      inferred, now or later.

    Only add states of episodes where the partner spoke: an empty ``positives`` list in the
    exhaustive mode means that no known goal holds.

    :param capacity: maximum number of states kept
    """

    def __init__(self, capacity: int = MEMORY_CAPACITY) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be a positive integer, got {capacity}")
        self.capacity = capacity
        self._goals: list[str] = []
        self._goal_index: dict[str, int] = {}
        self._states = np.zeros((0, 0), dtype=np.float32)
        self._labels = np.zeros((0, 0), dtype=np.int8)
        self._exhaustive = np.zeros(0, dtype=bool)
        self._size = 0
        self._cursor = 0  # the slot of the next write

    def __len__(self) -> int:
        return self._size

    @property
    def known_goals(self) -> tuple[str, ...]:
        """Every goal that has labelled a state (named as a positive or a negative), in discovery order."""
        return tuple(self._goals)

    @property
    def states(self) -> np.ndarray:
        """(len, state_dim) float32 states, indexed by state id (a view: do not modify)."""
        return self._states[: self._size]

    @property
    def labels(self) -> np.ndarray:
        """(len, n_goals) int8 labels +1 / -1 / 0, rows by state id, columns in ``known_goals`` order (a view)."""
        return self._labels[: self._size, : len(self._goals)]

    def goal_index(self, goal: str) -> int:
        """The column of ``goal`` in :attr:`labels`."""
        if goal not in self._goal_index:
            shown = ", ".join(repr(g) for g in self._goals[:10]) + (", ..." if len(self._goals) > 10 else "")
            raise ValueError(f"unknown goal {goal!r}; the memory knows {len(self._goals)} goals: {shown}")
        return self._goal_index[goal]

    def positive_ids(self, goal: str) -> np.ndarray:
        """Ids of the states where ``goal`` holds."""
        return np.flatnonzero(self.labels[:, self.goal_index(goal)] == 1)

    def negative_ids(self, goal: str) -> np.ndarray:
        """Ids of the states where ``goal`` does not hold."""
        return np.flatnonzero(self.labels[:, self.goal_index(goal)] == -1)

    def positive_states(self, goal: str) -> np.ndarray:
        """(n_positives, state_dim) states where ``goal`` holds."""
        return self.states[self.positive_ids(goal)]

    def negative_states(self, goal: str) -> np.ndarray:
        """(n_negatives, state_dim) states where ``goal`` does not hold."""
        return self.states[self.negative_ids(goal)]

    def recent_ids(self, n_states: int) -> np.ndarray:
        """Ids of the ``n_states`` most recently added states, oldest first."""
        if not 0 <= n_states <= self._size:
            raise ValueError(f"n_states must lie in [0, {self._size}] (the memory's size), got {n_states}")
        if n_states == 0:
            return np.zeros(0, dtype=np.int64)
        return (self._cursor - n_states + np.arange(n_states)) % self._size

    def add(self, state: np.ndarray, positives: Sequence[str], negatives: Sequence[str] | None = None) -> None:
        """Store a final state with the goals said to hold there.

        :param state: (state_dim,) final state
        :param positives: the goals that hold (the social partner's descriptions)
        :param negatives: goals said not to hold; None for the exhaustive partner, whose silence is negative
        """
        state = np.asarray(state, dtype=np.float32)
        if state.ndim != 1 or state.size == 0 or (self._states.shape[1] and state.shape[0] != self._states.shape[1]):
            expected = f"({self._states.shape[1]},)" if self._states.shape[1] else "(state_dim,)"
            raise ValueError(f"a state must have shape {expected}, got {state.shape}")
        positives = _checked_goals(positives, "positives")
        exhaustive = negatives is None
        negatives = [] if negatives is None else _checked_goals(negatives, "negatives")
        if set(positives) & set(negatives):
            raise ValueError(f"goals {sorted(set(positives) & set(negatives))} are both positive and negative")
        if self._size < self.capacity and self._size == len(self._states):
            self._grow_rows(state.shape[0])
        for goal in [*positives, *negatives]:
            self._add_goal(goal)
        slot = self._cursor
        self._states[slot] = state
        self._labels[slot] = -1 if exhaustive else 0
        self._labels[slot, [self._goal_index[g] for g in positives]] = 1
        self._labels[slot, [self._goal_index[g] for g in negatives]] = -1
        self._exhaustive[slot] = exhaustive
        self._cursor = (slot + 1) % self.capacity
        self._size = min(self._size + 1, self.capacity)

    def _grow_rows(self, state_dim: int) -> None:
        # Geometric growth up to the capacity keeps small memories (and their pickles) small.
        rows = min(self.capacity, max(1_024, 2 * len(self._states)))
        self._states = _resized(self._states, (rows, state_dim))
        self._labels = _resized(self._labels, (rows, self._labels.shape[1]))
        self._exhaustive = _resized(self._exhaustive, (rows,))

    def _add_goal(self, goal: str) -> None:
        if goal in self._goal_index:
            return
        column = len(self._goals)
        if column == self._labels.shape[1]:
            self._labels = _resized(self._labels, (len(self._labels), max(64, 2 * column)))
        self._goals.append(goal)
        self._goal_index[goal] = column
        # A goal discovered now did not hold in the exhaustively labelled states: the partner did not name it.
        self._labels[: self._size, column] = np.where(self._exhaustive[: self._size], -1, 0)


def _resized(array: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """A zero array of ``shape`` with ``array`` copied into its leading corner."""
    out = np.zeros(shape, dtype=array.dtype)
    out[tuple(slice(0, n) for n in array.shape)] = array
    return out


def _checked_goals(goals: Iterable[str], name: str) -> list[str]:
    if isinstance(goals, str):
        raise ValueError(f"{name} must be a sequence of goal sentences, got the string {goals!r}; wrap it in a list")
    checked = list(dict.fromkeys(goals))
    for goal in checked:
        if not isinstance(goal, str) or not goal:
            raise ValueError(f"{name} must hold non-empty goal sentences, got {goal!r}")
    return checked
