"""Goal selection by learning progress: target the goal families whose competence changes most.

Not in the paper (its Section 5 names it as future work); the CURIOUS and DECSTR agents of the same line
(Colas et al. 2019, Akakzia et al. 2021) sample their modules by absolute learning progress. Here the
modules are the goal families (the first word of a sentence: ``go``, ``grasp``, ``grow``), the competence
of a family is the agent's own judgement of its recent episodes on goals of that family, and a family is
targeted with probability eps / N + (1 - eps) LP_f / sum(LP) (uniform while no family progresses).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from typing import Any

import numpy as np

FAMILIES = ("go", "grasp", "grow")
OTHER = "other"  # sentences of no family (random imagination makes some)


def family_of(goal: str) -> str:
    """The family of a goal sentence: its first word if that is a predicate, else ``"other"``."""
    first = goal.split(" ", 1)[0]
    return first if first in FAMILIES else OTHER


class LearningProgress:
    """Per-family competence and absolute learning progress over a sliding window of judged episodes.

    :param epsilon: share of the family draws that stay uniform (exploration of the families)
    :param window: judged episodes kept per family; LP compares the mean of its newer half with the older half's
    """

    def __init__(self, epsilon: float = 0.3, window: int = 40) -> None:
        if not 0.0 <= epsilon <= 1.0:
            raise ValueError(f"epsilon must lie in [0, 1], got {epsilon}")
        if isinstance(window, bool) or not isinstance(window, int) or window < 2 or window % 2:
            raise ValueError(f"window must be an even integer >= 2, got {window!r}")
        self.epsilon = epsilon
        self.window = window
        self.outcomes: dict[str, deque[float]] = {family: deque(maxlen=window) for family in (*FAMILIES, OTHER)}

    def record(self, goal: str, success: bool) -> None:
        """Count one judged episode whose target was ``goal``."""
        self.outcomes[family_of(goal)].append(float(success))

    def competence(self) -> dict[str, float]:
        """Mean success of each family's window (NaN while it is empty)."""
        return {family: float(np.mean(o)) if o else float("nan") for family, o in self.outcomes.items()}

    def progress(self) -> dict[str, float]:
        """|mean(newer half) - mean(older half)| per family; 0 until its window is full."""
        half = self.window // 2
        result = {}
        for family, outcomes in self.outcomes.items():
            values = np.asarray(outcomes)
            result[family] = float(abs(values[half:].mean() - values[:half].mean())) if len(values) == self.window else 0.0
        return result

    def family_probabilities(self, families: Iterable[str]) -> dict[str, float]:
        """The draw probability of each of ``families`` (those with goals to target)."""
        present = list(dict.fromkeys(families))
        if not present:
            return {}
        progress = self.progress()
        total = sum(progress[f] for f in present)
        uniform = 1.0 / len(present)
        if total <= 0:
            return dict.fromkeys(present, uniform)
        return {f: self.epsilon * uniform + (1.0 - self.epsilon) * progress[f] / total for f in present}

    def goal_weights(self, goals: list[str]) -> list[float]:
        """Weights over ``goals`` summing to 1: a family by :meth:`family_probabilities`, then a goal uniformly."""
        families = [family_of(goal) for goal in goals]
        probabilities = self.family_probabilities(families)
        counts = {f: families.count(f) for f in probabilities}
        return [probabilities[f] / counts[f] for f in families]

    def state_dict(self) -> dict[str, Any]:
        return {"epsilon": self.epsilon, "window": self.window, "outcomes": {f: list(o) for f, o in self.outcomes.items()}}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.epsilon, self.window = state["epsilon"], state["window"]
        self.outcomes = {f: deque(state["outcomes"].get(f, []), maxlen=self.window) for f in (*FAMILIES, OTHER)}
