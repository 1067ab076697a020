"""IMAGINE's replay buffer: whole episodes, goal-balanced sampling, and hindsight goals scored by the learned reward.

The paper, Section 3.2 (Hindsight Replay, modular batch generator) and Supp. Section 11.2; the
layout and the decision cache are measured in docs/benchmarks.md ("Replay buffer memory", "The learner's speed").
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from gymnasium.wrappers import FlattenObservation
from stable_baselines3.common.buffers import BaseBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.vec_env import VecEnv, VecNormalize
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

from sb3_imagine import removed
from sb3_imagine.decision_cache import DecisionCache
from sb3_imagine.goals import read_feedback
from sb3_imagine.reached_goals import ReachedGoals
from sb3_imagine.relabelling import HindsightRelabelling
from sb3_imagine.reward.network import RewardNetwork

REWARD_SOURCES = ("learned", "oracle")
REWARD_STATES = ("current", "next")


class RelabelStats(NamedTuple):
    """What the last sampled batch looked like (logged by the callback)."""

    n_candidates: int  # candidate goals scored
    n_imagined_candidates: int  # of which imagined
    positive_ratio: float  # share of the batch with reward 0


class ImagineReplayBuffer(HerReplayBuffer):
    """Replay memory of IMAGINE's policy: whole episodes, relabelled with goals scored by a reward function.

    Karch, Lair, Colas et al. (2020), section 3.2 (Hindsight Replay, modular batch generator) and
    Supp. Section 11.2. Sampling a batch: episodes are balanced across goals (a goal is drawn uniformly among the
    goals that some stored episode reached, by the social partner's descriptions of its final state, then an episode
    that reached it, then a step; uniformly over stored episodes while none is labelled); then the relabelling rule
    (``relabelling_class``: :class:`~sb3_imagine.relabelling.HindsightRelabelling`) draws candidate goals among the
    known and imagined ones and gives each transition one, reading the reward function's verdicts on every
    (transition, candidate) pair; rewards are 0 where the goal holds, -1 elsewhere.

    The reward function is the learned R of the policy (attach it with :meth:`attach_reward_network`,
    which ``LearnedRewardCallback`` does) or, with ``reward_source="oracle"``, the env's
    ``compute_reward`` (a baseline). R reads the state s_t of the transition, as the reference
    release does (the paper's Algorithm 1 writes R(s, g) without a time index); pass
    ``reward_state="next"`` to score s_{t+1} instead. Every transition bootstraps (``dones`` are 0):
    episodes end by time limit only.

    **Decision cache** (:class:`~sb3_imagine.decision_cache.DecisionCache`, ``decisions``). R changes only when it
    is refitted, so its verdict "R(s, g) > 0.5" on every stored state and candidate goal is kept as bits, rescored
    where the reward network's ``version`` (bumped by every fit and load) moved on; a batch reads bits instead of
    running R on batch x candidates pairs, with the same decisions (up to float rounding at exactly 0.5).

    **Layout.** Each episode's T + 1 states are stored once (the env's ``achieved_goal`` must
    equal its ``observation``, as in Playground-v1); the state features that the env lists in
    ``episode_constant_features`` (Playground-v1: object types and colours, 210 of 240) are stored
    once per episode, the others per step. A million transitions take about 0.20 GB with the
    decision bits of 315 goals (``benchmarks/buffer_memory.py``), against 3.9 GB in SB3's
    ``HerReplayBuffer``. Everything sampled lives on ``device``: with ``device="cuda"`` a batch is
    drawn and relabelled on the GPU.

    :param buffer_size: capacity in transitions (all envs together), rounded down to whole episodes, at least one
        per env (rl_zoo3's enjoy asks for 1)
    :param observation_space: the goal-env ``Dict`` space
    :param action_space: the action space
    :param env: the training VecEnv (SB3 injects it); read for ``episode_constant_features`` and
        used for ``reward_source="oracle"``
    :param device: torch device of the storage and of the sampled batches
    :param n_envs: number of parallel envs
    :param optimize_memory_usage: not supported (the layout is already compact)
    :param handle_timeout_termination: ignored: every transition bootstraps
    :param max_episode_steps: steps per episode (50 in the Playground)
    :param n_candidate_goals: candidate goals scored per batch
    :param imagined_fraction: share of the candidates drawn from imagined goals when there are some
    :param positive_fraction: share of the batch to relabel with a goal the state achieves, where possible
    :param reward_source: ``"learned"`` (R) or ``"oracle"`` (the env's ``compute_reward``)
    :param reward_state: ``"current"`` (s_t, the reference) or ``"next"`` (s_{t+1})
    :param goal_balanced: balance episodes across reached goals (else uniform over episodes)
    :param relabelling_class: the relabelling rule, built with ``n_candidate_goals``, ``imagined_fraction`` and
        ``positive_fraction`` (:class:`~sb3_imagine.relabelling.HindsightRelabelling`, IMAGINE's)
    :param seed: seed of the buffer's sampling generators (default: drawn from NumPy's global generator,
        which the algorithm seeds with its own seed)
    """

    actions: th.Tensor  # type: ignore[assignment]  # (n_slots, T, action_dim), on the buffer's device

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Dict,
        action_space: spaces.Space,
        env: VecEnv | None = None,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        max_episode_steps: int = 50,
        n_candidate_goals: int = 50,
        imagined_fraction: float = 0.5,
        positive_fraction: float = 0.5,
        reward_source: str = "learned",
        reward_state: str = "current",
        goal_balanced: bool = True,
        relabelling_class: type[HindsightRelabelling] = HindsightRelabelling,
        seed: int | None = None,
    ) -> None:
        _check_arguments(observation_space, env, optimize_memory_usage, max_episode_steps, reward_source, reward_state)
        relabelling = relabelling_class(n_candidate_goals, imagined_fraction, positive_fraction)
        # Why subclass HerReplayBuffer but skip its __init__: being one is what SB3 keys on (OffPolicyAlgorithm builds a
        # HerReplayBuffer subclass with env=self.env, load_replay_buffer calls set_env on one); its __init__ allocates
        # per-transition arrays (3.9 GB per million Playground transitions) that the layout below replaces, and its
        # sampling is overridden whole: so only BaseBuffer's part of the set-up runs.
        BaseBuffer.__init__(self, buffer_size, observation_space, action_space, device, n_envs=n_envs)
        state_space, goal_space = observation_space["observation"], observation_space["desired_goal"]
        assert isinstance(state_space, spaces.Box) and isinstance(goal_space, spaces.MultiDiscrete)
        if observation_space["achieved_goal"].shape != state_space.shape:
            raise ValueError("ImagineReplayBuffer stores one state per step: achieved_goal must be the observation")
        self.env = env
        self.handle_timeout_termination = False  # read by SB3's load_replay_buffer; episodes end by time limit only
        self.max_episode_steps = max_episode_steps
        self.relabelling = relabelling
        self.reward_source = reward_source
        self.reward_state = reward_state
        self.goal_balanced = goal_balanced
        # Whole episodes, at least one per env (two envs never write one slot), as SB3's buffers keep a step per env.
        self.n_slots = max(buffer_size // max_episode_steps, n_envs)
        self.state_dim = int(state_space.shape[0])
        self.goal_length = len(goal_space.nvec)
        self.constant_features = constant = _episode_constant_features(env, self.state_dim)
        self.varying_features = np.setdiff1d(np.arange(self.state_dim), constant)
        # [constant, varying] columns -> state order
        self._state_order = th.as_tensor(np.argsort(np.concatenate([constant, self.varying_features])), device=self.device)
        self.constants = th.zeros((self.n_slots, len(constant)), device=self.device)
        self.varying = th.zeros((self.n_slots, max_episode_steps + 1, len(self.varying_features)), device=self.device)
        self.actions = th.zeros((self.n_slots, max_episode_steps, self.action_dim), device=self.device)
        self.goals = np.zeros((self.n_slots, self.goal_length), dtype=np.int64)
        self.lengths = np.zeros(self.n_slots, dtype=np.int64)  # 0 until the episode is complete
        self.n_allocated = 0  # episodes started so far; episode e lives in slot e % n_slots
        self._env_episode = np.full(n_envs, -1, dtype=np.int64)  # episode each env is writing, -1 = none yet
        self._env_step = np.zeros(n_envs, dtype=np.int64)
        self._env_constants = np.zeros((n_envs, len(constant)), dtype=np.float32)
        self.reached = ReachedGoals()  # goal-balanced sampling: the episodes that reached each goal, by the partner
        self._known_ids = np.zeros((0, self.goal_length), dtype=np.int64)
        self._imagined_ids = np.zeros((0, self.goal_length), dtype=np.int64)
        self._reward_network: RewardNetwork | None = None
        self.decisions = DecisionCache(self.n_slots, max_episode_steps + 1, self.goal_length, self.device)
        self._candidate_columns = np.zeros(0, dtype=np.int64)  # the decision-cache column of each candidate goal
        # Without a seed, draw one from NumPy's global generator, which SB3 seeds from the model's seed.
        seed = seed if seed is not None else int(np.random.randint(2**31))  # noqa: NPY002
        self.rng = np.random.default_rng(seed)
        self._generator = th.Generator(device=self.device).manual_seed(seed)
        self._last_stats: tuple[int, int, th.Tensor | float] = (0, 0, 0.0)

    # ------------------------------------------------------------------------------------------------
    # Wiring (done by LearnedRewardCallback)
    # ------------------------------------------------------------------------------------------------
    def attach_reward_network(self, network: RewardNetwork) -> None:
        """Use ``network`` to score relabelled goals (the policy's, attached by ``LearnedRewardCallback``)."""
        if network is not self._reward_network:
            self._reward_network = network
            self.decisions.forget_scores()

    def set_goals(self, known_ids: np.ndarray, imagined_ids: np.ndarray) -> None:
        """The candidate goals for relabelling, as word ids: (n_known, L) and (n_imagined, L)."""
        self._known_ids = np.asarray(known_ids, dtype=np.int64).reshape(-1, self.goal_length)
        self._imagined_ids = np.asarray(imagined_ids, dtype=np.int64).reshape(-1, self.goal_length)
        rows = list(map(tuple, np.concatenate([self._known_ids, self._imagined_ids]).tolist()))
        self._candidate_columns = self.decisions.columns_of(rows)

    @property
    def last_stats(self) -> RelabelStats:
        """Candidates and positive share of the last sampled batch (reading it waits for the device)."""
        n_candidates, n_imagined, ratio = self._last_stats
        return RelabelStats(n_candidates, n_imagined, float(ratio))

    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()
        # The reward network lives in the policy (saved with the model) and is re-attached at training start.
        state["_reward_network"] = None
        state["_generator"] = self._generator.get_state()
        state["_last_stats"] = tuple(self.last_stats)
        # Only the slots written so far travel; the decision bits are recomputed by the network attached next.
        n_stored = min(self.n_allocated, self.n_slots)
        for name in ("constants", "varying", "actions"):
            state[name] = getattr(self, name)[:n_stored].cpu().clone()
        state["_n_slots_stored"] = n_stored
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        generator_state, n_stored = state.pop("_generator"), state.pop("_n_slots_stored")
        self.__dict__.update(_as_pickled_now(state))
        self.env = None  # as in HerReplayBuffer: call set_env() (SB3's load_replay_buffer does)
        for name in ("constants", "varying", "actions"):
            stored = getattr(self, name)
            full = th.zeros((self.n_slots, *stored.shape[1:]), dtype=stored.dtype, device=self.device)
            full[:n_stored] = stored.to(self.device)
            setattr(self, name, full)
        self._generator = th.Generator(device=self.device)
        self._generator.set_state(generator_state)

    @property
    def scorer_version(self) -> int | None:
        """The version of the scorer the decision bits follow (R's, 0 for the oracle); None while no R is attached."""
        return None if self.reward_source == "learned" and self._reward_network is None else self._scorer_version()

    @property
    def n_episodes_in_progress(self) -> int:
        """Episodes being written (an env between its reset and its episode's end)."""
        return int((self._env_episode >= 0).sum())

    def truncate_last_trajectory(self) -> None:
        """Drop the episodes that were being written (SB3 calls it after ``load_replay_buffer``): never complete, they
        were never sampled; the next ``add`` starts new episodes."""
        if (self._env_episode >= 0).any():
            warnings.warn(
                "The episodes in progress when the replay buffer was saved are dropped; their transitions are not "
                "sampled. Use truncate_last_trajectory=False to go on with them in the same episodes.",
                stacklevel=2,
            )
        self._env_episode[:] = -1

    # ------------------------------------------------------------------------------------------------
    # Storage
    # ------------------------------------------------------------------------------------------------
    def add(  # type: ignore[override]
        self,
        obs: dict[str, np.ndarray],
        next_obs: dict[str, np.ndarray],
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        # The env's reward is deliberately ignored: rewards come from the agent's own reward function.
        states = np.asarray(obs["observation"], dtype=np.float32).reshape(self.n_envs, self.state_dim)
        next_states = np.asarray(next_obs["observation"], dtype=np.float32).reshape(self.n_envs, self.state_dim)
        for env_index in np.flatnonzero(self._env_episode < 0):
            self._start_episode(int(env_index), obs["desired_goal"][env_index], states[env_index])
        if self._env_step.max() >= self.max_episode_steps:
            raise ValueError(f"an episode ran past max_episode_steps={self.max_episode_steps}; pass the env's episode length")
        if not np.array_equal(next_states[:, self.constant_features], self._env_constants):
            raise ValueError(
                "a state feature listed in the env's episode_constant_features changed within an episode; "
                "the env must only list features that keep their reset value"
            )
        slots = th.as_tensor(self._env_episode % self.n_slots)
        steps = th.as_tensor(self._env_step)
        self.varying[slots, steps + 1] = th.as_tensor(next_states[:, self.varying_features]).to(self.device)
        self.actions[slots, steps] = th.as_tensor(np.asarray(action, dtype=np.float32).reshape(self.n_envs, -1)).to(
            self.device
        )
        self._env_step += 1
        for env_index in np.flatnonzero(done):
            # The goals an episode reached are what the partner said of its final state, read as the callback reads
            # them; every one counts for goal-balanced sampling, whether or not it may become a known goal.
            self._finish_episode(int(env_index), read_feedback(infos[env_index]).positives)
        self.pos = self.n_allocated % self.n_slots
        self.full = self.n_allocated > self.n_slots

    def _start_episode(self, env_index: int, goal_ids: np.ndarray, state: np.ndarray) -> None:
        episode = self.n_allocated
        self.n_allocated += 1
        slot = episode % self.n_slots
        self.lengths[slot] = 0  # overwrites the oldest episode: it can no longer be sampled
        self.decisions.forget_scores(slot)
        self.goals[slot] = goal_ids
        self._env_constants[env_index] = state[self.constant_features]
        self.constants[slot] = th.as_tensor(state[self.constant_features]).to(self.device)
        self.varying[slot, 0] = th.as_tensor(state[self.varying_features]).to(self.device)
        self._env_episode[env_index] = episode
        self._env_step[env_index] = 0

    def _finish_episode(self, env_index: int, descriptions: list[str]) -> None:
        episode = int(self._env_episode[env_index])
        self.lengths[episode % self.n_slots] = self._env_step[env_index]
        self.reached.add(episode, descriptions)
        self._env_episode[env_index] = -1

    @property
    def n_known(self) -> int:
        """Known goals among the candidates (the first of :attr:`candidate_ids`)."""
        return len(self._known_ids)

    @property
    def candidate_ids(self) -> np.ndarray:
        """(n_candidates, L) word ids of the candidate goals: the known, then the imagined ones of :meth:`set_goals`."""
        return np.concatenate([self._known_ids, self._imagined_ids])

    def candidate_bits(self, chunk_episodes: int = 256) -> Iterator[tuple[np.ndarray, th.Tensor, th.Tensor]]:
        """Whether each candidate goal (the known, then the imagined ones of :meth:`set_goals`) holds in each state of
        the complete episodes, by the buffer's scorer (R or the oracle), ``chunk_episodes`` episodes at a time:
        (slots (n,), bits (n, T + 1, n_candidates) bool, lengths (n,)) per chunk."""
        if len(self._candidate_columns) == 0:
            return
        columns = th.as_tensor(self._candidate_columns, device=self.device)
        complete = np.flatnonzero(self.lengths > 0)
        for start in range(0, len(complete), chunk_episodes):
            slots = complete[start : start + chunk_episodes]
            self._refresh_decisions(slots)
            bits = self.decisions.holds(th.as_tensor(slots, device=self.device), None, columns)
            yield slots, bits, th.as_tensor(self.lengths[slots], device=self.device)

    def described(self, sentences: list[str]) -> np.ndarray:
        """(n_slots, len(sentences)) bool: whether the social partner said each sentence at the end of the episode
        stored in each slot (what the episode reached, by the partner's word)."""
        return self.reached.said(sentences, self.n_allocated - self.n_slots, self.n_slots)

    def episode_states(self, slot: int) -> np.ndarray:
        """The (T + 1, state_dim) states of the episode in ``slot``, as the env emitted them."""
        steps = th.arange(self.max_episode_steps + 1, device=self.device)
        return self._states(th.full_like(steps, slot), steps).cpu().numpy()

    def _states(self, slots: th.Tensor, steps: th.Tensor) -> th.Tensor:
        """(n, state_dim) states of step ``steps`` of the episodes in ``slots`` (both (n,) on the device)."""
        # (n, n_constant) and (n, n_varying) -> (n, state_dim) in the env's feature order
        return th.cat([self.constants[slots], self.varying[slots, steps]], dim=1)[:, self._state_order]

    @property
    def nbytes(self) -> int:
        """Bytes held by the storage and the decision cache (everything that grows with ``buffer_size``)."""
        tensors: tuple[th.Tensor, ...] = (self.constants, self.varying, self.actions)
        arrays: tuple[np.ndarray, ...] = (self.goals, self.lengths)
        storage = sum(t.nelement() * t.element_size() for t in tensors) + sum(int(a.nbytes) for a in arrays)
        return storage + self.decisions.nbytes

    def size(self) -> int:
        """Transitions stored in complete episodes."""
        return int(self.lengths.sum())

    def reset(self) -> None:
        self.lengths[:] = 0
        self.n_allocated = 0
        self._env_episode[:] = -1
        self.reached.clear()
        self.decisions.forget_scores()
        super().reset()

    # ------------------------------------------------------------------------------------------------
    # Scoring for the decision cache: whether the reward function holds for a state and a goal
    # ------------------------------------------------------------------------------------------------
    def _scorer_version(self) -> int:
        return 0 if self.reward_source == "oracle" else self._attached_network().version  # the oracle never changes

    def _attached_network(self) -> RewardNetwork:
        if self._reward_network is None:
            raise RuntimeError(
                "no reward network attached to ImagineReplayBuffer: train with LearnedRewardCallback (which attaches the "
                "policy's), or use reward_source='oracle'"
            )
        return self._reward_network

    def judge(self, states: np.ndarray, goal_ids: np.ndarray) -> np.ndarray:
        """Whether each goal holds in its state by the buffer's scorer, R (> 0.5) or the env's oracle: aligned pairs,
        (n, state_dim), (n, L) -> (n,) bool."""
        if self.reward_source == "oracle":
            return self._oracle_holds(np.asarray(states), np.asarray(goal_ids))
        network = self._attached_network()
        device = next(network.parameters()).device
        with th.no_grad():
            scores = network(
                th.as_tensor(np.asarray(states, dtype=np.float32), device=device), th.as_tensor(goal_ids, device=device)
            )
        return (scores > 0.5).cpu().numpy()

    def _oracle_holds(self, states: np.ndarray, goal_ids: np.ndarray) -> np.ndarray:
        """The env's oracle on aligned pairs (states[i], goal_ids[i]): (n, state_dim), (n, L) -> (n,) bool."""
        assert self.env is not None, "reward_source='oracle' needs the env: pass it to the buffer"
        rewards = self.env.env_method("compute_reward", states, goal_ids, None, indices=[0])[0]
        return np.asarray(rewards) == 0

    def _refresh_decisions(self, slots: np.ndarray) -> None:
        """Score, for the episodes in ``slots``, every state against the goal columns it lacks."""
        self.decisions.refresh(slots, self._scorer_version(), self._score_episodes)

    def _score_episodes(self, slots: np.ndarray, goal_ids: np.ndarray) -> th.Tensor:
        """Every state of the episodes in ``slots`` against every goal: (len(slots) * (T + 1), n_goals) bool."""
        n_rows = self.max_episode_steps + 1
        slot_tensor = th.as_tensor(slots, device=self.device).repeat_interleave(n_rows)
        step_tensor = th.arange(n_rows, device=self.device).repeat(len(slots))
        states = self._states(slot_tensor, step_tensor)
        n_states, n_goals = len(states), len(goal_ids)
        if self.reward_source == "oracle":
            # every state with every goal: (n_states * n_goals, ...) pairs, goals varying fastest
            holds = self._oracle_holds(np.repeat(states.cpu().numpy(), n_goals, axis=0), np.tile(goal_ids, (n_states, 1)))
            return th.as_tensor(holds, device=self.device).reshape(n_states, n_goals)
        # R by episode: the inputs that keep their value over an episode enter its first layer once per episode
        episodes = states.view(len(slots), n_rows, self.state_dim)
        probabilities = self._attached_network().predict_episodes(episodes, th.as_tensor(goal_ids, device=self.device))
        return probabilities.view(n_states, n_goals) > 0.5

    # ------------------------------------------------------------------------------------------------
    # Sampling
    # ------------------------------------------------------------------------------------------------
    def sample(self, batch_size: int, env: VecNormalize | None = None) -> DictReplayBufferSamples:  # type: ignore[override]
        if env is not None:
            raise ValueError("ImagineReplayBuffer does not normalise observations (the reference does not either)")
        slots, steps = self._sample_transitions(batch_size)
        slot_tensor, step_tensor = th.as_tensor(slots).to(self.device), th.as_tensor(steps).to(self.device)
        states = self._states(slot_tensor, step_tensor)
        next_states = self._states(slot_tensor, step_tensor + 1)
        shift = 0 if self.reward_state == "current" else 1  # the state R scores: s_t, or s_{t+1}
        goals, rewards = self._relabel(
            slots, slot_tensor, step_tensor + shift, states if self.reward_state == "current" else next_states
        )
        return DictReplayBufferSamples(
            # The same goal tensor for both, so the policy embeds it once per gradient step.
            observations={"observation": states, "desired_goal": goals},
            actions=self.actions[slot_tensor, step_tensor],
            next_observations={"observation": next_states, "desired_goal": goals},
            dones=th.zeros((batch_size, 1), device=self.device),
            rewards=rewards.reshape(-1, 1),
        )

    def _sample_transitions(self, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
        """(slots, steps) of ``batch_size`` transitions of complete episodes."""
        episodes = self.reached.sample(batch_size, self.n_allocated - self.n_slots, self.rng) if self.goal_balanced else None
        if episodes is not None:
            slots = episodes % self.n_slots
        else:
            complete = np.flatnonzero(self.lengths > 0)
            if len(complete) == 0:
                raise RuntimeError("no complete episode in the buffer yet: collect at least one episode before training")
            slots = complete[self.rng.integers(len(complete), size=batch_size)]
        steps = (self.rng.random(batch_size) * self.lengths[slots]).astype(np.int64)
        return slots, steps

    def _relabel(
        self, slots: np.ndarray, slot_tensor: th.Tensor, steps: th.Tensor, states: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor]:
        """New goals (batch, L) and their rewards (batch,) in {-1, 0} for a batch of transitions whose scored states are
        at ``steps``."""
        n_known, n_imagined = len(self._known_ids), len(self._imagined_ids)
        if n_known == 0:
            # Nothing known yet: keep the episodes' own goals, scored like any other.
            positive = th.as_tensor(self.judge(states.cpu().numpy(), self.goals[slots]), device=self.device)
            self._last_stats = (0, 0, positive.float().mean())
            return th.as_tensor(self.goals[slots], device=self.device), th.where(positive, 0.0, -1.0)

        def holds(candidates: np.ndarray) -> th.Tensor:
            self._refresh_decisions(slots)
            # (batch, n_candidates): the bits of the candidates' columns
            return self.decisions.holds(
                slot_tensor, steps, th.as_tensor(self._candidate_columns[candidates], device=self.device)
            )

        relabelled = self.relabelling.relabel(n_known, n_imagined, holds, self.rng, self._generator)
        candidate_ids = self.candidate_ids[relabelled.candidates]
        self._last_stats = (len(relabelled.candidates), relabelled.n_imagined, relabelled.is_positive.float().mean())
        goals = th.as_tensor(candidate_ids, device=self.device)[relabelled.choice]
        return goals, th.where(relabelled.is_positive, 0.0, -1.0)


def _check_arguments(
    observation_space: spaces.Space,
    env: VecEnv | None,
    optimize_memory_usage: bool,
    max_episode_steps: int,
    reward_source: str,
    reward_state: str,
) -> None:
    """Refuse what :class:`ImagineReplayBuffer` cannot store or score, saying what to pass instead."""
    if not (
        isinstance(observation_space, spaces.Dict)
        and isinstance(observation_space.spaces.get("observation"), spaces.Box)
        and isinstance(observation_space.spaces.get("achieved_goal"), spaces.Box)
        and isinstance(observation_space.spaces.get("desired_goal"), spaces.MultiDiscrete)
    ):
        raise ValueError(_not_a_goal_env(observation_space, env))
    if optimize_memory_usage:
        raise ValueError("ImagineReplayBuffer does not support optimize_memory_usage (it stores each state once already)")
    if max_episode_steps < 1:
        raise ValueError(f"max_episode_steps must be positive, got {max_episode_steps}")
    if reward_source not in REWARD_SOURCES:
        raise ValueError(f"unknown reward_source {reward_source!r}; choose one of {REWARD_SOURCES}")
    if reward_state not in REWARD_STATES:
        raise ValueError(f"unknown reward_state {reward_state!r}; choose one of {REWARD_STATES}")


def _not_a_goal_env(observation_space: spaces.Space, env: VecEnv | None) -> str:
    """Why ``observation_space`` cannot be stored, and what to do about it."""
    message = (
        "ImagineReplayBuffer needs a goal env: a Dict observation space with Box 'observation' and 'achieved_goal' "
        "and MultiDiscrete 'desired_goal' (word ids), such as Playground-v1's"
    )
    if env is not None and isinstance(observation_space, spaces.Box) and any(env.env_is_wrapped(FlattenObservation)):
        return (
            f"{message}; the env's observations are flattened into a Box of shape {observation_space.shape} by "
            "gymnasium's FlattenObservation wrapper: remove it (the policy reads the goal's word ids from the Dict)"
        )
    if isinstance(observation_space, spaces.Dict):
        shown = ", ".join(f"{key!r}: {type(space).__name__}" for key, space in observation_space.spaces.items())
        return f"{message}; got a Dict with {{{shown}}}"
    return f"{message}; got {type(observation_space).__name__} of shape {observation_space.shape}"


def _episode_constant_features(env: VecEnv | None, state_dim: int) -> np.ndarray:
    """The env's ``episode_constant_features`` (indices of the state fixed within an episode), or none."""
    if env is None:
        return np.zeros(0, dtype=np.int64)
    try:
        features = env.get_attr("episode_constant_features", indices=[0])[0]
    except AttributeError:
        return np.zeros(0, dtype=np.int64)
    features = np.unique(np.asarray(features, dtype=np.int64))
    if len(features) and (features.min() < 0 or features.max() >= state_dim):
        raise ValueError(f"the env's episode_constant_features must be indices of the {state_dim}-value state")
    return features


def _as_pickled_now(state: dict[str, Any]) -> dict[str, Any]:
    """A pickled buffer's state as this version pickles it: without the options that left the package
    (:mod:`sb3_imagine.removed`), and with the parts that became classes of their own (the decision cache, the
    relabelling rule, the reached goals) built from the attributes that held them."""
    state = removed.without(state, removed.BUFFER_KWARGS)
    if "decisions" not in state:
        state["decisions"] = _cache_of_old_buffer(state)
    if "relabelling" not in state:
        settings = [state.pop(name) for name in ("n_candidate_goals", "imagined_fraction", "positive_fraction")]
        state["relabelling"] = HindsightRelabelling(*settings)
    if "reached" not in state:
        state["reached"] = ReachedGoals()
        state["reached"].episodes, state["reached"].start = state.pop("_reached"), state.pop("_reached_start")
    return state


def _cache_of_old_buffer(state: dict[str, Any]) -> DecisionCache:
    """The decision cache of a buffer pickled when its columns and scores were attributes of the buffer (its bits were
    never pickled: they are recomputed, as after any load)."""
    cache = DecisionCache.__new__(DecisionCache)
    cache.__setstate__(
        {
            "n_slots": state["n_slots"],
            "n_rows": state["max_episode_steps"] + 1,
            "goal_length": state["goal_length"],
            "device": state["device"],
            "column_of": state.pop("_column_of"),
            "column_goals": state.pop("_column_goals"),
            "n_columns_allocated": state.pop("_n_columns_allocated"),
            "scored_version": state.pop("_scored_version"),
            "scored_columns": state.pop("_scored_columns"),
        }
    )
    state.pop("_decisions", None)
    return cache
