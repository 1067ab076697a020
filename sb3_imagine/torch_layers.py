"""Network components of IMAGINE: the goal-gated deep sets and their parts.

Colas, Karch, Lair et al. (2020), "Language as a Cognitive Tool to Imagine Goals in
Curiosity-Driven Exploration", section 3.2 and Supp. Section 11.1. The reward network (``reward/network.py``,
with the neural OR of ``reward/neural_or.py``) and the modular-attention actor and critic (``policies.py``)
are assembled from these parts and the language encoder (``language.py``).

Module weights are drawn from torch's global generator, as in SB3 (seed it with
``stable_baselines3.common.utils.set_random_seed``).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch as th
from stable_baselines3.common.torch_layers import create_mlp
from torch import nn


def he_uniform_init(module: nn.Module) -> None:
    """He-uniform weights (ReLU gain) and zero biases for every linear layer of ``module``.

    :param module: the network whose ``nn.Linear`` layers are re-initialised in place
    """
    for layer in module.modules():
        if isinstance(layer, nn.Linear):
            nn.init.kaiming_uniform_(layer.weight, nonlinearity="relu")
            if layer.bias is not None:
                nn.init.zeros_(layer.bias)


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
    :param layer_norm: a layer norm after every hidden linear layer, before its ReLU (SB3's
        ``create_mlp(post_linear_modules=[nn.LayerNorm])``; not in the paper: an option for the critic)
    """

    def __init__(
        self,
        goal_dim: int,
        object_dim: int,
        encoder_arch: Sequence[int],
        head_arch: Sequence[int],
        output_dim: int,
        squash_output: bool = False,
        layer_norm: bool = False,
    ) -> None:
        super().__init__()
        if len(encoder_arch) == 0:
            raise ValueError("encoder_arch must have at least one layer: its last size is what is summed over objects")
        if output_dim < 1:
            raise ValueError(f"output_dim must be a positive integer, got {output_dim}")
        self.object_dim = object_dim
        self.gate = GoalGate(goal_dim, object_dim)
        norm: list[type[nn.Module]] | None = [nn.LayerNorm] if layer_norm else None
        self.encoder = nn.Sequential(*create_mlp(object_dim, -1, list(encoder_arch), post_linear_modules=norm))
        self.head = nn.Sequential(
            *create_mlp(encoder_arch[-1], output_dim, list(head_arch), squash_output=squash_output, post_linear_modules=norm)
        )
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
    :param layer_norm: a layer norm after every hidden linear layer, before its ReLU (as in :class:`GatedDeepSet`)
    """

    def __init__(
        self,
        goal_dim: int,
        input_dim: int,
        net_arch: Sequence[int],
        output_dim: int,
        squash_output: bool = False,
        layer_norm: bool = False,
    ) -> None:
        super().__init__()
        if output_dim < 1:
            raise ValueError(f"output_dim must be a positive integer, got {output_dim}")
        self.input_dim = input_dim
        self.gate = GoalGate(goal_dim, input_dim)
        norm: list[type[nn.Module]] | None = [nn.LayerNorm] if layer_norm else None
        self.mlp = nn.Sequential(
            *create_mlp(input_dim, output_dim, list(net_arch), squash_output=squash_output, post_linear_modules=norm)
        )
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
