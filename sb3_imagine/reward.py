"""The learned reward function R of IMAGINE ("MA-R") and its training on the reward memory.

Colas, Karch, Lair et al. (2020), section 3.2 and Supp. Section 11. R(s, g) is a
binary classifier of (final state, goal sentence) pairs trained on what the social partner said;
the agent's reward is 0 where R > 0.5 and -1 elsewhere.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3.common.torch_layers import create_mlp
from torch import nn

from sb3_imagine.metrics import ClassificationMetrics, macro_f1
from sb3_imagine.neural_or import pretrained_neural_or, train_neural_or
from sb3_imagine.reward_memory import RewardMemory
from sb3_imagine.torch_layers import GoalGate, LanguageEncoder, he_uniform_init, split_objects

PRETRAINED_OR_INPUTS = 3


def binary_reward(probabilities: th.Tensor) -> th.Tensor:
    """The RL reward of IMAGINE from R's probabilities: 0.0 where R > 0.5, else -1.0 (same shape)."""
    return th.where(probabilities > 0.5, 0.0, -1.0).to(probabilities.dtype)


class RewardNetwork(nn.Module):
    """The modular-attention reward function R(s, g) = OR_i(r_i), r_i = MLP(s_obj(i) ⊙ alpha_g).

    IMAGINE (Colas et al., 2020), appendix 11.1 and figure 10a. alpha_g = sigmoid(Linear(Le(g))) gates
    every object slot [body, Δbody, object_i, Δobject_i]; a per-object MLP shared over objects
    scores each slot; a pre-trained, frozen neural OR combines the scores. The language encoder
    ``encoder`` is trained by this network's loss only; the policy reads its embeddings without
    gradient. The OR's weights have ``requires_grad=False``: build optimisers from the parameters
    that require gradients.

    :param vocab_size: number of word ids, padding (id 0) included
    :param n_objects: objects per state (the shipped OR takes 3; another count trains one, about 7 s)
    :param body_features: body features at the start of o_t
    :param object_features: features of one object in o_t
    :param embedding_dim: size of the goal embedding (LSTM units)
    :param hidden_dim: hidden units of the per-object MLP
    :param max_length: words per sentence
    """

    def __init__(
        self,
        vocab_size: int,
        n_objects: int = 3,
        body_features: int = 3,
        object_features: int = 39,
        embedding_dim: int = 100,
        hidden_dim: int = 100,
        max_length: int = 4,
    ) -> None:
        super().__init__()
        self.n_objects = n_objects
        self.body_features = body_features
        self.state_dim = 2 * (body_features + n_objects * object_features)
        self.object_dim = 2 * (body_features + object_features)
        self.encoder = LanguageEncoder(vocab_size, embedding_dim, max_length)
        self.cast = GoalGate(embedding_dim, self.object_dim)
        self.object_mlp = nn.Sequential(*create_mlp(self.object_dim, 1, [hidden_dim]), nn.Sigmoid())
        he_uniform_init(self.object_mlp)
        self.or_net = pretrained_neural_or() if n_objects == PRETRAINED_OR_INPUTS else train_neural_or(n_inputs=n_objects)
        # Bumped by every fit and every load: caches of goal embeddings or of R's decisions (the policy's
        # GoalEmbedder, the replay buffer) compare it with the version they were computed at.
        self.version = 0
        self.register_load_state_dict_post_hook(lambda module, incompatible_keys: module.bump_version())

    def bump_version(self) -> None:
        """Mark the weights as changed: every cache derived from R or from its encoder recomputes on next use."""
        self.version += 1

    def embed(self, goal_ids: th.Tensor) -> th.Tensor:
        """
        :param goal_ids: (n_goals, max_length) word ids
        :return: (n_goals, embedding_dim) goal embeddings
        """
        return self.encoder(goal_ids)

    def _objects(self, states: th.Tensor) -> th.Tensor:
        if states.dim() != 2 or states.shape[1] != self.state_dim:
            raise ValueError(f"states must have shape (batch, {self.state_dim}), got {tuple(states.shape)}")
        # (batch, state_dim) -> (batch, n_objects, object_dim)
        return split_objects(states, self.n_objects, self.body_features)

    def score(self, states: th.Tensor, goal_embeddings: th.Tensor) -> th.Tensor:
        """R for aligned pairs (states[i], goal i).

        :param states: (batch, state_dim)
        :param goal_embeddings: (batch, embedding_dim)
        :return: (batch,) probabilities
        """
        objects = self._objects(states)
        if goal_embeddings.shape != (len(states), self.encoder.embedding_dim):
            raise ValueError(
                f"goal embeddings must have shape ({len(states)}, {self.encoder.embedding_dim}) to match the states, "
                f"got {tuple(goal_embeddings.shape)}"
            )
        # (batch, embedding_dim) -> (batch, 1, object_dim): the same attention for every object
        attention = self.cast(goal_embeddings).unsqueeze(1)
        # (batch, n_objects, object_dim) -> (batch, n_objects)
        object_scores = self.object_mlp(objects * attention).squeeze(-1)
        return self.or_net(object_scores)

    def pairwise(self, states: th.Tensor, goal_embeddings: th.Tensor, chunk_size: int = 64) -> th.Tensor:
        """R for every (state, goal) pair in one batched pass: the hot path of hindsight relabelling.

        The gate folds into the first layer of the object MLP, W (x * alpha_g) = (W * alpha_g) x, so all
        goals' first layers stack into one matrix and each chunk of states is one matrix product,
        without the (n_states, n_goals, n_objects, object_dim) tensor of gated inputs (3.5x faster on a
        CPU). Equal to :meth:`score` on every pair up to float rounding.

        :param states: (n_states, state_dim)
        :param goal_embeddings: (n_goals, embedding_dim)
        :param chunk_size: states per matrix product (keeps the hidden activations in cache)
        :return: (n_states, n_goals) probabilities
        """
        objects = self._objects(states)
        if goal_embeddings.dim() != 2 or goal_embeddings.shape[1] != self.encoder.embedding_dim:
            raise ValueError(
                f"goal embeddings must have shape (n_goals, {self.encoder.embedding_dim}), got {tuple(goal_embeddings.shape)}"
            )
        hidden_layer, output_layer = self.object_mlp[0], self.object_mlp[2]
        assert isinstance(hidden_layer, nn.Linear) and isinstance(output_layer, nn.Linear)
        n_goals, n_hidden = len(goal_embeddings), hidden_layer.out_features
        attention = self.cast(goal_embeddings)
        # (n_goals, 1, object_dim) * (1, n_hidden, object_dim) -> (n_goals * n_hidden, object_dim)
        weights = (attention[:, None, :] * hidden_layer.weight[None]).reshape(n_goals * n_hidden, self.object_dim)
        bias = hidden_layer.bias.repeat(n_goals)
        # (n_states, n_objects, object_dim) -> (n_states * n_objects, object_dim)
        flat = objects.reshape(-1, self.object_dim)
        rows = chunk_size * self.n_objects
        logits = []
        for start in range(0, len(flat), rows):
            # (rows, object_dim) -> (rows, n_goals * n_hidden) -> (rows, n_goals, n_hidden) -> (rows, n_goals)
            hidden = th.addmm(bias, flat[start : start + rows], weights.T).relu_()
            logits.append(hidden.view(-1, n_goals, n_hidden) @ output_layer.weight[0])
        object_scores = th.sigmoid(th.cat(logits) + output_layer.bias) if logits else flat.new_zeros((0, n_goals))
        # (n_states * n_objects, n_goals) -> (n_states, n_goals, n_objects) -> (n_states, n_goals)
        return self.or_net(object_scores.view(-1, self.n_objects, n_goals).transpose(1, 2))

    def predict(self, states: th.Tensor, goal_ids: th.Tensor, batch_size: int | None = None) -> th.Tensor:
        """R over states x goals, without gradient: the one helper for scoring stored or evaluated states.

        The goals are embedded once, then :meth:`pairwise` scores the states, ``batch_size`` states
        at a time (None: all at once).

        :param states: (n_states, state_dim), on the network's device
        :param goal_ids: (n_goals, max_length) word ids, on the network's device
        :param batch_size: states per pass
        :return: (n_states, n_goals) probabilities; ``> 0.5`` is "the goal holds"
        """
        with th.no_grad():
            embeddings = self.embed(goal_ids)
            if batch_size is None:
                return self.pairwise(states, embeddings)
            chunks = [
                self.pairwise(states[start : start + batch_size], embeddings) for start in range(0, len(states), batch_size)
            ]
            return th.cat(chunks) if chunks else states.new_zeros((0, len(goal_ids)))

    def forward(self, states: th.Tensor, goal_ids: th.Tensor) -> th.Tensor:
        """
        :param states: (batch, state_dim)
        :param goal_ids: (batch, max_length) word ids of each state's goal
        :return: (batch,) probabilities that the goal holds in the state
        """
        return self.score(states, self.embed(goal_ids))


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
    held-out set (the ``n_held_out`` most recent states, at most a fifth of the memory) picks the
    weights to keep; training stops after ``patience`` epochs without improvement. The Adam state
    and the sampling generator persist across fits. Goal embeddings used by :meth:`predict` are
    cached until the next fit.

    Two departures from the reference, both off by default: ``weight_decay`` makes the optimiser
    AdamW (decoupled decay of every trained weight), which keeps the goal gates away from the
    saturated sigmoid where they stop learning; ``lr_drops`` turns the first plateaus into
    learning-rate drops: when ``patience`` runs out, training goes on from the best weights at a
    tenth of the learning rate, and stops at the plateau after the last drop. Each fit starts at
    ``learning_rate``. ``examples/train_reward.py`` uses both (README, "Learning the reward function").
    Why not torch's ``ReduceLROnPlateau``: it would time the drops the same (``mode="max"``, ``threshold=0``,
    ``patience - 1``), but a plateau here does two more things, going back to the best weights and ending the fit
    after the last drop, which it does not do; and it multiplies by 0.1 where this divides by 10, which differs in the
    last bit for some rates (3e-4 at its second drop), so fits would stop being bit-identical to earlier ones.

    :param network: the reward network (its encoder, cast and object MLP are trained, the OR is not)
    :param memory: labelled final states
    :param encode: turns goal sentences into (n_goals, max_length) word ids
    :param batch_size: goal slots per batch
    :param positive_ratio: probability that a slot is a positive example
    :param n_batches_per_epoch: batches between two held-out evaluations
    :param max_epochs: epochs per fit at most
    :param patience: epochs without held-out improvement before stopping
    :param n_held_out: most recent states held out of training for early stopping
    :param learning_rate: Adam learning rate at the start of every fit
    :param weight_decay: AdamW's decoupled weight decay (0: plain Adam, the reference)
    :param lr_drops: plateaus at which the learning rate is divided by 10 instead of stopping
    :param seed: seed of the batch sampling
    """

    def __init__(
        self,
        network: RewardNetwork,
        memory: RewardMemory,
        encode: Callable[[Sequence[str]], np.ndarray],
        batch_size: int = 512,
        positive_ratio: float = 0.2,
        n_batches_per_epoch: int = 200,
        max_epochs: int = 100,
        patience: int = 15,
        n_held_out: int = 120,
        learning_rate: float = 1e-3,
        weight_decay: float = 0.0,
        lr_drops: int = 0,
        seed: int = 0,
    ) -> None:
        for name, value in (
            ("batch_size", batch_size),
            ("n_batches_per_epoch", n_batches_per_epoch),
            ("max_epochs", max_epochs),
        ):
            if value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value}")
        if not 0.0 < positive_ratio < 1.0:
            raise ValueError(f"positive_ratio must lie in (0, 1), got {positive_ratio}")
        if patience < 1 or n_held_out < 0:
            raise ValueError(f"patience must be >= 1 and n_held_out >= 0, got {patience} and {n_held_out}")
        if not learning_rate > 0.0:
            raise ValueError(f"learning_rate must be positive, got {learning_rate}")
        if not weight_decay >= 0.0 or lr_drops < 0:
            raise ValueError(f"weight_decay and lr_drops must be non-negative, got {weight_decay} and {lr_drops}")
        self.network = network
        self.memory = memory
        self.encode = encode
        self.batch_size = batch_size
        self.positive_ratio = positive_ratio
        self.n_batches_per_epoch = n_batches_per_epoch
        self.max_epochs = max_epochs
        self.patience = patience
        self.n_held_out = n_held_out
        self.learning_rate = learning_rate
        self.lr_drops = lr_drops
        # With weight_decay=0 AdamW's update is Adam's.
        trained = [p for p in network.parameters() if p.requires_grad]
        self.optimizer = th.optim.AdamW(trained, lr=learning_rate, weight_decay=weight_decay)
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
        n_extra = max(self.batch_size - n_trainable, 0)
        slots = np.concatenate([np.arange(n_trainable), self._rng.integers(n_trainable, size=n_extra)])
        is_positive = self._rng.random(len(slots)) < self.positive_ratio
        side, goals = np.where(is_positive, 0, 1), samples.trainable[slots]
        picks = samples.offsets[side, goals] + self._rng.integers(samples.counts[side, goals])
        return slots, samples.state_ids[picks], is_positive

    def _evaluate(self, states: th.Tensor, labels: np.ndarray, goal_ids: th.Tensor) -> ClassificationMetrics:
        return macro_f1(self.network.predict(states, goal_ids).cpu().numpy() > 0.5, labels)

    def fit(self) -> RewardMetrics:
        """One reward update on the current memory; keeps the weights of the best held-out epoch.

        With no goal having both a positive and a negative among the training states, nothing is
        trained and the metrics are NaN.
        """
        start_time = time.perf_counter()
        if len(self.memory) == 0:
            raise ValueError("the reward memory is empty: add labelled final states before fitting")
        goals, labels = self.memory.known_goals, self.memory.labels
        held_out = self.memory.recent_ids(min(self.n_held_out, len(self.memory) // 5))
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
        n_epochs, epochs_since_best, drops_left = 0, 0, self.lr_drops
        self._set_learning_rate(self.learning_rate)
        while n_epochs < self.max_epochs:
            if epochs_since_best >= self.patience:
                if drops_left == 0 or best_weights is None:
                    break
                # A plateau with a drop left: go on from the best weights at a tenth of the learning rate.
                drops_left -= 1
                self.network.load_state_dict(best_weights)
                self._set_learning_rate(self.optimizer.param_groups[0]["lr"] / 10)
                epochs_since_best = 0
            for _ in range(self.n_batches_per_epoch):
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
            if score > best_score:
                best_score, best_metrics, epochs_since_best = score, metrics, 0
                best_weights = {name: value.clone() for name, value in self.network.state_dict().items()}
        # Without any defined held-out F1 the last weights stay.
        if best_weights is not None:
            self.network.load_state_dict(best_weights)
        self.network.bump_version()
        self._set_learning_rate(self.learning_rate)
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


__all__ = ["RewardMetrics", "RewardNetwork", "RewardTrainer", "binary_reward"]
