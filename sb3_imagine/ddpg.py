"""DDPG with IMAGINE's update schedule (the reference's HER-DDPG settings), as a small DDPG subclass.

The paper, Supp. Section 11.2, and the reference release (docs/departures.md). What plain
``DDPG("ImaginePolicy", env, ...)`` cannot express, and this class does: one polyak update per round
of gradient steps (not per step), the action L2 penalty in the actor loss, targets clipped to
[-1 / (1 - gamma), 0], and the reference's exploration (Gaussian noise, a share of uniform random
actions, and noise-free rounds).
"""

from __future__ import annotations

import io
import pathlib
import warnings
import zipfile
from typing import Any, ClassVar, NoReturn, TypeVar

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3 import DDPG
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.save_util import json_to_data, open_path
from stable_baselines3.common.type_aliases import GymEnv, RolloutReturn, Schedule, TrainFreq
from stable_baselines3.common.utils import polyak_update, update_learning_rate
from stable_baselines3.common.vec_env import VecEnv

from sb3_imagine import removed
from sb3_imagine.buffers import ImagineReplayBuffer
from sb3_imagine.goal_choice import GoalChooser
from sb3_imagine.policies import ImaginePolicy
from sb3_imagine.subgoals import SubgoalMap

SelfImagineDDPG = TypeVar("SelfImagineDDPG", bound="ImagineDDPG")
MIXED_PRECISION = ("auto", "bf16", "fp32")
# ImaginePolicy's keywords whose default changed, with the value that models saved without the key were built with:
# such a model loads as it was saved.
SAVED_WITHOUT_KEY = {"critic_layer_norm": False}
# What models once saved of the stepping stones, which the goal chooser keeps now (sb3_imagine.goal_choice): dropped on
# load; the table such a model acts through is its saved `subgoals`.
CHOOSER_ATTRIBUTES = ("stepping_stones", "_episode_stones")


class LoadWithImagineDDPG:
    """What every :class:`ImagineDDPG` file says of its loader (its ``load_with`` attribute): ``ImagineDDPG.load``.

    :meth:`ImagineDDPG.load` puts a fresh one in its place (``custom_objects``); any other loader unpickles it, and the
    unpickling stops the load with an error saying so. SB3's ``DDPG.load`` of the file would otherwise stop at
    ``HerReplayBuffer``'s "You must pass an environment" without ``env=``, and with one return a plain ``DDPG``: the
    policy and R, without IMAGINE's schedule (this class's ``train``, exploration and target updates).
    """

    def __reduce__(self) -> tuple[Any, tuple[()]]:
        return (_refuse_plain_load, ())

    # A copy of a model keeps it (copy and deepcopy would otherwise call __reduce__'s function).
    def __copy__(self) -> LoadWithImagineDDPG:
        return self

    def __deepcopy__(self, memo: dict[int, Any]) -> LoadWithImagineDDPG:
        return self


def _refuse_plain_load() -> NoReturn:
    # A ValueError: SB3's json_to_data turns RuntimeError, TypeError and AttributeError into a warning and goes on.
    raise ValueError(
        "this model was saved by sb3_imagine's ImagineDDPG: load it with ImagineDDPG.load(path) (from sb3_imagine "
        "import ImagineDDPG), which keeps IMAGINE's schedule; SB3's DDPG.load would build a plain DDPG"
    )


def bf16_is_fast(device: th.device) -> bool:
    """Whether bf16 matrix products beat fp32 on ``device``: a CUDA GPU with bf16, or a CPU with AMX or AVX512-BF16.

    On CPUs without them bf16 is emulated and slower than fp32, so this is detected, not assumed.
    """
    if device.type == "cuda":
        return th.cuda.is_bf16_supported()
    if device.type == "cpu":
        return any(
            bool(getattr(th.cpu, name, lambda: False)()) for name in ("_is_amx_tile_supported", "_is_avx512_bf16_supported")
        )
    return False


