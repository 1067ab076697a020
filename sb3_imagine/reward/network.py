"""The learned reward function R of IMAGINE ("MA-R").

Colas, Karch, Lair et al. (2020), section 3.2 and Supp. Section 11.1. R(s, g) is a binary
classifier of (final state, goal sentence) pairs, trained on what the social partner said
(:mod:`sb3_imagine.reward.trainer`); the agent's reward is 0 where R > 0.5 and -1 elsewhere.
"""

from __future__ import annotations

import torch as th
from stable_baselines3.common.torch_layers import create_mlp
from torch import nn

from sb3_imagine.language import LanguageEncoder
from sb3_imagine.reward.neural_or import pretrained_neural_or, train_neural_or
from sb3_imagine.torch_layers import GoalGate, he_uniform_init, split_objects

PRETRAINED_OR_INPUTS = 3


def binary_reward(probabilities: th.Tensor) -> th.Tensor:
    """The RL reward of IMAGINE from R's probabilities: 0.0 where R > 0.5, else -1.0 (same shape)."""
    return th.where(probabilities > 0.5, 0.0, -1.0).to(probabilities.dtype)


class RewardNetwork(nn.Module):
    """The modular-attention reward function R(s, g) = OR_i(r_i), r_i = MLP(s_obj(i) ⊙ alpha_g).

    IMAGINE (Colas et al., 2020), Supp. Section 11.1 and figure 10a. alpha_g = sigmoid(Linear(Le(g))) gates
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

    def _goal_layers(self, goal_embeddings: th.Tensor) -> tuple[th.Tensor, th.Tensor, nn.Linear]:
        """Every goal's first layer of the object MLP with its gate folded in, W (x * alpha_g) = (W * alpha_g) x:
        (n_goals * n_hidden, object_dim) weights, (n_goals * n_hidden,) bias, and the output layer."""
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
        return weights, hidden_layer.bias.repeat(n_goals), output_layer

    def pairwise(
        self, states: th.Tensor, goal_embeddings: th.Tensor, chunk_size: int = 64, goal_chunk_size: int = 16
    ) -> th.Tensor:
        """R for every (state, goal) pair in one batched pass: the hot path of hindsight relabelling.

        The gate folds into the first layer of the object MLP, W (x * alpha_g) = (W * alpha_g) x, so all
        goals' first layers stack into one matrix and each chunk of states is one matrix product,
        without the (n_states, n_goals, n_objects, object_dim) tensor of gated inputs (3.5x faster on a
        CPU). Equal to :meth:`score` on every pair up to float rounding.

        :param states: (n_states, state_dim)
        :param goal_embeddings: (n_goals, embedding_dim)
        :param chunk_size: states per matrix product
        :param goal_chunk_size: goals per matrix product: with the states', it keeps the hidden activations
            (chunk_size * n_objects, goal_chunk_size * n_hidden) in the CPU's cache, which made the pass 1.3-1.5x
            faster on the AVX2 machine with every probability unchanged (docs/benchmarks.md)
        :return: (n_states, n_goals) probabilities
        """
        objects = self._objects(states)
        weights, bias, output_layer = self._goal_layers(goal_embeddings)
        n_goals, n_hidden = len(goal_embeddings), output_layer.in_features
        # (n_states, n_objects, object_dim) -> (n_states * n_objects, object_dim)
        flat = objects.reshape(-1, self.object_dim)
        rows = chunk_size * self.n_objects
        logits = flat.new_empty((len(flat), n_goals))
        for start in range(0, len(flat), rows):
            block = flat[start : start + rows]
            for first in range(0, n_goals, goal_chunk_size):
                last = min(first + goal_chunk_size, n_goals)
                columns = slice(first * n_hidden, last * n_hidden)
                # (rows, object_dim) -> (rows, goals * n_hidden) -> (rows, goals, n_hidden) -> (rows, goals)
                hidden = th.addmm(bias[columns], block, weights[columns].T).relu_()
                logits[start : start + rows, first:last] = hidden.view(-1, last - first, n_hidden) @ output_layer.weight[0]
        object_scores = th.sigmoid(logits + output_layer.bias)
        # (n_states * n_objects, n_goals) -> (n_states, n_goals, n_objects) -> (n_states, n_goals)
        return self.or_net(object_scores.view(-1, self.n_objects, n_goals).transpose(1, 2))

    def pairwise_episodes(
        self, episodes: th.Tensor, goal_embeddings: th.Tensor, chunk_size: int = 4, goal_chunk_size: int = 32
    ) -> th.Tensor:
        """R for every state of whole episodes and every goal: :meth:`pairwise` for states that come in episodes.

        Most of an object slot keeps one value over an episode (in the Playground the object's type and colour, and
        their changes, which are 0: 70 of its 84 inputs). The first layer's product with those inputs is computed
        once per episode and object, and only the inputs that change are multiplied at every step, about a fifth of
        the work. Which inputs keep their value is read from ``episodes`` itself: an input that changes within any of
        them is multiplied at every step. Equal to :meth:`pairwise` up to float rounding (the first layer's sum is
        split in two).

        :param episodes: (n_episodes, n_rows, state_dim) states, each episode's in step order
        :param goal_embeddings: (n_goals, embedding_dim)
        :param chunk_size: episodes scored together (their logits are kept in the CPU's cache for the OR)
        :param goal_chunk_size: goals per matrix product
        :return: (n_episodes, n_rows, n_goals) probabilities
        """
        if episodes.dim() != 3:
            raise ValueError(f"episodes must have shape (n_episodes, n_rows, {self.state_dim}), got {tuple(episodes.shape)}")
        n_episodes, n_rows = episodes.shape[:2]
        # (n_episodes, n_rows, state_dim) -> (n_episodes, n_objects, n_rows, object_dim): one matrix per episode and object
        objects = self._objects(episodes.reshape(-1, episodes.shape[2])).view(n_episodes, n_rows, self.n_objects, -1)
        objects = objects.transpose(1, 2)
        weights, bias, output_layer = self._goal_layers(goal_embeddings)
        n_goals, n_hidden, output_weights = len(goal_embeddings), output_layer.in_features, output_layer.weight[0]
        changing = (objects != objects[:, :, :1]).flatten(0, 2).any(dim=0)
        steady_inputs, changing_inputs = th.nonzero(~changing).squeeze(1), th.nonzero(changing).squeeze(1)
        # (object_dim, n_goals * n_hidden) -> the rows of the inputs that keep their value, and of those that change
        steady_weights, step_weights = weights.T[steady_inputs].contiguous(), weights.T[changing_inputs].contiguous()
        probabilities = episodes.new_empty((n_episodes, n_rows, n_goals))
        # A few episodes at a time, so that their logits stay in the CPU's cache until the OR has read them.
        for first_episode in range(0, n_episodes, chunk_size):
            block = objects[first_episode : first_episode + chunk_size]
            # (episodes, n_objects, n_rows, object_dim) -> (episodes * n_objects, ...): once per episode and object,
            # the first layer's part from the inputs that keep their value
            base = th.addmm(bias, block[:, :, 0, steady_inputs].flatten(0, 1), steady_weights)
            moving = block[..., changing_inputs].flatten(0, 1)
            logits = episodes.new_empty((len(moving), n_rows, n_goals))
            for row in range(len(moving)):
                for first in range(0, n_goals, goal_chunk_size):
                    last = min(first + goal_chunk_size, n_goals)
                    columns = slice(first * n_hidden, last * n_hidden)
                    # plus, at every step, the part from the inputs that change: (n_rows, goals * n_hidden)
                    hidden = th.addmm(base[row, columns], moving[row], step_weights[:, columns]).relu_()
                    logits[row, :, first:last] = hidden.view(n_rows, last - first, n_hidden) @ output_weights
            object_scores = th.sigmoid(logits + output_layer.bias).view(len(block), self.n_objects, n_rows, n_goals)
            # (episodes, n_objects, n_rows, n_goals) -> (episodes, n_rows, n_goals, n_objects) -> R
            probabilities[first_episode : first_episode + len(block)] = self.or_net(object_scores.permute(0, 2, 3, 1))
        return probabilities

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

    def predict_episodes(self, episodes: th.Tensor, goal_ids: th.Tensor) -> th.Tensor:
        """R over the states of whole episodes x goals, without gradient (:meth:`pairwise_episodes`).

        :param episodes: (n_episodes, n_rows, state_dim) states, on the network's device
        :param goal_ids: (n_goals, max_length) word ids, on the network's device
        :return: (n_episodes, n_rows, n_goals) probabilities
        """
        with th.no_grad():
            return self.pairwise_episodes(episodes, self.embed(goal_ids))

    def forward(self, states: th.Tensor, goal_ids: th.Tensor) -> th.Tensor:
        """
        :param states: (batch, state_dim)
        :param goal_ids: (batch, max_length) word ids of each state's goal
        :return: (batch,) probabilities that the goal holds in the state
        """
        return self.score(states, self.embed(goal_ids))


__all__ = ["RewardNetwork", "binary_reward"]
