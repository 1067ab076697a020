"""The IMAGINE loop around SB3's training: descriptions in, goals and a learned reward out.

Karch, Lair, Colas et al. (2020), Algorithm 1 and Supp. Section 11.2; the path of an episode in docs/architecture.md.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_imagine.buffers import ImagineReplayBuffer
from sb3_imagine.goals import FAMILIES, GoalRepertoire, family_of, read_feedback
from sb3_imagine.imagination import IMAGINATION_METHODS, GoalImagination
from sb3_imagine.language import Vocabulary
from sb3_imagine.policies import ImaginePolicy
from sb3_imagine.reward.memory import MEMORY_CAPACITY, RewardMemory
from sb3_imagine.reward.trainer import RewardFitConfig, RewardMetrics, RewardTrainer


class LearnedRewardCallback(BaseCallback):
    """IMAGINE's goal repertoire, learned reward function and imagination, as an SB3 callback.

    Karch, Lair, Colas et al. (2020), Algorithm 1. At the end of every episode it reads the social
    partner's descriptions of the final state (``info["descriptions"]``, and
    ``info["negative_descriptions"]`` in the ``one_pos_one_neg`` mode; never the env's reward,
    ``is_success`` or ``oracle_descriptions``):

    - the described sentences join the known goals G_known;
    - the final state joins the reward memory, labelled positive for the described goals and,
      with an exhaustive partner, negative for every other known goal;
    - after ``imagination_onset`` episodes, and whenever G_known grows, imagination recomputes
      G_imagined;
    - every ``reward_update_freq`` episodes (first after ``first_reward_update``) the language
      encoder and reward network are trained on the memory;
    - every env's goal pool is set to G_known and G_imagined (half of the draws each once some goal
      is imagined; the empty goal while nothing is known), through ``env_method``, so auto-reset
      episodes of ``SubprocVecEnv`` workers target them too;
    - an :class:`ImagineReplayBuffer` gets the candidate goals and the reward network.

    Metrics go to the SB3 logger under ``imagine/``. The repertoire (known and imagined goals,
    episode count: :class:`GoalRepertoire`) is kept on the model as ``model.imagine_state`` and survives
    ``save``/``load``; the reward memory (up to ``memory_capacity`` states) does not. The partner's words are read by
    :func:`sb3_imagine.goals.read_feedback`, as the replay buffer reads them.

    :param imagination: ``"cgh"``, ``"low_coverage"``, ``"low_precision"``, ``"oracle"``, ``"random"``,
        or None / ``"none"`` for no imagination
    :param imagination_onset: episodes (all envs together) before imagination starts (paper: 6,000
        early, 48,000 half-way)
    :param reward_update_freq: episodes between two reward updates
    :param first_reward_update: episodes before the first reward update
    :param memory_capacity: final states kept in the reward memory
    :param reward_fit: the settings of every reward fit (None: :class:`RewardFitConfig`'s defaults, the agent's
        recipe); ``RewardFitConfig.of("release")`` is the 2020 release's fit
    :param test_goals: G_test for the ``oracle`` and ``low_precision`` variants (default: the env's
        ``test_goals`` attribute); the other methods never look at it
    :param train_goals: G_train for the ``oracle`` variant (default: the env's ``train_goals``)
    :param allowed_goals: if given, only these sentences can become known goals (e.g. the 9 ``go`` goals
        for a sanity check); the reward memory still hears every description
    :param target_goals: if given, only these sentences are drawn as the episodes' goals (every heard sentence is
        still a known goal, a candidate for hindsight and a stepping stone)
    :param seed: seed of the imagination variants and of the reward training (default: the model's)
    :param verbose: 1 to print each reward update
    """

    def __init__(
        self,
        imagination: str | None = "cgh",
        imagination_onset: int = 6_000,
        reward_update_freq: int = 1_200,
        first_reward_update: int = 600,
        memory_capacity: int = MEMORY_CAPACITY,
        reward_fit: RewardFitConfig | None = None,
        test_goals: list[str] | None = None,
        train_goals: list[str] | None = None,
        allowed_goals: list[str] | None = None,
        target_goals: list[str] | None = None,
        seed: int | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if imagination == "none":
            imagination = None
        if imagination is not None and imagination not in IMAGINATION_METHODS:
            raise ValueError(f"unknown imagination {imagination!r}; choose one of {IMAGINATION_METHODS} or None")
        for name, value, smallest in (
            ("imagination_onset", imagination_onset, 0),
            ("reward_update_freq", reward_update_freq, 1),
            ("first_reward_update", first_reward_update, 1),
            ("memory_capacity", memory_capacity, 1),
        ):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < smallest:
                raise ValueError(f"{name} must be an integer >= {smallest} (a number of episodes or states), got {value!r}")
        self.repertoire = GoalRepertoire(allowed_goals, target_goals)
        self.imagination = imagination
        self.imagination_onset = imagination_onset
        self.reward_update_freq = reward_update_freq
        self.first_reward_update = first_reward_update
        self.memory_capacity = memory_capacity
        self.reward_fit = RewardFitConfig() if reward_fit is None else reward_fit
        self.test_goals = test_goals
        self.train_goals = train_goals
        self.seed = seed
        self.last_reward_metrics: RewardMetrics | None = None
        self.memory = RewardMemory(memory_capacity)
        self._resumed_state: dict[str, Any] | None = None  # a checkpoint's state, applied when training starts

    @property
    def known_goals(self) -> list[str]:
        """G_known, in the order first heard (the repertoire's)."""
        return self.repertoire.known_goals

    @property
    def imagined_goals(self) -> list[str]:
        """G_imagined (the repertoire's)."""
        return self.repertoire.imagined_goals

    @property
    def n_episodes(self) -> int:
        """Episodes ended so far, all envs together (the repertoire's)."""
        return self.repertoire.n_episodes

    @property
    def allowed_goals(self) -> frozenset[str] | None:
        """The sentences that may become known goals, None for all (the repertoire's)."""
        return self.repertoire.allowed_goals

    # ------------------------------------------------------------------------------------------------
    # Set-up
    # ------------------------------------------------------------------------------------------------
    def _init_callback(self) -> None:
        policy = self.model.policy
        if not isinstance(policy, ImaginePolicy):
            raise ValueError(f"LearnedRewardCallback needs a model with ImaginePolicy, got {type(policy).__name__}")
        buffer = getattr(self.model, "replay_buffer", None)
        if not isinstance(buffer, ImagineReplayBuffer):
            raise ValueError(
                "LearnedRewardCallback needs the model's replay buffer to be ImagineReplayBuffer, got "
                f"{type(buffer).__name__}: any other buffer would train the policy on the env's reward; pass "
                "replay_buffer_class=ImagineReplayBuffer (ImagineDDPG does)"
            )
        env = self.training_env
        self.vocabulary = Vocabulary(env.get_attr("vocabulary", indices=[0])[0])
        if self.vocabulary.size != policy.reward_network.encoder.vocab_size:
            raise ValueError(
                f"the env's vocabulary has {self.vocabulary.size} words but the policy was built for "
                f"{policy.reward_network.encoder.vocab_size}"
            )
        if self.allowed_goals is not None:
            for goal in sorted(self.allowed_goals):
                self.vocabulary.encode(goal)  # an unknown word raises, naming it and the known words
        seed = self.seed if self.seed is not None else (self.model.seed or 0)
        self.trainer = RewardTrainer(policy.reward_network, self.memory, self.vocabulary.encode_batch, self.reward_fit, seed)
        self.imaginer: GoalImagination | None = None
        if self.imagination is not None:
            needs_split = self.imagination in ("oracle", "low_precision")
            test_goals = self.test_goals or (env.get_attr("test_goals", indices=[0])[0] if needs_split else None)
            train_goals = self.train_goals or (env.get_attr("train_goals", indices=[0])[0] if needs_split else None)
            self.imaginer = GoalImagination(self.imagination, test_goals=test_goals, seed=seed, train_goals=train_goals)
        saved = getattr(self.model, GoalRepertoire.ATTRIBUTE, None)
        if saved:
            self.repertoire.load_dict(saved)
        self._next_reward_update = self._first_update_after(self.n_episodes)
        buffer.attach_reward_network(policy.reward_network)
        if self._resumed_state is not None:
            self._resume(self._resumed_state)
            self._resumed_state = None
        elif self.imaginer is not None and self.n_episodes >= self.imagination_onset:
            self.repertoire.imagined_goals = self.imaginer.update(self.known_goals)
        self._publish_goals()

    # ------------------------------------------------------------------------------------------------
    # Checkpoints (sb3_imagine.checkpoint)
    # ------------------------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """What resuming the run exactly needs beyond the model: the goals, the episode count and the reward schedule,
        the reward memory, the reward fit's optimiser and generator, and the imagination's random state.

        The reward network's weights are not in it: the policy owns them (``model.save``). Live objects: pickle the
        result at once, as :func:`sb3_imagine.checkpoint.save_checkpoint` does.
        """
        trainer_state = self.trainer.state_dict()
        del trainer_state["network"]
        return {
            **self.repertoire.to_dict(),
            "next_reward_update": self._next_reward_update,
            "last_reward_metrics": self.last_reward_metrics,
            "memory": self.memory,
            "trainer": trainer_state,
            "imaginer": self.imaginer,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Take back a :meth:`state_dict`; the trainer's part is applied when training starts (it is built then)."""
        memory = state["memory"]
        if memory.capacity != self.memory_capacity:
            raise ValueError(
                f"the checkpoint's reward memory holds {memory.capacity} states but this callback was built with "
                f"memory_capacity={self.memory_capacity}: build it with the run's settings"
            )
        saved_method = None if state["imaginer"] is None else state["imaginer"].method
        if saved_method != self.imagination:
            raise ValueError(
                f"the checkpoint was made with imagination={saved_method!r} but this callback has {self.imagination!r}: "
                "build it with the run's settings"
            )
        self.memory = memory
        self._resumed_state = state

    def _resume(self, state: dict[str, Any]) -> None:
        self.repertoire.load_dict(state)
        self._next_reward_update = int(state["next_reward_update"])
        self.last_reward_metrics = state["last_reward_metrics"]
        self.trainer.load_state_dict(state["trainer"])
        self.imaginer = state["imaginer"]

    def _first_update_after(self, n_episodes: int) -> int:
        if n_episodes < self.first_reward_update:
            return self.first_reward_update
        n_done = (n_episodes - self.first_reward_update) // self.reward_update_freq + 1
        return self.first_reward_update + n_done * self.reward_update_freq

    # ------------------------------------------------------------------------------------------------
    # The loop
    # ------------------------------------------------------------------------------------------------
    def _on_step(self) -> bool:
        dones, infos = self.locals["dones"], self.locals["infos"]
        goals_changed = False
        imagining = self.imaginer is not None and self.n_episodes >= self.imagination_onset
        for index in np.flatnonzero(dones):
            goals_changed |= self._end_of_episode(infos[index])
        if self.imaginer is not None and self.n_episodes >= self.imagination_onset and (goals_changed or not imagining):
            self.repertoire.imagined_goals = self.imaginer.update(self.known_goals)
            goals_changed = True
        if goals_changed:
            self._publish_goals()
        else:
            # Exact at every step, so that a model saved mid-rollout (SB3's CheckpointCallback) records its episodes.
            getattr(self.model, GoalRepertoire.ATTRIBUTE)["n_episodes"] = self.n_episodes
        if self.n_episodes >= self._next_reward_update:
            self._update_reward()
            self._next_reward_update = self._first_update_after(self.n_episodes)
            if getattr(self.model, "stepping_stones", None) is not None:
                self.model.propose_stones()  # type: ignore[attr-defined]
        return True

    def _end_of_episode(self, info: dict[str, Any]) -> bool:
        """Take in one episode's feedback; True if G_known grew."""
        self.repertoire.n_episodes += 1
        feedback = read_feedback(info)
        if not feedback.present:
            return False
        # Every sentence heard becomes a known goal, the negatives too; the memory hears all of them.
        final_state = info["terminal_observation"]["observation"]
        new_goals = self.repertoire.hear(feedback.positives + (feedback.negatives or []))
        self.memory.add(final_state, feedback.positives, feedback.negatives)
        return bool(new_goals)

    def _update_reward(self) -> None:
        metrics = self.trainer.fit()
        self.last_reward_metrics = metrics
        for name in ("f1", "precision", "recall", "n_epochs", "n_goals", "n_states", "seconds"):
            self.logger.record(f"imagine/reward_{name}", getattr(metrics, name))
        if self.verbose >= 1:
            print(
                f"reward update at {self.n_episodes} episodes: held-out F1 {metrics.f1:.3f} "
                f"(precision {metrics.precision:.3f}, recall {metrics.recall:.3f}), {metrics.n_epochs} epochs, "
                f"{metrics.n_goals} goals, {metrics.seconds:.1f} s"
            )

    def _publish_goals(self) -> None:
        """Push G_known and G_imagined to every env's goal pool and to the replay buffer; keep them on the model."""
        self._publish_pool()
        buffer = getattr(self.model, "replay_buffer", None)
        if isinstance(buffer, ImagineReplayBuffer):
            buffer.set_goals(self._encode(self.known_goals), self._encode(self.imagined_goals))
        setattr(self.model, GoalRepertoire.ATTRIBUTE, self.repertoire.to_dict())

    def _publish_pool(self) -> None:
        """Every env's goal pool: the goals and their draw weights; the share of the draws each family gets, logged."""
        goals, weights = self.repertoire.goal_pool()
        self.training_env.env_method("set_goal_pool", goals, weights)
        shares = dict.fromkeys(FAMILIES, 0.0)
        for goal, weight in zip(goals, weights or [1.0 / max(len(goals), 1)] * len(goals), strict=True):
            if family_of(goal) in shares:
                shares[family_of(goal)] += weight
        self._target_shares = shares

    def _encode(self, goals: list[str]) -> np.ndarray:
        return self.vocabulary.encode_batch(goals) if goals else np.zeros((0, self.vocabulary.max_length), dtype=np.int64)

    def _on_rollout_end(self) -> None:
        self.logger.record("imagine/n_episodes", self.n_episodes)
        self.logger.record("imagine/n_known", len(self.known_goals))
        self.logger.record("imagine/n_imagined", len(self.imagined_goals))
        self.logger.record("imagine/memory_size", len(self.memory))
        buffer = getattr(self.model, "replay_buffer", None)
        if isinstance(buffer, ImagineReplayBuffer):
            self.logger.record("imagine/positive_ratio", buffer.last_stats.positive_ratio)
            self.logger.record("imagine/n_candidate_goals", buffer.last_stats.n_candidates)
        if self.last_reward_metrics is not None:
            self.logger.record("imagine/reward_f1", self.last_reward_metrics.f1)
        for family, share in self._target_shares.items():
            self.logger.record(f"imagine/target_share_{family}", share)
        stones = getattr(self.model, "stepping_stones", None)
        if stones is not None:
            table = stones.table()
            self.logger.record("stones/n_goals_through_a_stone", len(table))
            self.logger.record("stones/n_distinct_stones", len({stone for stone, _, _ in table.values()}))
            if table:
                self.logger.record("stones/estimated_success", float(np.mean([s for _, s, _ in table.values()])))
                self.logger.record("stones/estimated_success_without", float(np.mean([s for _, _, s in table.values()])))


class FeedbackScheduleCallback(BaseCallback):
    """The social partner speaks only during the first ``n_episodes`` episodes (the paper, Supp. Section 10).

    Calls ``set_sp_presence(0.0)`` on every env once ``n_episodes`` episodes (all envs together) have ended.

    :param n_episodes: episodes with feedback
    """

    def __init__(self, n_episodes: int, verbose: int = 0) -> None:
        super().__init__(verbose)
        if n_episodes < 0:
            raise ValueError(f"n_episodes must be non-negative, got {n_episodes}")
        self.n_feedback_episodes = n_episodes
        self.n_episodes = 0
        self.silenced = False

    def _init_callback(self) -> None:
        if self.n_feedback_episodes == 0:
            self._silence()

    def _on_step(self) -> bool:
        self.n_episodes += int(np.sum(self.locals["dones"]))
        if not self.silenced and self.n_episodes >= self.n_feedback_episodes:
            self._silence()
        return True

    def _silence(self) -> None:
        self.training_env.env_method("set_sp_presence", 0.0)
        self.silenced = True

    def state_dict(self) -> dict[str, Any]:
        """The episode count and whether the partner was silenced (the envs' presence travels in their snapshots)."""
        return {"n_episodes": self.n_episodes, "silenced": self.silenced}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.n_episodes, self.silenced = int(state["n_episodes"]), bool(state["silenced"])
