"""Network components of IMAGINE: the language encoder, goal-gated deep sets, and the neural OR.

Colas, Karch, Lair et al. (2020), "Language as a Cognitive Tool to Imagine Goals in
Curiosity-Driven Exploration", section 3.2 and appendix 11.1. The reward network (``reward.py``)
and the modular-attention actor and critic (``policies.py``) are assembled from these parts.

Module weights are drawn from torch's global generator, as in SB3 (seed it with
``stable_baselines3.common.utils.set_random_seed``); :func:`train_neural_or` uses its own seeded
generators.

Regenerate the shipped neural-OR weights with ``python -m sb3_imagine.torch_layers``.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3.common.torch_layers import create_mlp
from torch import nn

from sb3_imagine.language import PAD_ID

NEURAL_OR_PATH = Path(__file__).with_name("data") / "neural_or.pt"
# The OR's output is squeezed into [0.01, 0.99] so that the reward's cross-entropy never saturates.
OR_MARGIN = 0.01


def he_uniform_init(module: nn.Module) -> None:
    """He-uniform weights (ReLU gain) and zero biases for every linear layer of ``module``.

    :param module: the network whose ``nn.Linear`` layers are re-initialised in place
    """
    for layer in module.modules():
        if isinstance(layer, nn.Linear):
            nn.init.kaiming_uniform_(layer.weight, nonlinearity="relu")
            if layer.bias is not None:
                nn.init.zeros_(layer.bias)


class LanguageEncoder(nn.Module):
    """The language encoder Le: an LSTM over one-hot words whose last output embeds the sentence.

    IMAGINE (Colas et al., 2020), appendix 11.1. Sentences are padded at the end to ``max_length``
    words; padding is an all-zero input vector and the LSTM runs over every step (no packing), from
    a zero initial state. Weights are drawn from U(-0.1, 0.1) and biases are zero, as in the reference.

    :param vocab_size: number of word ids, padding (id 0) included
    :param embedding_dim: LSTM units, which is the size of the sentence embedding
    :param max_length: number of words (steps) of every sentence
    """

    not_padding: th.Tensor

    def __init__(self, vocab_size: int, embedding_dim: int = 100, max_length: int = 4) -> None:
        super().__init__()
        for name, value in (("vocab_size", vocab_size), ("embedding_dim", embedding_dim), ("max_length", max_length)):
            if value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value}")
        self.vocab_size = vocab_size
        self.embedding_dim = embedding_dim
        self.max_length = max_length
        self.lstm = nn.LSTM(vocab_size, embedding_dim, batch_first=True)
        for name, param in self.lstm.named_parameters():
            if name.startswith("weight"):
                nn.init.uniform_(param, -0.1, 0.1)
            else:
                nn.init.zeros_(param)
        # Multiplies one-hot words so that the padding word is the zero vector whatever its encoding.
        not_padding = th.ones(vocab_size)
        not_padding[PAD_ID] = 0.0
        self.register_buffer("not_padding", not_padding, persistent=False)

    def forward(self, goal_ids: th.Tensor) -> th.Tensor:
        """Embed sentences given as word ids.

        :param goal_ids: (batch, max_length) word ids, of an integer or float dtype (floats are rounded)
        :return: (batch, embedding_dim) sentence embeddings
        """
        # (batch, max_length) -> (batch, max_length, vocab_size)
        return self.forward_one_hot(F.one_hot(self.word_ids(goal_ids), self.vocab_size).float())

    def word_ids(self, goal_ids: th.Tensor) -> th.Tensor:
        """Check and convert goal ids: (batch, max_length) of an integer or float dtype -> long (floats rounded).

        The range check reads values back to the host; on a GPU it would sync every gradient step, so there
        an out-of-range id is left to one_hot's device-side assertion.
        """
        if goal_ids.dim() != 2 or goal_ids.shape[1] != self.max_length:
            raise ValueError(f"goal ids must have shape (batch, {self.max_length}), got {tuple(goal_ids.shape)}")
        ids = goal_ids.round().long() if goal_ids.is_floating_point() else goal_ids.long()
        if ids.numel() > 0 and ids.device.type == "cpu" and (ids.min() < 0 or ids.max() >= self.vocab_size):
            raise ValueError(f"goal ids must lie in [0, {self.vocab_size}), got values in [{ids.min()}, {ids.max()}]")
        return ids

    def forward_one_hot(self, words: th.Tensor) -> th.Tensor:
        """Embed sentences given as one-hot words (e.g. SB3's one-hot ``MultiDiscrete`` observation, reshaped).

        :param words: (batch, max_length, vocab_size) one-hot words; the padding column is ignored
        :return: (batch, embedding_dim) sentence embeddings
        """
        if words.dim() != 3 or words.shape[1:] != (self.max_length, self.vocab_size):
            raise ValueError(
                f"one-hot words must have shape (batch, {self.max_length}, {self.vocab_size}), got {tuple(words.shape)}"
            )
        outputs, _ = self.lstm(words * self.not_padding)
        # (batch, max_length, embedding_dim) -> (batch, embedding_dim): the output after the last word slot
        return outputs[:, -1]


def split_objects(states: th.Tensor, n_objects: int = 3, body_features: int = 3) -> th.Tensor:
    """Cut states s = [o_t, o_t - o_0] into one slot per object: [body, Δbody, object_i, Δobject_i].

    The paper, Supp. Section 11.2 (and docs/environment.md): o_t is the body's features followed by
    ``n_objects`` blocks of equal size.

    :param states: (..., state_dim) states, state_dim = 2 * (body_features + n_objects * object_features)
    :param n_objects: number of object blocks in o_t
    :param body_features: number of body features at the start of o_t
    :return: (..., n_objects, 2 * (body_features + object_features)); (batch, 240) -> (batch, 3, 84) in the Playground
    """
    state_dim = states.shape[-1]
    object_block = state_dim // 2 - body_features
    if n_objects < 1 or body_features < 0 or state_dim % 2 or object_block <= 0 or object_block % n_objects:
        raise ValueError(
            f"a state of {state_dim} values cannot be split into 2 x ({body_features} body features + {n_objects} "
            "equal object blocks); check n_objects and body_features"
        )
    obs_dim, object_features = state_dim // 2, object_block // n_objects
    leading = states.shape[:-1]
    current, delta = states[..., :obs_dim], states[..., obs_dim:]
    # (..., body_features) -> (..., n_objects, body_features): every slot sees the body
    body_shape = (*leading, n_objects, body_features)
    body = current[..., :body_features].unsqueeze(-2).expand(body_shape)
    body_delta = delta[..., :body_features].unsqueeze(-2).expand(body_shape)
    # (..., n_objects * object_features) -> (..., n_objects, object_features)
    objects = current[..., body_features:].reshape(*leading, n_objects, object_features)
    objects_delta = delta[..., body_features:].reshape(*leading, n_objects, object_features)
    return th.cat([body, body_delta, objects, objects_delta], dim=-1)


class GoalGate(nn.Module):
    """Gated attention: a goal embedding cast to a vector of gates in (0, 1), one per input feature.

    IMAGINE (Colas et al., 2020), section 3.2: alpha_g = sigmoid(Linear(g)), applied by a Hadamard product.

    :param goal_dim: size of the goal embedding
    :param features_dim: number of features to gate
    """

    def __init__(self, goal_dim: int, features_dim: int) -> None:
        super().__init__()
        self.linear = nn.Linear(goal_dim, features_dim)
        he_uniform_init(self)

    def forward(self, goal_embedding: th.Tensor) -> th.Tensor:
        """
        :param goal_embedding: (batch, goal_dim)
        :return: (batch, features_dim) gates in (0, 1)
        """
        return th.sigmoid(self.linear(goal_embedding))


class GatedDeepSet(nn.Module):
    """Modular attention: goal-gated object slots, a shared encoder, a sum over objects, and a head.

    IMAGINE (Colas et al., 2020), section 3.2 and Supp. Sections 11.1-11.2. Reference architectures:

    - actor: object_dim=84, encoder_arch=[256, 252], head_arch=[256], output_dim=3, squash_output=True
    - critic: object_dim=87 (the caller appends the action to every slot), encoder_arch=[256, 261],
      head_arch=[256], output_dim=1, squash_output=False

    The sum makes the output invariant to the order of the objects.

    :param goal_dim: size of the goal embedding
    :param object_dim: features of one object slot
    :param encoder_arch: layer sizes of the shared per-object encoder (ReLU after every layer, last one included)
    :param head_arch: hidden layer sizes of the head (ReLU)
    :param output_dim: size of the output layer
    :param squash_output: apply tanh to the output
    """

    def __init__(
        self,
        goal_dim: int,
        object_dim: int,
        encoder_arch: Sequence[int],
        head_arch: Sequence[int],
        output_dim: int,
        squash_output: bool = False,
    ) -> None:
        super().__init__()
        if len(encoder_arch) == 0:
            raise ValueError("encoder_arch must have at least one layer: its last size is what is summed over objects")
        if output_dim < 1:
            raise ValueError(f"output_dim must be a positive integer, got {output_dim}")
        self.object_dim = object_dim
        self.gate = GoalGate(goal_dim, object_dim)
        self.encoder = nn.Sequential(*create_mlp(object_dim, -1, list(encoder_arch)))
        self.head = nn.Sequential(*create_mlp(encoder_arch[-1], output_dim, list(head_arch), squash_output=squash_output))
        he_uniform_init(self.encoder)
        he_uniform_init(self.head)

    def forward(self, objects: th.Tensor, goal_embedding: th.Tensor) -> th.Tensor:
        """
        :param objects: (batch, n_objects, object_dim) object slots
        :param goal_embedding: (batch, goal_dim)
        :return: (batch, output_dim)
        """
        if objects.dim() != 3 or objects.shape[-1] != self.object_dim or objects.shape[0] != goal_embedding.shape[0]:
            raise ValueError(
                f"expected objects of shape (batch, n_objects, {self.object_dim}) and goal embeddings of shape "
                f"(batch, goal_dim) with the same batch, got {tuple(objects.shape)} and {tuple(goal_embedding.shape)}"
            )
        # (batch, goal_dim) -> (batch, 1, object_dim): the same gates for every object slot
        attention = self.gate(goal_embedding).unsqueeze(1)
        # (batch, n_objects, object_dim) -> (batch, n_objects, latent) -> (batch, latent)
        latent = self.encoder(objects * attention).sum(dim=1)
        return self.head(latent)


class GatedFlat(nn.Module):
    """Flat attention ("FA" baseline): the goal gates the whole input, then an MLP.

    IMAGINE (Colas et al., 2020), Section 4 (Figure 4) and Supp. Section 11.2. Reference: input_dim=240
    (actor) or 243 (critic, state and action), net_arch=[256, 256], output_dim 3 with tanh or 1.

    :param goal_dim: size of the goal embedding
    :param input_dim: size of the flat input
    :param net_arch: hidden layer sizes (ReLU)
    :param output_dim: size of the output layer
    :param squash_output: apply tanh to the output
    """

    def __init__(
        self, goal_dim: int, input_dim: int, net_arch: Sequence[int], output_dim: int, squash_output: bool = False
    ) -> None:
        super().__init__()
        if output_dim < 1:
            raise ValueError(f"output_dim must be a positive integer, got {output_dim}")
        self.input_dim = input_dim
        self.gate = GoalGate(goal_dim, input_dim)
        self.mlp = nn.Sequential(*create_mlp(input_dim, output_dim, list(net_arch), squash_output=squash_output))
        he_uniform_init(self.mlp)

    def forward(self, inputs: th.Tensor, goal_embedding: th.Tensor) -> th.Tensor:
        """
        :param inputs: (batch, input_dim)
        :param goal_embedding: (batch, goal_dim)
        :return: (batch, output_dim)
        """
        if inputs.dim() != 2 or inputs.shape[1] != self.input_dim or inputs.shape[0] != goal_embedding.shape[0]:
            raise ValueError(
                f"expected inputs of shape (batch, {self.input_dim}) and goal embeddings of shape (batch, goal_dim) "
                f"with the same batch, got {tuple(inputs.shape)} and {tuple(goal_embedding.shape)}"
            )
        return self.mlp(inputs * self.gate(goal_embedding))


class NeuralOR(nn.Module):
    """A differentiable OR: close to 1 when some input exceeds 0.5, close to 0 when none does.

    IMAGINE (Colas et al., 2020), appendix 11.1: Linear(n -> 16) tanh Linear(16 -> 16) tanh
    Linear(16 -> 1) sigmoid, the output rescaled to 0.98 y + 0.01. It is trained once
    (:func:`train_neural_or`) and then frozen: use :func:`pretrained_neural_or`.

    Unlike the reference, the network reads its inputs sorted in decreasing order, so that it is
    exactly symmetric and the reward exactly invariant to the order of objects. The reference's
    plain MLP is not: trained with the same recipe, permuting its inputs moves its output by up
    to 0.045 and flips its decision on 0.18% of U[0, 1]^3. Sorting also lifts its accuracy on
    U[0, 1]^3 from 97.5-97.9% (the paper's 97.8%) to 98.7-98.9%.

    :param n_inputs: number of values combined (objects)
    :param hidden_dim: units of the two hidden layers
    """

    def __init__(self, n_inputs: int = 3, hidden_dim: int = 16) -> None:
        super().__init__()
        self.n_inputs = n_inputs
        self.net = nn.Sequential(
            nn.Linear(n_inputs, hidden_dim),
            nn.Tanh(),
            nn.Linear(hidden_dim, hidden_dim),
            nn.Tanh(),
            nn.Linear(hidden_dim, 1),
            nn.Sigmoid(),
        )

    def forward(self, values: th.Tensor) -> th.Tensor:
        """
        :param values: (..., n_inputs) values in [0, 1]
        :return: (...) their soft OR, in [0.01, 0.99]
        """
        ordered = values.sort(dim=-1, descending=True).values
        return OR_MARGIN + (1.0 - 2.0 * OR_MARGIN) * self.net(ordered).squeeze(-1)

    def freeze(self) -> NeuralOR:
        """Stop gradients to the weights (``requires_grad=False``) and switch to eval mode; returns ``self``."""
        self.requires_grad_(False)
        return self.eval()


def neural_or_accuracy(or_net: NeuralOR, n_samples: int = 100_000, seed: int = 0) -> float:
    """Share of points of U[0, 1]^n where ``or_net`` thresholded at 0.5 agrees with max > 0.5.

    :param or_net: the network to evaluate
    :param n_samples: number of uniform test points
    :param seed: seed of the test points
    :return: accuracy in [0, 1]
    """
    rng = np.random.default_rng(seed)
    device = next(or_net.parameters()).device
    points = th.as_tensor(rng.uniform(0.0, 1.0, size=(n_samples, or_net.n_inputs)), dtype=th.float32, device=device)
    with th.no_grad():
        agree = (or_net(points) > 0.5) == (points.max(dim=1).values > 0.5)
    return agree.float().mean().item()


def train_neural_or(
    seed: int = 0,
    n_inputs: int = 3,
    n_samples: int = 500_000,
    n_epochs: int = 15,
    batch_size: int = 1_000,
    learning_rate: float = 5e-3,
    weight_decay: float = 1e-3,
    lr_decay_every: int = 8,
) -> NeuralOR:
    """Train the neural OR with the reference recipe, on one thread; the result is frozen (about 7 s on a CPU core).

    Balanced data: positives uniform on [0, 1]^n with some coordinate above 0.5 (rejection sampling),
    negatives uniform on [0, 0.5]^n; binary cross-entropy on the rescaled output; Adam with L2 weight
    decay; the learning rate divided by 10 every ``lr_decay_every`` epochs. The reference does not
    state its minibatch size; we use 1,000 (98.7-98.8% accuracy on U[0, 1]^3 for seeds 0-3; 256 and
    5,000 give 98.7-98.9% too, whereas the unsorted network of seed 0 stays below 97% at 5,000).

    :param seed: seed of the data, the shuffling and the initial weights
    :param n_inputs: number of values combined
    :param n_samples: training points, half positive and half negative
    :param n_epochs: passes over the data
    :param batch_size: minibatch size
    :param learning_rate: initial Adam learning rate
    :param weight_decay: L2 penalty (Adam's ``weight_decay``)
    :param lr_decay_every: epochs between two divisions of the learning rate by 10
    :return: the trained, frozen network
    """
    rng = np.random.default_rng(seed)
    generator = th.Generator().manual_seed(seed)
    n_positives = n_samples // 2
    n_negatives = n_samples - n_positives
    positives = np.empty((0, n_inputs))
    while len(positives) < n_positives:
        candidates = rng.uniform(0.0, 1.0, size=(2 * n_positives, n_inputs))
        positives = np.concatenate([positives, candidates[candidates.max(axis=1) > 0.5]])
    negatives = rng.uniform(0.0, 0.5, size=(n_negatives, n_inputs))
    inputs = th.as_tensor(np.concatenate([positives[:n_positives], negatives]), dtype=th.float32)
    targets = th.cat([th.ones(n_positives), th.zeros(n_negatives)])

    with th.random.fork_rng(devices=[]):  # the default initialisation must not consume the global generator
        or_net = NeuralOR(n_inputs)
    for layer in or_net.net:
        if isinstance(layer, nn.Linear):
            # U(+-1 / sqrt(fan_in)), torch's default weight distribution (with Glorot-uniform, TensorFlow's
            # default, the unsorted network of seed 0 stayed at 96.9%).
            bound = layer.in_features**-0.5
            nn.init.uniform_(layer.weight, -bound, bound, generator=generator)
            nn.init.zeros_(layer.bias)
    optimizer = th.optim.Adam(or_net.parameters(), lr=learning_rate, weight_decay=weight_decay)
    scheduler = th.optim.lr_scheduler.StepLR(optimizer, step_size=lr_decay_every, gamma=0.1)
    n_threads = th.get_num_threads()
    # A 16-unit network: a second thread only adds synchronisation (13x slower on a busy 2-core machine).
    th.set_num_threads(1)
    try:
        for _ in range(n_epochs):
            order = th.as_tensor(rng.permutation(n_samples))
            for start in range(0, n_samples, batch_size):
                batch = order[start : start + batch_size]
                loss = F.binary_cross_entropy(or_net(inputs[batch]), targets[batch])
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
            scheduler.step()
    finally:
        th.set_num_threads(n_threads)
    return or_net.freeze()


def pretrained_neural_or() -> NeuralOR:
    """The frozen 3-input neural OR shipped with the package (``sb3_imagine/data/neural_or.pt``).

    It was produced by ``train_neural_or(seed=0)`` through ``python -m sb3_imagine.torch_layers``.

    :return: a fresh frozen copy, on the CPU
    """
    if not NEURAL_OR_PATH.is_file():
        raise FileNotFoundError(
            f"neural OR weights not found at {NEURAL_OR_PATH}; regenerate them with `python -m sb3_imagine.torch_layers`"
        )
    with th.random.fork_rng(devices=[]):  # the weights are loaded: leave the global generator as it was
        or_net = NeuralOR()
    or_net.load_state_dict(th.load(NEURAL_OR_PATH, map_location="cpu", weights_only=True))
    return or_net.freeze()


def _main() -> None:
    parser = argparse.ArgumentParser(description="Train the neural OR of IMAGINE's reward network and save its weights.")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output", type=Path, default=NEURAL_OR_PATH)
    args = parser.parse_args()
    or_net = train_neural_or(seed=args.seed)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    th.save(or_net.state_dict(), args.output)
    print(f"saved {args.output} (accuracy on U[0, 1]^3: {neural_or_accuracy(or_net):.4f})")


if __name__ == "__main__":
    _main()