def _check_settings(model: ImagineDDPG, action_noise: ActionNoise | None) -> None:
    """Refuse the settings that :class:`ImagineDDPG` would not train with, saying what to pass instead."""
    for name in ("random_action_prob", "noise_free_fraction"):
        if not 0.0 <= getattr(model, name) <= 1.0:
            raise ValueError(f"{name} must be a probability, got {getattr(model, name)}")
    if action_noise is not None:
        raise ValueError(
            "ImagineDDPG explores as the reference does (noise_std, random_action_prob, noise_free_fraction); "
            "action_noise is not used: leave it None, or use DDPG('ImaginePolicy', ...) for SB3's action noise"
        )
    if model.mixed_precision not in MIXED_PRECISION:
        raise ValueError(f"unknown mixed_precision {model.mixed_precision!r}; choose one of {MIXED_PRECISION}")
    if model.actor_learning_rate is not None and not model.actor_learning_rate > 0:
        raise ValueError(f"actor_learning_rate must be positive or None, got {model.actor_learning_rate!r}")
    warmup = model.critic_warmup_steps
    if isinstance(warmup, bool) or not isinstance(warmup, int) or warmup < 0:
        raise ValueError(f"critic_warmup_steps must be a non-negative integer, got {warmup!r}")
    if model.noise_std < 0 or model.action_l2 < 0:
        raise ValueError(f"noise_std and action_l2 must be non-negative, got {model.noise_std} and {model.action_l2}")


