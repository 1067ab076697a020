"""The IMAGINE policy for SB3's DDPG/TD3: modular-attention actor and critic, and the learned reward they share words with.

IMAGINE (Karch, Lair, Colas et al., 2020), section 3.2 and Supp. Sections 11.1-11.2; docs/architecture.md.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BaseModel, BasePolicy
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.td3.policies import TD3Policy
from torch import nn

from sb3_imagine.language import LanguageEncoder, check_word_ids, embed_goals
from sb3_imagine.reward.network import RewardNetwork
from sb3_imagine.subgoals import SubgoalMap
from sb3_imagine.torch_layers import GatedDeepSet, GatedFlat, split_objects

ARCHITECTURES = ("modular", "flat")
# Reference sizes (the paper, Supp. Section 11.2, and the reference release): per-object encoders [256, 3 * 84]
# and [256, 3 * 87], heads [256]; the flat baseline uses an MLP [256, 256].
MODULAR_ACTOR_ENCODER = (256, 252)
MODULAR_CRITIC_ENCODER = (256, 261)
MODULAR_HEAD = (256,)
FLAT_NET_ARCH = (256, 256)


def object_slot_size(state_dim: int, n_objects: int, body_features: int) -> int:
    """Features of one object slot [body, Δbody, object_i, Δobject_i]: 84 for the Playground's 240-value state."""
    return 2 * (body_features + (state_dim // 2 - body_features) // n_objects)


class GoalEmbedder:
    """Goal embeddings for the actor and the critic: the reward network's language encoder, without gradient.

    Deliberately not an ``nn.Module``: the encoder belongs to the reward network (it is trained by
    the reward loss only, the paper, Section 3.2), so it must stay out of the actor and critic
    parameters, their optimisers and their polyak averaging. The last result is cached: within a
    gradient step the actor, critic and their targets embed the same goal tensor up to five times.
    The cache is keyed on the reward network's ``version``, which every fit and every load bump, so
    nobody has to invalidate it.

    :param reward_network: the reward network whose encoder embeds the goals
    """

    def __init__(self, reward_network: RewardNetwork) -> None:
        self.reward_network = reward_network
        self._last_ids: th.Tensor | None = None
        self._last_key: tuple[int, int] | None = None
        self._last_embeddings: th.Tensor | None = None

    @property
    def encoder(self) -> LanguageEncoder:
        return self.reward_network.encoder

    def __call__(self, goal_ids: th.Tensor) -> th.Tensor:
        key = (goal_ids._version, self.reward_network.version)
        if goal_ids is self._last_ids and key == self._last_key and self._last_embeddings is not None:
            return self._last_embeddings
        with th.no_grad():
            embeddings = embed_goals(self.encoder, goal_ids)
        self._last_ids, self._last_key, self._last_embeddings = goal_ids, key, embeddings
        return embeddings


class ObjectSlots:
    """The object slots of a batch of states, cut once per batch for the actor, the critic and their targets.

    Not an ``nn.Module``: it holds no weights. Within a gradient step the same observation tensor is
    read three times (critic, actor, critic again) and the next observation twice (both targets);
    the last result is kept, keyed on the tensor's identity and version.

    :param n_objects: objects in the state
    :param body_features: body features at the start of o_t
    """

    def __init__(self, n_objects: int, body_features: int) -> None:
        self.n_objects = n_objects
        self.body_features = body_features
        self._last_states: th.Tensor | None = None
        self._last_version = -1
        self._last_slots: th.Tensor | None = None

    def __call__(self, states: th.Tensor) -> th.Tensor:
        """(batch, state_dim) -> (batch, n_objects, object_dim)"""
        if states is self._last_states and states._version == self._last_version and self._last_slots is not None:
            return self._last_slots
        slots = split_objects(states.float(), self.n_objects, self.body_features)
        self._last_states, self._last_version, self._last_slots = states, states._version, slots
        return slots


class ImagineActor(BasePolicy):
    """Deterministic actor pi(s, g): modular attention over objects, or the flat baseline.

    :param observation_space: the goal-env ``Dict`` space (``observation`` and ``desired_goal`` are read)
    :param action_space: the ``Box`` action space
    :param goal_embedder: the shared, gradient-free goal embeddings
    :param architecture: ``"modular"`` (MA) or ``"flat"`` (FA)
    :param n_objects: objects in the state
    :param body_features: body features at the start of o_t
    :param object_slots: the object slots shared with the critic (default: the actor's own)
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Box,
        goal_embedder: GoalEmbedder,
        architecture: str = "modular",
        n_objects: int = 3,
        body_features: int = 3,
        object_slots: ObjectSlots | None = None,
    ) -> None:
        super().__init__(observation_space, action_space, squash_output=True)
        self.goal_embedder = goal_embedder
        self.object_slots = object_slots or ObjectSlots(n_objects, body_features)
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
        goals = self.goal_embedder(obs["desired_goal"])
        if self.architecture == "modular":
            # (batch, 240) -> (batch, n_objects, 84)
            return self.net(self.object_slots(obs["observation"]), goals)
        return self.net(obs["observation"].float(), goals)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self(observation)


class ImagineCritic(BaseModel):
    """Action-value critics Q(s, a, g); ``n_critics`` independent copies (1 for DDPG, 2 for TD3).

    In the modular architecture the action joins every object slot before the goal gates it (the
    paper, Supp. Section 11.1: Q = NN_a-v(sum_i NN_Q([s_obj(i), a] * gamma_g))), which is why SB3's
    ``ContinuousCritic`` (action appended after feature extraction) cannot express it.

    :param observation_space: the goal-env ``Dict`` space
    :param action_space: the ``Box`` action space
    :param goal_embedder: the shared, gradient-free goal embeddings
    :param architecture: ``"modular"`` or ``"flat"``
    :param n_objects: objects in the state
    :param body_features: body features at the start of o_t
    :param n_critics: number of critic networks
    :param object_slots: the object slots shared with the actor (default: the critic's own)
    :param layer_norm: a layer norm after every hidden linear layer of each critic (not in the paper)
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
        object_slots: ObjectSlots | None = None,
        layer_norm: bool = False,
    ) -> None:
        super().__init__(observation_space, action_space)
        self.goal_embedder = goal_embedder
        self.object_slots = object_slots or ObjectSlots(n_objects, body_features)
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
                networks.append(
                    GatedDeepSet(goal_dim, object_dim, MODULAR_CRITIC_ENCODER, MODULAR_HEAD, 1, layer_norm=layer_norm)
                )
            else:
                networks.append(GatedFlat(goal_dim, state_dim + action_dim, FLAT_NET_ARCH, 1, layer_norm=layer_norm))
        self.q_networks = nn.ModuleList(networks)

    def _inputs(self, obs: PyTorchObs, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        assert isinstance(obs, dict)
        goals = self.goal_embedder(obs["desired_goal"])
        if self.architecture == "modular":
            objects = self.object_slots(obs["observation"])
            # (batch, action_dim) -> (batch, n_objects, action_dim); then (batch, n_objects, 84 + action_dim)
            per_object_actions = actions.unsqueeze(1).expand(-1, objects.shape[1], -1)
            return th.cat([objects, per_object_actions], dim=-1), goals
        return th.cat([obs["observation"].float(), actions], dim=-1), goals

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

    :meth:`predict` acts on the goal it is given, but for one documented component: :attr:`subgoals`, a
    :class:`~sb3_imagine.subgoals.SubgoalMap` (None unless set, by ``ImagineDDPG.set_subgoals``; a
    :class:`~sb3_imagine.goal_choice.SteppingStoneChooser` sets each goal's best stone there), through which a mapped
    goal is acted on as its subgoal until one of them holds; ``use_subgoals = False`` turns it off.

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
    :param n_critics: number of critics (DDPG sets 1, TD3 2)
    :param critic_layer_norm: a layer norm after every hidden linear layer of the critics, before its ReLU (not in
        the paper, measured to learn faster: docs/defaults.md, "Other sample-efficiency levers"); ``False`` is the
        paper's critic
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
        critic_layer_norm: bool = True,
        **kwargs: Any,
    ) -> None:
        if architecture not in ARCHITECTURES:
            raise ValueError(f"unknown architecture {architecture!r}; choose one of {ARCHITECTURES}")
        self.critic_layer_norm = critic_layer_norm
        _check_goal_space(observation_space)
        self.architecture = architecture
        self.n_objects = n_objects
        self.body_features = body_features
        self.embedding_dim = embedding_dim
        self.reward_hidden_dim = reward_hidden_dim
        self.subgoals: SubgoalMap | None = None  # goals acted on through a subgoal (ImagineDDPG.set_subgoals)
        self.use_subgoals = True  # False: predict acts on every goal itself (the flat policy)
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
        self.goal_embedder = GoalEmbedder(self.reward_network)
        self.object_slots = ObjectSlots(self.n_objects, self.body_features)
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
            object_slots=self.object_slots,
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
            object_slots=self.object_slots,
            layer_norm=self.critic_layer_norm,
        ).to(self.device)

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
        subgoals: bool = True,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """SB3's ``predict``, refusing what the networks would turn into NaN or garbage actions: a state holding NaN
        or inf, goal word ids that are not whole numbers of the vocabulary (what the env's ``compute_reward`` refuses).

        With :attr:`subgoals` (and :attr:`use_subgoals`, True unless set otherwise), a goal whose subgoal (a stepping
        stone) and itself do not hold yet, by the reward network's verdict, is acted on as its subgoal
        (:func:`sb3_imagine.subgoals.act_on`); ``subgoals=False`` or ``use_subgoals = False``: the flat policy.
        """
        if isinstance(observation, dict):
            states = np.asarray(observation["observation"], dtype=np.float64)
            if not np.all(np.isfinite(states)):
                raise ValueError(
                    f"observation['observation'] holds {np.count_nonzero(~np.isfinite(states))} NaN or infinite values: "
                    "the policy reads finite states only"
                )
            nvec = self.observation_space["desired_goal"].nvec  # type: ignore[index]
            check_word_ids(observation["desired_goal"], int(nvec.flat[0]), "observation['desired_goal'] (goal word ids)")
            if subgoals and self.use_subgoals and self.subgoals is not None:
                observation = self.subgoals.redirect(observation, self.reward_holds)
        return super().predict(observation, state, episode_start, deterministic)

    def reward_holds(self, states: np.ndarray, goal_ids: np.ndarray) -> np.ndarray:
        """The reward network's verdict R(s, g) > 0.5 on aligned pairs: (n, state_dim), (n, L) -> (n,) bool."""
        with th.no_grad():
            probabilities = self.reward_network(
                th.as_tensor(np.asarray(states, dtype=np.float32), device=self.device),
                th.as_tensor(np.asarray(goal_ids, dtype=np.int64), device=self.device),
            )
        return (probabilities > 0.5).cpu().numpy()

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            architecture=self.architecture,
            n_objects=self.n_objects,
            body_features=self.body_features,
            embedding_dim=self.embedding_dim,
            reward_hidden_dim=self.reward_hidden_dim,
            critic_layer_norm=self.critic_layer_norm,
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
