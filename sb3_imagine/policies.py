"""The IMAGINE policy for SB3's DDPG/TD3: modular-attention actor and critic, and the learned reward they share words with.

IMAGINE (Karch, Lair, Colas et al., 2020), section 3.2 and appendix 11.1; imagine.md section 4.
"""

from __future__ import annotations

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BaseModel, BasePolicy
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.td3.policies import TD3Policy
from torch import nn

from sb3_imagine.reward import RewardNetwork
from sb3_imagine.torch_layers import GatedDeepSet, GatedFlat, LanguageEncoder, split_objects

ARCHITECTURES = ("modular", "flat")
# Reference sizes (imagine.md section 4): per-object encoders [256, 3 * 84] and [256, 3 * 87], heads [256];
# the flat baseline uses an MLP [256, 256].
MODULAR_ACTOR_ENCODER = (256, 252)
MODULAR_CRITIC_ENCODER = (256, 261)
MODULAR_HEAD = (256,)
FLAT_NET_ARCH = (256, 256)


def object_slot_size(state_dim: int, n_objects: int, body_features: int) -> int:
    """Features of one object slot [body, Δbody, object_i, Δobject_i]: 84 for the Playground's 240-value state."""
    return 2 * (body_features + (state_dim // 2 - body_features) // n_objects)


class GoalEmbedder:
    """Goal embeddings for the actor and the critic: the language encoder's output, without gradient.

    Deliberately not an ``nn.Module``: the encoder belongs to the reward network (it is trained by
    the reward loss only, imagine.md section 2), so it must stay out of the actor and critic
    parameters, their optimisers and their polyak averaging. The last result is cached: within a
    gradient step the actor, critic and their targets embed the same goal tensor up to five times.

    :param encoder: the language encoder of the reward network
    """

    def __init__(self, encoder: LanguageEncoder) -> None:
        self.encoder = encoder
        self._last_ids: th.Tensor | None = None
        self._last_key: tuple[int, int] | None = None
        self._last_embeddings: th.Tensor | None = None
        self._weights_version = 0

    def __call__(self, goal_ids: th.Tensor) -> th.Tensor:
        key = (goal_ids._version, self._weights_version)
        if goal_ids is self._last_ids and key == self._last_key and self._last_embeddings is not None:
            return self._last_embeddings
        with th.no_grad():
            embeddings = self.encoder(goal_ids)
        self._last_ids, self._last_key, self._last_embeddings = goal_ids, key, embeddings
        return embeddings

    def invalidate(self) -> None:
        """Forget the cached embeddings: call it whenever the encoder's weights change."""
        self._weights_version += 1
        self._last_ids = self._last_embeddings = None


class ImagineActor(BasePolicy):
    """Deterministic actor pi(s, g): modular attention over objects, or the flat baseline.

    :param observation_space: the goal-env ``Dict`` space (``observation`` and ``desired_goal`` are read)
    :param action_space: the ``Box`` action space
    :param goal_embedder: the shared, gradient-free goal embeddings
    :param architecture: ``"modular"`` (MA) or ``"flat"`` (FA)
    :param n_objects: objects in the state
    :param body_features: body features at the start of o_t
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Box,
        goal_embedder: GoalEmbedder,
        architecture: str = "modular",
        n_objects: int = 3,
        body_features: int = 3,
    ) -> None:
        super().__init__(observation_space, action_space, squash_output=True)
        self.goal_embedder = goal_embedder
        self.architecture = architecture
        self.n_objects = n_objects
        self.body_features = body_features
        goal_dim = goal_embedder.encoder.embedding_dim
        state_dim, action_dim = _flat_size(observation_space["observation"]), _flat_size(action_space)
        self.net: GatedDeepSet | GatedFlat
        if architecture == "modular":
            object_dim = object_slot_size(state_dim, n_objects, body_features)
            self.net = GatedDeepSet(goal_dim, object_dim, MODULAR_ACTOR_ENCODER, MODULAR_HEAD, action_dim, squash_output=True)
        else:
            self.net = GatedFlat(goal_dim, state_dim, FLAT_NET_ARCH, action_dim, squash_output=True)

    def forward(self, obs: PyTorchObs) -> th.Tensor:  # type: ignore[override]
        assert isinstance(obs, dict)
        states, goals = obs["observation"].float(), self.goal_embedder(obs["desired_goal"])
        if self.architecture == "modular":
            # (batch, 240) -> (batch, n_objects, 84)
            return self.net(split_objects(states, self.n_objects, self.body_features), goals)
        return self.net(states, goals)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self(observation)


class ImagineCritic(BaseModel):
    """Action-value critics Q(s, a, g); ``n_critics`` independent copies (1 for DDPG, 2 for TD3).

    In the modular architecture the action joins every object slot before the goal gates it
    (imagine.md section 4), which is why SB3's ``ContinuousCritic`` (action appended after feature
    extraction) cannot express it.

    :param observation_space: the goal-env ``Dict`` space
    :param action_space: the ``Box`` action space
    :param goal_embedder: the shared, gradient-free goal embeddings
    :param architecture: ``"modular"`` or ``"flat"``
    :param n_objects: objects in the state
    :param body_features: body features at the start of o_t
    :param n_critics: number of critic networks
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Box,
        goal_embedder: GoalEmbedder,
        architecture: str = "modular",
        n_objects: int = 3,
        body_features: int = 3,
        n_critics: int = 1,
    ) -> None:
        super().__init__(observation_space, action_space)
        self.goal_embedder = goal_embedder
        self.architecture = architecture
        self.n_objects = n_objects
        self.body_features = body_features
        self.n_critics = n_critics
        goal_dim = goal_embedder.encoder.embedding_dim
        state_dim, action_dim = _flat_size(observation_space["observation"]), _flat_size(action_space)
        networks: list[nn.Module] = []
        for _ in range(n_critics):
            if architecture == "modular":
                object_dim = object_slot_size(state_dim, n_objects, body_features) + action_dim
                networks.append(GatedDeepSet(goal_dim, object_dim, MODULAR_CRITIC_ENCODER, MODULAR_HEAD, 1))
            else:
                networks.append(GatedFlat(goal_dim, state_dim + action_dim, FLAT_NET_ARCH, 1))
        self.q_networks = nn.ModuleList(networks)

    def _inputs(self, obs: PyTorchObs, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        assert isinstance(obs, dict)
        states, goals = obs["observation"].float(), self.goal_embedder(obs["desired_goal"])
        if self.architecture == "modular":
            objects = split_objects(states, self.n_objects, self.body_features)
            # (batch, action_dim) -> (batch, n_objects, action_dim); then (batch, n_objects, 84 + action_dim)
            per_object_actions = actions.unsqueeze(1).expand(-1, objects.shape[1], -1)
            return th.cat([objects, per_object_actions], dim=-1), goals
        return th.cat([states, actions], dim=-1), goals

    def forward(self, obs: PyTorchObs, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        inputs, goals = self._inputs(obs, actions)
        return tuple(q(inputs, goals) for q in self.q_networks)

    def q1_forward(self, obs: PyTorchObs, actions: th.Tensor) -> th.Tensor:
        inputs, goals = self._inputs(obs, actions)
        return self.q_networks[0](inputs, goals)


class ImaginePolicy(TD3Policy):
    """IMAGINE's policy for DDPG (and TD3): goal-conditioned actor and critic, plus the learned reward.

    Karch, Lair, Colas et al. (2020), "Language-Goal Imagination to Foster Creative Exploration in
    Deep RL", section 3.2. The policy owns the reward network R and its language encoder Le, so
    that ``model.save`` / ``DDPG.load`` keep everything the agent learned; the actor and critic
    read Le's goal embeddings without gradient. Register-free use: ``DDPG("ImaginePolicy", env)``
    once ``sb3_imagine`` is imported.

    :param observation_space: a goal-env ``Dict`` with ``observation`` (the 240-value state) and
        ``desired_goal`` (``MultiDiscrete`` word ids)
    :param action_space: the ``Box`` action space
    :param lr_schedule: learning-rate schedule of the actor and critic
    :param architecture: ``"modular"`` (modular attention, MA) or ``"flat"`` (flat attention, FA)
    :param n_objects: objects in the state
    :param body_features: body features at the start of o_t
    :param embedding_dim: size of the goal embedding (LSTM units)
    :param reward_hidden_dim: hidden units of the reward network's per-object MLP
    :param net_arch: unused; the reference sizes are fixed by ``architecture`` (kept for SB3 compatibility)
    :param activation_fn: unused (ReLU throughout, as in the reference)
    :param optimizer_class: optimiser of the actor and critic
    :param optimizer_kwargs: its keyword arguments, excluding the learning rate
    :param n_critics: number of critics (DDPG sets 1)
    """

    actor: ImagineActor  # type: ignore[assignment]
    actor_target: ImagineActor  # type: ignore[assignment]
    critic: ImagineCritic  # type: ignore[assignment]
    critic_target: ImagineCritic  # type: ignore[assignment]

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        architecture: str = "modular",
        n_objects: int = 3,
        body_features: int = 3,
        embedding_dim: int = 100,
        reward_hidden_dim: int = 100,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        **kwargs: Any,
    ) -> None:
        if architecture not in ARCHITECTURES:
            raise ValueError(f"unknown architecture {architecture!r}; choose one of {ARCHITECTURES}")
        _check_goal_space(observation_space)
        self.architecture = architecture
        self.n_objects = n_objects
        self.body_features = body_features
        self.embedding_dim = embedding_dim
        self.reward_hidden_dim = reward_hidden_dim
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=net_arch or list(FLAT_NET_ARCH),
            activation_fn=activation_fn,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            n_critics=n_critics,
            **kwargs,
        )

    def _build(self, lr_schedule: Schedule) -> None:
        assert isinstance(self.observation_space, spaces.Dict)
        goal_space = self.observation_space["desired_goal"]
        assert isinstance(goal_space, spaces.MultiDiscrete)
        state_dim = _flat_size(self.observation_space["observation"])
        object_features = (state_dim // 2 - self.body_features) // self.n_objects
        self.reward_network = RewardNetwork(
            vocab_size=int(goal_space.nvec[0]),
            n_objects=self.n_objects,
            body_features=self.body_features,
            object_features=object_features,
            embedding_dim=self.embedding_dim,
            hidden_dim=self.reward_hidden_dim,
            max_length=len(goal_space.nvec),
        )
        self.goal_embedder = GoalEmbedder(self.reward_network.encoder)
        super()._build(lr_schedule)

    def make_actor(self, features_extractor: Any = None) -> ImagineActor:  # type: ignore[override]
        assert isinstance(self.observation_space, spaces.Dict) and isinstance(self.action_space, spaces.Box)
        return ImagineActor(
            self.observation_space,
            self.action_space,
            self.goal_embedder,
            self.architecture,
            self.n_objects,
            self.body_features,
        ).to(self.device)

    def make_critic(self, features_extractor: Any = None) -> ImagineCritic:  # type: ignore[override]
        assert isinstance(self.observation_space, spaces.Dict) and isinstance(self.action_space, spaces.Box)
        return ImagineCritic(
            self.observation_space,
            self.action_space,
            self.goal_embedder,
            self.architecture,
            self.n_objects,
            self.body_features,
            n_critics=int(self.critic_kwargs["n_critics"]),  # type: ignore[call-overload]
        ).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            architecture=self.architecture,
            n_objects=self.n_objects,
            body_features=self.body_features,
            embedding_dim=self.embedding_dim,
            reward_hidden_dim=self.reward_hidden_dim,
        )
        return data


def _flat_size(space: spaces.Space) -> int:
    assert space.shape is not None and len(space.shape) == 1, f"expected a flat space, got {space}"
    return int(space.shape[0])


def _check_goal_space(observation_space: spaces.Space) -> None:
    if not (
        isinstance(observation_space, spaces.Dict)
        and isinstance(observation_space.spaces.get("observation"), spaces.Box)
        and isinstance(observation_space.spaces.get("desired_goal"), spaces.MultiDiscrete)
    ):
        raise ValueError(
            "ImaginePolicy needs a goal-env Dict observation space with a Box 'observation' (the state) and a "
            f"MultiDiscrete 'desired_goal' (word ids), such as Playground-v1's; got {observation_space}"
        )
    nvec = observation_space.spaces["desired_goal"].nvec  # type: ignore[attr-defined]
    if nvec.ndim != 1 or len(set(nvec.tolist())) != 1:
        raise ValueError(f"'desired_goal' must be word ids over one vocabulary (equal nvec), got nvec={nvec}")