class ImagineDDPG(DDPG):
    """DDPG with hindsight goal substitution and the reference schedule of IMAGINE.

    Karch, Lair, Colas et al. (2020), Supp. Section 11.2 (the reference ran 6 MPI workers;
    here ``n_envs`` envs in one process share one learner). Defaults are the reference's: 2
    episodes per env between rounds of 50 gradient steps (``train_freq=100`` env steps of a
    50-step env), batches of 1,536 (the reference's 6 workers x 256, averaged), Adam 1e-3,
    gamma 0.98, polyak 0.95 once per round (``tau=0.05``), action L2 1.0, exploration noise 0.2
    with 30% random actions and 10% noise-free rounds, targets clipped to [-50, 0], and no
    terminal masking. Updates run in bf16 autocast where the hardware supports it (``mixed_precision``).
    ``ImagineDDPG.load(path)`` without an env gives a model that acts; to train it, give it one (``env=``, ``set_env``).

    :param policy: the policy (``"ImaginePolicy"`` by default)
    :param env: the env (a goal env with word-id goals, such as ``Playground-v1``)
    :param learning_rate: Adam learning rate of the actor and the critic
    :param buffer_size: replay capacity in transitions
    :param learning_starts: env steps of uniform random actions before learning
    :param batch_size: transitions per gradient step (the reference's effective batch: 6 x 256)
    :param tau: polyak coefficient of the once-per-round target update (1 - 0.95)
    :param gamma: discount factor
    :param train_freq: env steps per env between two rounds of updates
    :param gradient_steps: gradient steps per round
    :param replay_buffer_class: the replay buffer (``ImagineReplayBuffer`` by default)
    :param replay_buffer_kwargs: its keyword arguments
    :param action_l2: weight of mean(pi(s)^2) in the actor loss
    :param noise_std: std of the Gaussian exploration noise, in units of the action range
    :param random_action_prob: probability of a uniform random action instead
    :param noise_free_fraction: probability that a whole round of rollouts uses the plain policy
    :param critic_warmup_steps: gradient steps, counted from the model's first update, in which only the critic learns,
        its target following every step, while the actor and its target stay as they are (0: the reference); for a
        model whose actor is trained and whose critic is fresh (``sb3_imagine.release``; not in the paper,
        docs/defaults.md, "Continuing the release's agent")
    :param actor_learning_rate: the actor's own learning rate (None: ``learning_rate``, the critic's, the reference's;
        not in the paper, docs/defaults.md, "Continuing the release's agent")
    :param clip_target: clip critic targets to [-1 / (1 - gamma), 0] (rewards are in {-1, 0})
    :param mixed_precision: ``"auto"`` (bf16 autocast of the updates' matrix products where the device
        runs bf16 fast: a GPU with bf16, or a CPU with AMX or AVX512-BF16; fp32 elsewhere), ``"bf16"``
        or ``"fp32"``. Weights, optimiser states, losses and targets stay fp32 in every case.
    :param action_noise: not used (SB3's argument, refused with a clear error): exploration is the reference's
    :param policy_kwargs: forwarded to the policy (e.g. ``architecture="flat"``, or ``{"critic_layer_norm": False}``,
        the paper's critic); :meth:`load` builds a saved model's policy with the keywords it was saved with
    :param stats_window_size: episodes averaged in the rollout logs (SB3's)
    :param tensorboard_log: tensorboard log folder
    :param verbose: verbosity level
    :param seed: random seed
    :param device: torch device
    :param _init_setup_model: build the networks now
    """

    # SB3's way to name policies by string, as its own algorithms and sb3-contrib's declare theirs: DDPG's (TD3's)
    # aliases and ours, in a dict of this class's own, so that neither DDPG's nor TD3's changes.
    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {**DDPG.policy_aliases, "ImaginePolicy": ImaginePolicy}

    def __init__(
        self,
        policy: str | type[ImaginePolicy] = "ImaginePolicy",
        env: GymEnv | str | None = None,
        learning_rate: float | Schedule = 1e-3,
        buffer_size: int = 1_000_000,
        learning_starts: int = 0,
        batch_size: int = 1536,
        tau: float = 0.05,
        gamma: float = 0.98,
        train_freq: int | tuple[int, str] = 100,
        gradient_steps: int = 50,
        replay_buffer_class: type[ReplayBuffer] | None = ImagineReplayBuffer,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        action_l2: float = 1.0,
        noise_std: float = 0.2,
        random_action_prob: float = 0.3,
        noise_free_fraction: float = 0.1,
        critic_warmup_steps: int = 0,
        actor_learning_rate: float | None = None,
        clip_target: bool = True,
        mixed_precision: str = "auto",
        action_noise: ActionNoise | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        super().__init__(
            policy,
            env,  # type: ignore[arg-type]
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            policy_kwargs=policy_kwargs,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        self.action_l2 = action_l2
        self.noise_std = noise_std
        self.random_action_prob = random_action_prob
        self.noise_free_fraction = noise_free_fraction
        self.critic_warmup_steps = critic_warmup_steps
        self.actor_learning_rate = actor_learning_rate
        self.clip_target = clip_target
        self.mixed_precision = mixed_precision
        _check_settings(self, action_noise)
        self._stats_window_size = stats_window_size  # TD3 takes it; SB3's DDPG does not pass it on
        self._noise_free_round: bool | None = None  # drawn at a round's first action
        # Goals acted on through a subgoal (sb3_imagine.subgoals), as plain lists so that they save with the model;
        # the policy holds them as a SubgoalMap (set_subgoals, load).
        self.subgoals: dict[str, list] | None = None
        # What the actions of training act on (LearnedRewardCallback sets its own); not saved: the callback's.
        self.goal_chooser: GoalChooser | None = None
        self.load_with = LoadWithImagineDDPG()
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        n_critics = self.policy_kwargs.get("n_critics", 1)
        if n_critics != 1:
            raise ValueError(
                f"ImagineDDPG trains one critic, as DDPG does, not policy_kwargs' n_critics={n_critics!r}: twin critics "
                f"left the package (commit {removed.COMMIT} has them; docs/defaults.md), and SB3's TD3('ImaginePolicy', "
                "env) trains them"
            )
        buffer_class = self.replay_buffer_class
        if self.env is None and self.replay_buffer is None and buffer_class and issubclass(buffer_class, ImagineReplayBuffer):
            # A model loaded without an env, to act (SB3's load(path), rl_zoo3's enjoy). SB3 asserts an env for every
            # HerReplayBuffer; ImagineReplayBuffer needs one only for its compact layout and the oracle reward, so it
            # is built here without (SB3 then keeps it) and gets the env from set_env.
            self.set_random_seed(self.seed)  # the draws SB3's own construction would see
            self.replay_buffer = _buffer_without_env(self, buffer_class)
        super()._setup_model()
        if isinstance(self.policy, ImaginePolicy):
            # Saved with the model, so that load builds it with the value it has now, whatever the default then.
            self.policy_kwargs = {**{key: getattr(self.policy, key) for key in SAVED_WITHOUT_KEY}, **self.policy_kwargs}
        # Exploration draws come from the model's own generator: same seed, same run.
        self.exploration_rng = np.random.default_rng(self.seed)

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        super().set_env(env, force_reset)
        if isinstance(self.replay_buffer, ImagineReplayBuffer) and self.replay_buffer.env is None:
            self.replay_buffer.set_env(self.env)  # type: ignore[arg-type]

    def collect_rollouts(
        self,
        env: VecEnv,
        callback: BaseCallback,
        train_freq: TrainFreq,
        replay_buffer: ReplayBuffer,
        action_noise: ActionNoise | None = None,
        learning_starts: int = 0,
        log_interval: int | None = None,
    ) -> RolloutReturn:
        # Whether this round explores is drawn at its first action, after the callbacks' on_rollout_start: a
        # checkpoint taken there (sb3_imagine.checkpoint) holds the generator before the draw.
        self._noise_free_round = None
        return super().collect_rollouts(env, callback, train_freq, replay_buffer, action_noise, learning_starts, log_interval)

    def _sample_action(
        self, learning_starts: int, action_noise: ActionNoise | None = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        if self._noise_free_round is None:
            self._noise_free_round = bool(self.exploration_rng.random() < self.noise_free_fraction)
        if self.num_timesteps < learning_starts:
            return super()._sample_action(learning_starts, action_noise, n_envs)
        assert self._last_obs is not None
        # The goals the chooser gives (a stepping stone), or the episodes' own goals.
        acted = None
        if self.goal_chooser is not None and isinstance(self.policy, ImaginePolicy) and isinstance(self._last_obs, dict):
            acted = self.goal_chooser.acted_goals(self._last_obs, self.policy.reward_holds)
        if acted is not None:
            assert isinstance(self.policy, ImaginePolicy) and isinstance(self._last_obs, dict)
            action, _ = self.policy.predict({**self._last_obs, "desired_goal": acted}, deterministic=True, subgoals=False)
        else:
            action, _ = self.predict(self._last_obs, deterministic=True)
        scaled = self.policy.scale_action(action)
        if not self._noise_free_round:
            # The reference's exploration: Gaussian noise, then a share of uniform random actions.
            scaled = np.clip(scaled + self.noise_std * self.exploration_rng.standard_normal(scaled.shape), -1.0, 1.0)
            random = self.exploration_rng.random(n_envs) < self.random_action_prob
            scaled[random] = self.exploration_rng.uniform(-1.0, 1.0, size=(int(random.sum()), scaled.shape[1]))
        scaled = scaled.astype(np.float32)
        return self.policy.unscale_action(scaled), scaled

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "goal_chooser"]  # the training callback's, given again

    def set_subgoals(self, subgoals: SubgoalMap | None) -> None:
        """Act on each goal of ``subgoals`` through its subgoal from now on (``ImaginePolicy.predict``, hence
        :meth:`predict`); None or an empty map: on the goals themselves. Saved with the model."""
        if subgoals is not None and len(subgoals) == 0:
            subgoals = None
        assert isinstance(self.policy, ImaginePolicy), "subgoals are acted on by ImaginePolicy"
        self.policy.subgoals = subgoals
        self.subgoals = None if subgoals is None else subgoals.to_json()

    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        self.policy.set_training_mode(True)
        if self.actor_learning_rate is None:
            self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        else:
            self._update_learning_rate([self.critic.optimizer])
            update_learning_rate(self.actor.optimizer, self.actor_learning_rate)
        assert self.replay_buffer is not None
        # Losses stay on the device and are read once per round: no host sync per gradient step.
        actor_losses, critic_losses, q_values = [], [], []
        use_bf16 = self.use_bf16
        for _ in range(gradient_steps):
            self._n_updates += 1
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[arg-type]
            # Matrix products in bf16 where the hardware has it (mixed_precision); weights, losses and targets in fp32.
            with th.autocast(self.device.type, dtype=th.bfloat16, enabled=use_bf16):
                with th.no_grad():
                    next_actions = self.actor_target(data.next_observations)
                    next_q = self.critic_target.q1_forward(data.next_observations, next_actions)
                    targets = data.rewards + (1 - data.dones) * self.gamma * next_q.float()
                    if self.clip_target:
                        targets = targets.clamp(-1.0 / (1.0 - self.gamma), 0.0)
                current_q = self.critic.q1_forward(data.observations, data.actions)
                critic_loss = F.mse_loss(current_q.float(), targets)
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()
            critic_losses.append(critic_loss.detach())
            q_values.append(current_q.detach().float().mean())
            if self._n_updates > self.critic_warmup_steps:
                actor_losses.append(self._actor_step(data, use_bf16))
            else:
                # The actor stays put: only the critic's target follows, every step (see critic_warmup_steps).
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
        if not (self.critic_warmup_steps and self._n_updates <= self.critic_warmup_steps):
            # One target update per round (the reference), not per gradient step; a warm-up round has had its own.
            self._update_targets()
        if gradient_steps == 0:
            return
        self.logger.record("train/n_updates", self._n_updates)
        if actor_losses:
            self.logger.record("train/actor_loss", th.stack(actor_losses).mean().item())
        self.logger.record("train/critic_loss", th.stack(critic_losses).mean().item())
        self.logger.record("train/q_mean", th.stack(q_values).mean().item())
        if isinstance(self.replay_buffer, ImagineReplayBuffer):
            self.logger.record("train/positive_ratio", self.replay_buffer.last_stats.positive_ratio)

    def _actor_step(self, data: Any, use_bf16: bool) -> th.Tensor:
        """One gradient step of the actor on ``data``; its loss."""
        # The actor's gradient flows through the critic's inputs; the critic's own weight gradients are not needed.
        self.critic.requires_grad_(False)
        with th.autocast(self.device.type, dtype=th.bfloat16, enabled=use_bf16):
            actions = self.actor(data.observations)
            q_of_actions = self.critic.q1_forward(data.observations, actions).float()
            actor_loss = -q_of_actions.mean() + self.action_l2 * actions.float().pow(2).mean()
        self.actor.optimizer.zero_grad()
        actor_loss.backward()
        self.actor.optimizer.step()
        self.critic.requires_grad_(True)
        return actor_loss.detach()

    def _update_targets(self) -> None:
        polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
        polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)

    @property
    def use_bf16(self) -> bool:
        """Whether updates run their matrix products in bf16 (``mixed_precision`` resolved for this device)."""
        if self.mixed_precision == "bf16":
            return True
        return self.mixed_precision == "auto" and bf16_is_fast(self.device)

    def learn(
        self: SelfImagineDDPG,
        total_timesteps: int,
        callback: Any = None,
        log_interval: int = 4,
        tb_log_name: str = "ImagineDDPG",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfImagineDDPG:
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)

    @classmethod
    def load(
        cls: type[SelfImagineDDPG],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfImagineDDPG:
        """SB3's ``load``, refusing a path that holds no model with an error naming it as given, building the model's
        networks with the keywords they were saved with (:func:`_as_built_now`: :data:`SAVED_WITHOUT_KEY`, and the
        options that left the package, :mod:`sb3_imagine.removed`), and leaving the file's ``load_with``
        (:class:`LoadWithImagineDDPG`, which stops any other loader) unread."""
        if isinstance(path, (str, pathlib.Path)):
            _check_saved_model(pathlib.Path(path))
        custom_objects = {"load_with": LoadWithImagineDDPG(), **(custom_objects or {})}
        custom_objects = {**_as_built_now(path, custom_objects), **custom_objects}
        model = super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)
        for name in (*removed.MODEL_ATTRIBUTES, *CHOOSER_ATTRIBUTES):
            model.__dict__.pop(name, None)
        if isinstance(model.policy, ImaginePolicy):
            saved = getattr(model, "subgoals", None)  # absent from models saved before subgoals existed
            model.set_subgoals(None if saved is None else SubgoalMap.from_json(saved))
        return model


def _buffer_without_env(model: ImagineDDPG, buffer_class: type[ImagineReplayBuffer]) -> ImagineReplayBuffer:
    """The replay buffer of ``model``, built as SB3 builds it but without an env."""
    return buffer_class(
        model.buffer_size,
        model.observation_space,  # type: ignore[arg-type]
        model.action_space,
        device=model.device,
        n_envs=model.n_envs,
        optimize_memory_usage=model.optimize_memory_usage,
        **model.replay_buffer_kwargs,
    )


def _check_saved_model(path: pathlib.Path) -> None:
    """Refuse a path that holds no saved model, naming it as given (SB3 names it with ``.zip`` added)."""
    if path.is_dir():
        inside = " (it holds a model.zip: pass that)" if (path / "model.zip").is_file() else ""
        raise IsADirectoryError(f"{str(path)!r} is a folder, not a saved model{inside}")
    if not path.is_file() and not pathlib.Path(f"{path}.zip").is_file():
        raise FileNotFoundError(
            f"no saved model at {str(path)!r}: give the zip file that model.save() or examples/train_imagine.py "
            "wrote (e.g. runs/imagine/model.zip)"
        )


def _as_built_now(path: str | pathlib.Path | io.BufferedIOBase, custom_objects: dict[str, Any]) -> dict[str, Any]:
    """The keyword dicts of a model file as this package builds them, for ``load``'s ``custom_objects``: the policy's
    with :data:`SAVED_WITHOUT_KEY`'s values where the file lacks them, and the policy's and the replay buffer's
    without the options that left the package (:mod:`sb3_imagine.removed`). Only the file's ``data`` is read, and a
    file object is left where it was.

    :raises ValueError: if the file's networks were built with an option that left the package
    """
    file = open_path(path, "r", suffix="zip")
    start = file.tell()
    try:
        with zipfile.ZipFile(file) as archive:
            data = json_to_data(archive.read("data").decode(), custom_objects)
    finally:
        if file is path:
            file.seek(start)
        else:
            file.close()
    where = str(path) if isinstance(path, (str, pathlib.Path)) else "the model"
    built: dict[str, Any] = {}
    policy_class, buffer_class = data.get("policy_class"), data.get("replay_buffer_class")
    if isinstance(policy_class, type) and issubclass(policy_class, ImaginePolicy):
        saved = dict(data.get("policy_kwargs") or {})
        if removed.differing(saved, removed.POLICY_KWARGS):
            raise ValueError(
                f"{where} was saved with {removed.named(removed.differing(saved, removed.POLICY_KWARGS))}, which "
                f"sb3_imagine no longer builds: load it with the package at commit {removed.COMMIT}, which has it "
                "(docs/defaults.md)"
            )
        built["policy_kwargs"] = {**SAVED_WITHOUT_KEY, **removed.without(saved, removed.POLICY_KWARGS)}
    training_only = removed.differing(data, removed.MODEL_ATTRIBUTES)
    if isinstance(buffer_class, type) and issubclass(buffer_class, ImagineReplayBuffer):
        saved = dict(data.get("replay_buffer_kwargs") or {})
        training_only.update(removed.differing(saved, removed.BUFFER_KWARGS))
        built["replay_buffer_kwargs"] = removed.without(saved, removed.BUFFER_KWARGS)
    if training_only:
        warnings.warn(
            f"{where} was trained with {removed.named(training_only)}, which left sb3_imagine (commit {removed.COMMIT} "
            "has it; docs/defaults.md): the model acts as trained, and trains on with the package's defaults",
            stacklevel=3,
        )
    return built
