"""Training the learned reward function R on the reward memory, with held-out macro-F1 early stopping.

Colas, Karch, Lair et al. (2020), Supp. Section 11.2 ("Reward function training schedule"), with the
reference release's schedule and the agent's AdamW recipe (docs/departures.md). The fit's settings are one
:class:`RewardFitConfig`; the network it trains is :class:`sb3_imagine.reward.network.RewardNetwork`; the data is a
:class:`sb3_imagine.reward.memory.RewardMemory`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import torch as th
import torch.nn.functional as F

from sb3_imagine.metrics import ClassificationMetrics, macro_f1
from sb3_imagine.reward.memory import RewardMemory
from sb3_imagine.reward.network import RewardNetwork

HELD_OUT_SETS = ("recent", "spread")


@dataclass(frozen=True)
class RewardFitConfig:
    """The settings of a reward fit, and the one home of their defaults.

    The defaults are the agent's recipe (docs/defaults.md, "Learning the reward function"): the 2020 release's
    schedule (epochs of 200 batches, patience 15) with AdamW from 3e-3, decoupled weight decay 0.5 and one tenfold
    learning-rate drop. :meth:`release` is the 2020 release's fit (Adam 1e-3, no drop), :meth:`paper` the paper's
    schedule (Supp. Section 11.2: epochs of 100 batches, patience 10) with the release's optimiser; :meth:`of` reads
    a recipe by name (``train_imagine.py --reward-fit``).

    :param batch_size: goal slots per batch
    :param positive_ratio: probability that a slot is a positive example
    :param n_batches_per_epoch: batches between two held-out evaluations
    :param max_epochs: epochs per fit at most
    :param patience: epochs without held-out improvement before a learning-rate drop or the end of the fit
    :param n_held_out: states held out of training for early stopping (at most a fifth of the memory)
    :param held_out: which states: ``"recent"``, the most recent ones (the release's), or ``"spread"``, drawn anew for
        each fit uniformly over the whole memory (the final states of the whole run, as R is used on the replay memory)
    :param learning_rate: learning rate at the start of every fit
    :param weight_decay: AdamW's decoupled weight decay (0: plain Adam, the release's)
    :param lr_drops: plateaus at which the learning rate is divided by 10 instead of stopping
    :param min_improvement: held-out F1 gain over the best epoch so far that an epoch needs to count as an improvement
        (0: any gain, the reference's)
    """

    batch_size: int = 512
    positive_ratio: float = 0.2
    n_batches_per_epoch: int = 200
    max_epochs: int = 100
    patience: int = 15
    n_held_out: int = 120
    held_out: str = "recent"
    learning_rate: float = 3e-3
    weight_decay: float = 0.5
    lr_drops: int = 1
    min_improvement: float = 0.0

    def __post_init__(self) -> None:
        for name in ("batch_size", "n_batches_per_epoch", "max_epochs"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be a positive integer, got {getattr(self, name)}")
        if not 0.0 < self.positive_ratio < 1.0:
            raise ValueError(f"positive_ratio must lie in (0, 1), got {self.positive_ratio}")
        if self.patience < 1 or self.n_held_out < 0:
            raise ValueError(f"patience must be >= 1 and n_held_out >= 0, got {self.patience} and {self.n_held_out}")
        if self.held_out not in HELD_OUT_SETS:
            raise ValueError(f"unknown held_out {self.held_out!r}; choose one of {HELD_OUT_SETS}")
        if not self.learning_rate > 0.0:
            raise ValueError(f"learning_rate must be positive, got {self.learning_rate}")
        if not self.weight_decay >= 0.0 or self.lr_drops < 0:
            raise ValueError(f"weight_decay and lr_drops must be non-negative, got {self.weight_decay} and {self.lr_drops}")
        if not 0.0 <= self.min_improvement < 1.0:
            raise ValueError(f"min_improvement must lie in [0, 1), got {self.min_improvement}")

    @classmethod
    def release(cls) -> RewardFitConfig:
        """The 2020 release's fit: Adam at 1e-3 until the first plateau, on the defaults' schedule."""
        return cls(learning_rate=1e-3, weight_decay=0.0, lr_drops=0)

    @classmethod
    def paper(cls) -> RewardFitConfig:
        """The paper's schedule (Supp. Section 11.2: epochs of 100 batches, patience 10) with the release's optimiser."""
        return dataclasses.replace(cls.release(), n_batches_per_epoch=100, patience=10)

    @classmethod
    def of(cls, recipe: str) -> RewardFitConfig:
        """The fit a recipe names: ``"agent"`` (the defaults), ``"release"`` or ``"paper"``, optionally followed by
        fields that replace the recipe's, as ``"paper:max_epochs=30"`` or ``"agent:n_batches_per_epoch=4,patience=5"``.

        :raises ValueError: naming the unknown recipe or field and the known ones
        """
        name, _, replaced = recipe.partition(":")
        recipes: dict[str, Callable[[], RewardFitConfig]] = {"agent": cls, "release": cls.release, "paper": cls.paper}
        if name not in recipes:
            raise ValueError(
                f"unknown reward-fit recipe {name!r} in {recipe!r}; choose one of {', '.join(recipes)}, optionally "
                "followed by :FIELD=VALUE,... (e.g. paper:max_epochs=30)"
            )
        base = recipes[name]()
        # Each value is read as its field's type, the type of the field's value in the recipe (int, float, str).
        types = {field.name: type(getattr(base, field.name)) for field in dataclasses.fields(cls)}
        values: dict[str, Any] = {}
        for item in filter(None, replaced.split(",")):
            field, equals, value = item.partition("=")
            if field not in types or not equals:
                raise ValueError(f"{item!r} in {recipe!r} is not FIELD=VALUE with a field of {', '.join(types)}")
            try:
                values[field] = types[field](value)
            except ValueError:
                kind = "an integer" if types[field] is int else "a number"
                raise ValueError(f"{field} takes {kind}, got {value!r} in {recipe!r}") from None
        return dataclasses.replace(base, **values)


class RewardMetrics(NamedTuple):
    """What one reward fit reports (logged after every fit as ``imagine/reward_*``)."""

    f1: float  # macro over goals, held-out, for the weights kept
    precision: float
    recall: float
    n_epochs: int  # epochs run
    n_goals: int  # goals trained on (with both positives and negatives)
    n_states: int  # training states (held-out excluded)
    seconds: float


class _GoalSamples(NamedTuple):
    """Training state ids of every goal, flattened goal by goal (positives of all goals, then negatives)."""

    trainable: np.ndarray  # (n_trainable,) goal columns with both sides
    offsets: np.ndarray  # (2, n_goals): where each goal's positives (row 0) and negatives (row 1) start
    counts: np.ndarray  # (2, n_goals)
    state_ids: np.ndarray  # (n_labels,) state ids


class RewardTrainer:
    """Trains the language encoder and the reward network on the reward memory.

    The paper, Supp. Section 11.2 ("Reward function training schedule"), with the reference release's
    schedule (docs/departures.md). Batches of ``batch_size`` goal
    slots hold every trainable goal at least once (goals with both a positive and a negative), the
    rest drawn uniformly over goals; each slot is a positive with probability ``positive_ratio``,
    its state drawn uniformly among that goal's. After each epoch the macro F1 over goals on the
    held-out set (the ``n_held_out`` most recent states, at most a fifth of the memory, or as many drawn over the
    whole memory with ``held_out="spread"``) picks the
    weights to keep; training stops after ``patience`` epochs without improvement. The Adam state
    and the sampling generator persist across fits. Goal embeddings used by :meth:`predict` are
    cached until the next fit.

    The settings are a :class:`RewardFitConfig`. Two departures from the reference, both off in the release's fit
    (:meth:`RewardFitConfig.release`): ``weight_decay`` makes the optimiser AdamW (decoupled decay of every trained
    weight), which keeps the goal gates away from the saturated sigmoid where they stop learning; ``lr_drops`` turns
    the first plateaus into learning-rate drops: when ``patience`` runs out, training goes on from the best weights at
    a tenth of the learning rate, and stops at the plateau after the last drop. Each fit starts at ``learning_rate``
    (docs/defaults.md, "Learning the reward function").
    Why not torch's ``ReduceLROnPlateau``: it would time the drops the same (``mode="max"``, ``threshold=0``,
    ``patience - 1``), but a plateau here also goes back to the best weights and ends the fit after the last drop,
    which it does not do; and it multiplies by 0.1 where this divides by 10, which differs in the last bit for some
    rates (3e-4 at its second drop).

    :param network: the reward network (its encoder, cast and object MLP are trained, the OR is not)
    :param memory: labelled final states
    :param encode: turns goal sentences into (n_goals, max_length) word ids
    :param config: the fit's settings
    :param seed: seed of the batch sampling
    """

    def __init__(
        self,
        network: RewardNetwork,
        memory: RewardMemory,
        encode: Callable[[Sequence[str]], np.ndarray],
        config: RewardFitConfig,
        seed: int = 0,
    ) -> None:
        self.config = config
        self.network = network
        self.memory = memory
        self.encode = encode
        # With weight_decay=0 AdamW's update is Adam's.
        trained = [p for p in network.parameters() if p.requires_grad]
        self.optimizer = th.optim.AdamW(trained, lr=config.learning_rate, weight_decay=config.weight_decay)
        self._rng = np.random.default_rng(seed)

    @property
    def device(self) -> th.device:
        return next(self.network.parameters()).device

    def _goal_ids(self, goals: Sequence[str]) -> th.Tensor:
        ids = np.asarray(self.encode(goals))
        if ids.shape != (len(goals), self.network.encoder.max_length):
            raise ValueError(
                f"encode must return word ids of shape ({len(goals)}, {self.network.encoder.max_length}) for "
                f"{len(goals)} goals, got {ids.shape}"
            )
        return th.as_tensor(ids, dtype=th.long, device=self.device)

    def _goal_samples(self, labels: np.ndarray, train_ids: np.ndarray) -> _GoalSamples:
        n_goals = labels.shape[1]
        offsets, counts, flat = np.zeros((2, n_goals), dtype=np.int64), np.zeros((2, n_goals), dtype=np.int64), []
        # (n_train, n_goals) -> (n_goals, n_train): np.nonzero then lists each goal's states together, goals in order
        by_goal, start = labels[train_ids].T, 0
        for side, value in enumerate((1, -1)):
            goal_of, row = np.nonzero(by_goal == value)
            counts[side] = np.bincount(goal_of, minlength=n_goals)
            offsets[side] = start + np.cumsum(counts[side]) - counts[side]
            flat.append(train_ids[row])
            start += len(row)
        trainable = np.flatnonzero((counts > 0).all(axis=0))
        return _GoalSamples(trainable, offsets, counts, np.concatenate(flat))

    def _sample_batch(self, samples: _GoalSamples) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(slot positions in ``samples.trainable``, state ids, is-positive) of one batch, all (batch,)."""
        n_trainable = len(samples.trainable)
        n_extra = max(self.config.batch_size - n_trainable, 0)
        slots = np.concatenate([np.arange(n_trainable), self._rng.integers(n_trainable, size=n_extra)])
        is_positive = self._rng.random(len(slots)) < self.config.positive_ratio
        side, goals = np.where(is_positive, 0, 1), samples.trainable[slots]
        picks = samples.offsets[side, goals] + self._rng.integers(samples.counts[side, goals])
        return slots, samples.state_ids[picks], is_positive

    def _evaluate(self, states: th.Tensor, labels: np.ndarray, goal_ids: th.Tensor) -> ClassificationMetrics:
        return macro_f1(self.network.predict(states, goal_ids).cpu().numpy() > 0.5, labels)

    def fit(self) -> RewardMetrics:
        """One reward update on the current memory; keeps the weights of the best held-out epoch (with
        ``min_improvement``: of the last epoch that counted as an improvement).

        With no goal having both a positive and a negative among the training states, nothing is
        trained and the metrics are NaN.
        """
        start_time = time.perf_counter()
        if len(self.memory) == 0:
            raise ValueError("the reward memory is empty: add labelled final states before fitting")
        goals, labels = self.memory.known_goals, self.memory.labels
        n_held_out = min(self.config.n_held_out, len(self.memory) // 5)
        if self.config.held_out == "recent":
            held_out = self.memory.recent_ids(n_held_out)
        else:
            held_out = np.sort(self._rng.choice(len(self.memory), size=n_held_out, replace=False))
        train_ids = np.setdiff1d(np.arange(len(self.memory)), held_out)
        samples = self._goal_samples(labels, train_ids)
        nan_metrics = ClassificationMetrics(float("nan"), float("nan"), float("nan"))
        if len(samples.trainable) == 0:
            return RewardMetrics(*nan_metrics, 0, 0, len(train_ids), time.perf_counter() - start_time)

        states = th.as_tensor(self.memory.states)
        held_states = states[th.as_tensor(held_out)].to(self.device)
        goal_ids = self._goal_ids(goals)
        trainable_ids = goal_ids[th.as_tensor(samples.trainable, device=self.device)]
        best_score, best_metrics, best_weights = -np.inf, nan_metrics, None
        n_epochs, epochs_since_best, drops_left = 0, 0, self.config.lr_drops
        self._set_learning_rate(self.config.learning_rate)
        while n_epochs < self.config.max_epochs:
            if epochs_since_best >= self.config.patience:
                if drops_left == 0 or best_weights is None:
                    break
                # A plateau with a drop left: go on from the best weights at a tenth of the learning rate.
                drops_left -= 1
                self.network.load_state_dict(best_weights)
                self._set_learning_rate(self.optimizer.param_groups[0]["lr"] / 10)
                epochs_since_best = 0
            for _ in range(self.config.n_batches_per_epoch):
                slots, state_ids, is_positive = self._sample_batch(samples)
                # (n_trainable, embedding_dim) -> (batch, embedding_dim): the LSTM runs once per goal. index_select, not
                # [slots]: an indexing's gradient (index_put_ with accumulate) adds the rows of repeated goals in a
                # racing order on a CPU with several threads, so two 2-thread fits differed; index_select's adds in order.
                slot_index = th.as_tensor(slots, device=self.device)
                embeddings = th.index_select(self.network.embed(trainable_ids), 0, slot_index)
                probabilities = self.network.score(states[th.as_tensor(state_ids)].to(self.device), embeddings)
                targets = th.as_tensor(is_positive, dtype=th.float32, device=self.device)
                loss = F.binary_cross_entropy(probabilities, targets)
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
            n_epochs += 1
            metrics = self._evaluate(held_states, labels[held_out], goal_ids)
            # An undefined F1 (no held-out positive) never counts as an improvement.
            score = -np.inf if np.isnan(metrics.f1) else metrics.f1
            epochs_since_best += 1
            if score > best_score + self.config.min_improvement:
                best_score, best_metrics, epochs_since_best = score, metrics, 0
                best_weights = {name: value.clone() for name, value in self.network.state_dict().items()}
        # Without any defined held-out F1 the last weights stay.
        if best_weights is not None:
            self.network.load_state_dict(best_weights)
        self.network.bump_version()
        self._set_learning_rate(self.config.learning_rate)
        n_trainable = len(samples.trainable)
        return RewardMetrics(*best_metrics, n_epochs, n_trainable, len(train_ids), time.perf_counter() - start_time)

    def _set_learning_rate(self, learning_rate: float) -> None:
        for group in self.optimizer.param_groups:
            group["lr"] = learning_rate

    def state_dict(self) -> dict[str, Any]:
        """Network weights, optimiser state and sampling generator state (the memory pickles on its own)."""
        return {
            "network": self.network.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "rng": self._rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned; cached goal embeddings are dropped.

        Without its ``"network"`` entry (the weights kept elsewhere, e.g. in the policy that owns the
        network), only the optimiser and the generator are restored, and the network's ``version`` stays.
        """
        if "network" in state:
            self.network.load_state_dict(state["network"])
        self.optimizer.load_state_dict(state["optimizer"])
        self._rng.bit_generator.state = state["rng"]


__all__ = ["RewardFitConfig", "RewardMetrics", "RewardTrainer"]
