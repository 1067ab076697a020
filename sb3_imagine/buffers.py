"""IMAGINE's replay buffer: whole episodes, goal-balanced sampling, and hindsight goals scored by the learned reward.

imagine.md section 5 ("HER goal substitution", "episode sampling", "reward timing") and sb3.md.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import BaseBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.vec_env import VecEnv, VecNormalize
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

from sb3_imagine.reward import RewardNetwork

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
    imagine.md section 5. Sampling a batch:

    1. episodes are balanced across goals: a goal is drawn uniformly among the goals that some
       stored episode reached (by the social partner's descriptions of its final state), then an
       episode that reached it, then a step (uniformly over stored episodes while none is labelled);
    2. up to ``n_candidate_goals`` candidate goals are drawn from the known goals, half of them
       from the imagined goals once there are some;
    3. the reward function scores every (transition, candidate) pair in one batched pass;
    4. each transition gets a candidate goal: positives for half of the batch where possible,
       negatives for the rest; rewards are 0 (positive) or -1 (negative).

    The reward function is the learned R of the policy (attach it with :meth:`attach_reward_network`,
    which ``LearnedRewardCallback`` does) or, with ``reward_source="oracle"``, the env's
    ``compute_reward`` (a baseline). R reads the state s_t of the transition, as the reference
    release does (the paper's Algorithm 1 writes R(s, g) without a time index); pass
    ``reward_state="next"`` to score s_{t+1} instead. Every transition bootstraps (``dones`` are 0):
    episodes end by time limit only.

    Each episode's states are stored once, T + 1 of them for T steps (the env's ``achieved_goal``
    must equal its ``observation``, as in Playground-v1), so a million transitions of the 240-value
    state take about 0.98 GB, against 3.9 GB in SB3's ``HerReplayBuffer``.

    :param buffer_size: capacity in transitions (all envs together)
    :param observation_space: the goal-env ``Dict`` space
    :param action_space: the action space
    :param env: the training VecEnv (SB3 injects it); used for ``reward_source="oracle"``
    :param device: torch device of the sampled batches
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
    :param seed: seed of the buffer's sampling generator (default: drawn from NumPy's global generator,
        which the algorithm seeds with its own seed)
    """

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
        seed: int | None = None,
    ) -> None:
        if optimize_memory_usage:
            raise ValueError("ImagineReplayBuffer does not support optimize_memory_usage (it stores each state once already)")
        if reward_source not in REWARD_SOURCES:
            raise ValueError(f"unknown reward_source {reward_source!r}; choose one of {REWARD_SOURCES}")
        if reward_state not in REWARD_STATES:
            raise ValueError(f"unknown reward_state {reward_state!r}; choose one of {REWARD_STATES}")
        for name, fraction in (("imagined_fraction", imagined_fraction), ("positive_fraction", positive_fraction)):
            if not 0.0 <= fraction <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {fraction}")
        if n_candidate_goals < 1 or max_episode_steps < 1:
            raise ValueError(
                f"n_candidate_goals and max_episode_steps must be positive, got {n_candidate_goals}, {max_episode_steps}"
            )
        if buffer_size < max_episode_steps:
            raise ValueError(f"buffer_size ({buffer_size}) must hold at least one episode of {max_episode_steps} steps")
        # Skip DictReplayBuffer's allocation of observations and next observations: episodes are stored below.
        BaseBuffer.__init__(self, buffer_size, observation_space, action_space, device, n_envs=n_envs)
        state_space, goal_space = observation_space["observation"], observation_space["desired_goal"]
        assert isinstance(state_space, spaces.Box) and isinstance(goal_space, spaces.MultiDiscrete)
        if observation_space["achieved_goal"].shape != state_space.shape:
            raise ValueError("ImagineReplayBuffer stores one state per step: achieved_goal must be the observation")
        self.env = env
        self.max_episode_steps = max_episode_steps
        self.n_candidate_goals = n_candidate_goals
        self.imagined_fraction = imagined_fraction
        self.positive_fraction = positive_fraction
        self.reward_source = reward_source
        self.reward_state = reward_state
        self.goal_balanced = goal_balanced
        self.n_slots = buffer_size // max_episode_steps
        state_dim = state_space.shape[0]
        self.states = np.zeros((self.n_slots, max_episode_steps + 1, state_dim), dtype=np.float32)
        self.actions = np.zeros((self.n_slots, max_episode_steps, self.action_dim), dtype=np.float32)
        self.goals = np.zeros((self.n_slots, len(goal_space.nvec)), dtype=np.int64)
        self.lengths = np.zeros(self.n_slots, dtype=np.int64)  # 0 until the episode is complete
        self.n_allocated = 0  # episodes started so far; episode e lives in slot e % n_slots
        self._env_episode = np.full(n_envs, -1, dtype=np.int64)  # episode each env is writing, -1 = none yet
        self._env_step = np.zeros(n_envs, dtype=np.int64)
        # Goal-balanced sampling: per reached goal (the sentence heard), the episodes that reached it, in order.
        self._reached: dict[str, list[int]] = {}
        self._reached_start: dict[str, int] = {}
        self._known_ids = np.zeros((0, goal_space.shape[0]), dtype=np.int64)
        self._imagined_ids = np.zeros((0, goal_space.shape[0]), dtype=np.int64)
        self._reward_network: RewardNetwork | None = None
        self._embeddings: th.Tensor | None = None  # of known then imagined goals, refreshed after each reward fit
        # Without a seed, draw one from NumPy's global generator, which SB3 seeds from the model's seed.
        self.rng = np.random.default_rng(seed if seed is not None else int(np.random.randint(2**31)))  # noqa: NPY002
        self.last_stats = RelabelStats(0, 0, 0.0)

    # ------------------------------------------------------------------------------------------------
    # Wiring (done by LearnedRewardCallback)
    # ------------------------------------------------------------------------------------------------
    def attach_reward_network(self, network: RewardNetwork) -> None:
        """Use ``network`` to score relabelled goals (the policy's, attached by ``LearnedRewardCallback``)."""
        self._reward_network = network
        self.refresh_goal_embeddings()

    def set_goals(self, known_ids: np.ndarray, imagined_ids: np.ndarray) -> None:
        """The candidate goals for relabelling, as word ids: (n_known, L) and (n_imagined, L)."""
        self._known_ids = np.asarray(known_ids, dtype=np.int64).reshape(-1, self.goals.shape[1])
        self._imagined_ids = np.asarray(imagined_ids, dtype=np.int64).reshape(-1, self.goals.shape[1])
        self.refresh_goal_embeddings()

    def refresh_goal_embeddings(self) -> None:
        """Recompute the candidate goals' embeddings: after every change of goals or of the reward network."""
        if self._reward_network is None:
            self._embeddings = None
            return
        ids = np.concatenate([self._known_ids, self._imagined_ids])
        with th.no_grad():
            self._embeddings = self._reward_network.embed(th.as_tensor(ids, device=self.device))

    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()
        # The reward network lives in the policy (saved with the model) and is re-attached at training start.
        state["_reward_network"] = state["_embeddings"] = None
        return state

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
        for env_index in range(self.n_envs):
            if self._env_episode[env_index] < 0:
                self._start_episode(env_index, obs["desired_goal"][env_index])
            episode, step = self._env_episode[env_index], self._env_step[env_index]
            slot = episode % self.n_slots
            if step >= self.max_episode_steps:
                raise ValueError(
                    f"an episode ran past max_episode_steps={self.max_episode_steps}; pass the env's episode length"
                )
            if step == 0:
                self.states[slot, 0] = obs["observation"][env_index]
            self.states[slot, step + 1] = next_obs["observation"][env_index]
            self.actions[slot, step] = np.asarray(action[env_index]).reshape(self.action_dim)
            self._env_step[env_index] += 1
            if done[env_index]:
                self._finish_episode(env_index, infos[env_index].get("descriptions", []))
        self.pos = self.n_allocated % self.n_slots
        self.full = self.n_allocated > self.n_slots

    def _start_episode(self, env_index: int, goal_ids: np.ndarray) -> None:
        episode = self.n_allocated
        self.n_allocated += 1
        slot = episode % self.n_slots
        self.lengths[slot] = 0  # overwrites the oldest episode: it can no longer be sampled
        self.goals[slot] = goal_ids
        self._env_episode[env_index] = episode
        self._env_step[env_index] = 0

    def _finish_episode(self, env_index: int, descriptions: list[str]) -> None:
        episode = int(self._env_episode[env_index])
        self.lengths[episode % self.n_slots] = self._env_step[env_index]
        for goal in descriptions:
            self._reached.setdefault(goal, []).append(episode)
            self._reached_start.setdefault(goal, 0)
        self._env_episode[env_index] = -1

    def size(self) -> int:
        """Transitions stored in complete episodes."""
        return int(self.lengths.sum())

    def reset(self) -> None:
        self.lengths[:] = 0
        self.n_allocated = 0
        self._env_episode[:] = -1
        self._reached.clear()
        self._reached_start.clear()
        super().reset()

    # ------------------------------------------------------------------------------------------------
    # Sampling
    # ------------------------------------------------------------------------------------------------
    def sample(self, batch_size: int, env: VecNormalize | None = None) -> DictReplayBufferSamples:  # type: ignore[override]
        if env is not None:
            raise ValueError("ImagineReplayBuffer does not normalise observations (the reference does not either)")
        slots, steps = self._sample_transitions(batch_size)
        states = self.states[slots, steps]
        next_states = self.states[slots, steps + 1]
        goals, rewards = self._relabel(states if self.reward_state == "current" else next_states, self.goals[slots])
        goal_tensor = self.to_torch(goals)
        return DictReplayBufferSamples(
            # The same goal tensor for both, so the policy embeds it once per gradient step.
            observations={"observation": self.to_torch(states), "desired_goal": goal_tensor},
            actions=self.to_torch(self.actions[slots, steps]),
            next_observations={"observation": self.to_torch(next_states), "desired_goal": goal_tensor},
            dones=th.zeros((batch_size, 1), device=self.device),
            rewards=self.to_torch(rewards.reshape(-1, 1)),
        )

    def _sample_transitions(self, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
        """(slots, steps) of ``batch_size`` transitions of complete episodes."""
        oldest_valid = self.n_allocated - self.n_slots
        reached = [goal for goal in self._reached if self._prune(goal, oldest_valid)] if self.goal_balanced else []
        if reached:
            # A goal uniformly among the reached ones, then an episode that reached it.
            chosen = self.rng.integers(len(reached), size=batch_size)
            episodes = np.empty(batch_size, dtype=np.int64)
            for index in np.unique(chosen):
                where = np.flatnonzero(chosen == index)
                candidates = self._reached[reached[index]]
                start = self._reached_start[reached[index]]
                episodes[where] = [candidates[i] for i in self.rng.integers(start, len(candidates), size=len(where))]
            slots = episodes % self.n_slots
        else:
            complete = np.flatnonzero(self.lengths > 0)
            if len(complete) == 0:
                raise RuntimeError("no complete episode in the buffer yet: collect at least one episode before training")
            slots = complete[self.rng.integers(len(complete), size=batch_size)]
        steps = (self.rng.random(batch_size) * self.lengths[slots]).astype(np.int64)
        return slots, steps

    def _prune(self, goal: str, oldest_valid: int) -> bool:
        """Skip the episodes of this goal that were overwritten (a prefix, since episodes are appended in order)."""
        episodes, start = self._reached[goal], self._reached_start[goal]
        while start < len(episodes) and episodes[start] < oldest_valid:
            start += 1
        if start > 4096:  # drop the stale prefix now and then
            del episodes[:start]
            start = 0
        self._reached_start[goal] = start
        return start < len(episodes)

    def _relabel(self, states: np.ndarray, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """New goals and their rewards in {-1, 0} for a batch of states (imagine.md section 5)."""
        n_known, n_imagined = len(self._known_ids), len(self._imagined_ids)
        if n_known == 0:
            # Nothing known yet: keep the episodes' own goals, scored like any other.
            candidates = np.arange(0)
            positive = self._score(states, goals[:, None, :]).reshape(-1, 1)
            self.last_stats = RelabelStats(0, 0, float(positive.mean()))
            return goals, np.where(positive[:, 0], 0.0, -1.0).astype(np.float32)
        n_from_imagined = min(n_imagined, round(self.n_candidate_goals * self.imagined_fraction)) if n_imagined else 0
        n_from_known = min(n_known, self.n_candidate_goals - n_from_imagined)
        candidates = np.concatenate(
            [
                self.rng.choice(n_known, size=n_from_known, replace=False),
                n_known + self.rng.choice(n_imagined, size=n_from_imagined, replace=False),
            ]
        ).astype(np.int64)
        candidate_ids = np.concatenate([self._known_ids, self._imagined_ids])[candidates]
        positive = self._score(states, candidate_ids[None, :, :], candidates)  # (batch, n_candidates)
        choice, is_positive = self._assign(positive)
        self.last_stats = RelabelStats(len(candidates), n_from_imagined, float(is_positive.mean()))
        return candidate_ids[choice], np.where(is_positive, 0.0, -1.0).astype(np.float32)

    def _score(self, states: np.ndarray, goal_ids: np.ndarray, candidates: np.ndarray | None = None) -> np.ndarray:
        """Whether each goal holds in each state: goal_ids (batch or 1, n_goals, L) -> (batch, n_goals) bool."""
        batch, n_goals = len(states), goal_ids.shape[1]
        if self.reward_source == "oracle":
            assert self.env is not None, "reward_source='oracle' needs the env: pass it to the buffer"
            pair_goals = np.broadcast_to(goal_ids, (batch, n_goals, goal_ids.shape[2])).reshape(batch * n_goals, -1)
            pair_states = np.repeat(states, n_goals, axis=0)
            rewards = self.env.env_method("compute_reward", pair_states, pair_goals, None, indices=[0])[0]
            return (np.asarray(rewards) == 0).reshape(batch, n_goals)
        if self._reward_network is None:
            raise RuntimeError(
                "no reward network attached to ImagineReplayBuffer: train with LearnedRewardCallback (which attaches the "
                "policy's), or use reward_source='oracle'"
            )
        with th.no_grad():
            state_tensor = th.as_tensor(states, device=self.device)
            if candidates is not None and self._embeddings is not None:
                probabilities = self._reward_network.pairwise(state_tensor, self._embeddings[th.as_tensor(candidates)])
            else:
                # Each state with its own goal: (batch, 1, L) -> (batch,)
                ids = th.as_tensor(goal_ids.reshape(batch, -1), device=self.device)
                probabilities = self._reward_network(state_tensor, ids).reshape(batch, 1)
        return (probabilities > 0.5).cpu().numpy()

    def _assign(self, positive: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For each transition a candidate index, positive for up to ``positive_fraction`` of the batch."""
        batch = len(positive)
        has_positive = np.any(positive, axis=1)
        has_negative = np.any(~positive, axis=1)
        # The transitions to relabel positively: a random subset of those that can be.
        order = self.rng.permutation(batch)
        eligible = order[np.asarray(has_positive)[order]]
        wants_positive = np.zeros(batch, dtype=bool)
        wants_positive[eligible[: round(self.positive_fraction * batch)]] = True
        wants_positive |= ~has_negative  # nothing negative to give: all candidates hold
        # A uniform random candidate of the wanted sign: argmax of random keys masked by the sign.
        keys = self.rng.random(positive.shape)
        wanted = np.where(wants_positive[:, None], positive, ~positive)
        choice = np.argmax(np.where(wanted, keys, -1.0), axis=1)
        return choice, wants_positive
