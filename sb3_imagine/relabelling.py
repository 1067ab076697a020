"""How the transitions of a batch get their goals and rewards: IMAGINE's hindsight relabelling rule.

The paper, Section 3.2 (Hindsight Replay, modular batch generator) and Supp. Section 11.2. The replay buffer
(:class:`~sb3_imagine.buffers.ImagineReplayBuffer`) samples the transitions and knows, for any goal, whether the
reward function holds in each of their states; the rule it is given (``relabelling_class``) picks the candidate goals
and gives each transition one of them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import torch as th


class Relabelled(NamedTuple):
    """A batch's new goals, as positions among the candidate goals (the known ones, then the imagined ones)."""

    candidates: np.ndarray  # (n_candidates,) the candidates drawn, positions among the known then imagined goals
    n_imagined: int  # of which imagined
    choice: th.Tensor  # (batch,) each transition's candidate, a position in ``candidates``
    is_positive: th.Tensor  # (batch,) whether it holds there: reward 0, else -1


class HindsightRelabelling:
    """IMAGINE's relabelling rule: candidate goals from the known and imagined goals, half of the batch positive.

    Up to ``n_candidate_goals`` candidates are drawn without replacement, ``imagined_fraction`` of them from the
    imagined goals once there are some, the rest from the known goals. Each transition then gets a candidate:
    up to ``positive_fraction`` of the batch one that holds in its state, where there is one, the others one that does
    not. Which transitions get a positive goal, and which of the goals they achieve, the paper and the reference leave
    open: both are drawn uniformly, so goals that hold in most states (the go goals: the agent is always somewhere)
    take most of the positives (RESULTS.md, "What would be tried next").

    :param n_candidate_goals: candidate goals scored per batch
    :param imagined_fraction: share of the candidates drawn from the imagined goals when there are some
    :param positive_fraction: share of the batch to relabel with a goal that holds, where possible
    """

    def __init__(self, n_candidate_goals: int, imagined_fraction: float, positive_fraction: float) -> None:
        for name, fraction in (("imagined_fraction", imagined_fraction), ("positive_fraction", positive_fraction)):
            if not 0.0 <= fraction <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {fraction}")
        if n_candidate_goals < 1:
            raise ValueError(f"n_candidate_goals must be positive, got {n_candidate_goals}")
        self.n_candidate_goals = n_candidate_goals
        self.imagined_fraction = imagined_fraction
        self.positive_fraction = positive_fraction

    def relabel(
        self,
        n_known: int,
        n_imagined: int,
        holds: Callable[[np.ndarray], th.Tensor],
        rng: np.random.Generator,
        generator: th.Generator,
    ) -> Relabelled:
        """New goals for a batch, with ``n_known`` known and ``n_imagined`` imagined goals to choose from (n_known > 0).

        :param holds: candidate positions (n_candidates,) -> (batch, n_candidates) bool: whether each holds in each
            transition's scored state
        :param rng: the buffer's generator, for the candidates
        :param generator: the buffer's torch generator (on its device), for the transitions' choices
        """
        n_from_imagined = min(n_imagined, round(self.n_candidate_goals * self.imagined_fraction)) if n_imagined else 0
        n_from_known = min(n_known, self.n_candidate_goals - n_from_imagined)
        candidates = np.concatenate(
            [
                rng.choice(n_known, size=n_from_known, replace=False),
                n_known + rng.choice(n_imagined, size=n_from_imagined, replace=False),
            ]
        ).astype(np.int64)
        choice, is_positive = self.assign(holds(candidates), generator)
        return Relabelled(candidates, n_from_imagined, choice, is_positive)

    def assign(self, positive: th.Tensor, generator: th.Generator) -> tuple[th.Tensor, th.Tensor]:
        """For each transition a candidate index and whether it holds there: (batch, n_candidates) -> (batch,), (batch,).
        Up to ``positive_fraction`` of the batch gets a candidate that holds, where there is one; the rest one that
        does not."""
        batch, device = len(positive), positive.device
        has_positive, has_negative = positive.any(dim=1), (~positive).any(dim=1)
        # The transitions to relabel positively: a random subset of those that can be (random keys, those first).
        keys = th.rand(batch, generator=generator, device=device) - has_positive.float()
        rank = th.empty(batch, dtype=th.long, device=device)
        rank[th.argsort(keys)] = th.arange(batch, device=device)
        wants_positive = has_positive & (rank < round(self.positive_fraction * batch))
        wants_positive |= ~has_negative  # nothing negative to give: all candidates hold
        # A random candidate of the wanted sign: the argmax of random keys masked by the sign.
        wanted = th.where(wants_positive[:, None], positive, ~positive)
        candidate_keys = th.rand(positive.shape, generator=generator, device=device)
        choice = th.argmax(th.where(wanted, candidate_keys, -1.0), dim=1)
        return choice, wants_positive


__all__ = ["HindsightRelabelling", "Relabelled"]
