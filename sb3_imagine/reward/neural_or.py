"""The neural OR of IMAGINE's reward function: a small frozen network that says whether some input exceeds 0.5.

Colas, Karch, Lair et al. (2020), Supp. Section 11.1: R combines the per-object rewards with a
pre-trained OR so that the whole reward function trains end to end. This module holds the network, its
training recipe and the shipped weights (``sb3_imagine/data/neural_or.pt``); regenerate them with
``python -m sb3_imagine.reward.neural_or``. :func:`train_neural_or` draws from its own seeded generators,
never from torch's global one.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch as th
import torch.nn.functional as F
from torch import nn

NEURAL_OR_PATH = Path(__file__).parent.parent / "data" / "neural_or.pt"
# The OR's output is squeezed into [0.01, 0.99] so that the reward's cross-entropy never saturates.
OR_MARGIN = 0.01


class NeuralOR(nn.Module):
    """A differentiable OR: close to 1 when some input exceeds 0.5, close to 0 when none does.

    IMAGINE (Colas et al., 2020), Supp. Section 11.1: Linear(n -> 16) tanh Linear(16 -> 16) tanh
    Linear(16 -> 1) sigmoid, the output rescaled to 0.98 y + 0.01. It is trained once
    (:func:`train_neural_or`) and then frozen: use :func:`pretrained_neural_or`.

    Unlike the reference, the network reads its inputs sorted in decreasing order, so that it is
    exactly symmetric and the reward exactly invariant to the order of objects; the reference's
    plain MLP is not (docs/departures.md, "The neural OR", has how far, and the accuracies).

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
    state its minibatch size: this one is 1,000 (docs/departures.md, "The neural OR").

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
            # U(+-1 / sqrt(fan_in)), torch's default weight distribution, not TensorFlow's Glorot-uniform
            # (docs/departures.md, "The neural OR").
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

    It was produced by ``train_neural_or(seed=0)`` through ``python -m sb3_imagine.reward.neural_or``.

    :return: a fresh frozen copy, on the CPU
    """
    if not NEURAL_OR_PATH.is_file():
        raise FileNotFoundError(
            f"neural OR weights not found at {NEURAL_OR_PATH}; regenerate them with `python -m sb3_imagine.reward.neural_or`"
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
