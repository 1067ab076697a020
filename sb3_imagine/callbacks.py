"""The IMAGINE loop around SB3's training: descriptions in, goals and a learned reward out.

Karch, Lair, Colas et al. (2020), Algorithm 1 and Supp. Section 11.2; the path of an episode in docs/architecture.md.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv

from sb3_imagine.buffers import ImagineReplayBuffer
from sb3_imagine.goal_choice import GoalChooser
from sb3_imagine.goals import GoalRepertoire, read_feedback
from sb3_imagine.imagination import ImaginationSchedule
from sb3_imagine.language import Vocabulary
from sb3_imagine.policies import ImaginePolicy
from sb3_imagine.reward.memory import MEMORY_CAPACITY, RewardMemory
from sb3_imagine.reward.schedule import RewardSchedule
from sb3_imagine.reward.trainer import RewardFitConfig, RewardMetrics, RewardTrainer


class LearnedRewardCallback(BaseCallback):
    """IMAGINE's goal repertoire, learned reward function and imagination, as an SB3 callback.

    Karch, Lair, Colas et al. (2020), Algorithm 1. At the end of every episode it reads the social partner's
    descriptions of the final state (:func:`sb3_imagine.goals.read_feedback`; never the env's reward, ``is_success`` or
    ``oracle_descriptions``). Its jobs, each with its owner:

    - the repertoire (:class:`GoalRepertoire`): the described sentences join G_known; after ``imagination_onset``
      episodes, and whenever G_known grows, imagination recomputes G_imagined
      (:class:`~sb3_imagine.imagination.ImaginationSchedule`); both go to the replay buffer's
      candidate goals, and to ``model.imagine_state``, which ``save``/``load`` keep;
    - the reward (:class:`~sb3_imagine.reward.schedule.RewardSchedule`): the final state joins the reward memory,
      labelled positive for the described goals and, with an exhaustive partner, negative for every other known goal;
      every ``reward_update_freq`` episodes (first after ``first_reward_update``) Le and R are fitted on it;
    - the goals of the episodes (:class:`~sb3_imagine.goal_choice.GoalChooser`): every env's goal pool, through
      ``env_method`` (so auto-reset episodes of ``SubprocVecEnv`` workers target them too), and what the agent acts on.

    Metrics go to the SB3 logger under ``imagine/``.

    :param imagination: ``"cgh"``, ``"low_coverage"``, ``"low_precision"``, ``"oracle"``, ``"random"``,
        or None / ``"none"`` for no imagination
    :param imagination_onset: episodes (all envs together) before imagination starts (paper: 6,000
        early, 48,000 half-way)
    :param reward_update_freq: episodes between two reward updates
    :param first_reward_update: episodes before the first reward update
    :param memory_capacity: final states kept in the reward memory
    :param reward_fit: the settings of every reward fit (None: :class:`RewardFitConfig`'s defaults, the agent's
        recipe); ``RewardFitConfig.of("release")`` is the 2020 release's fit
    :param goal_chooser: how each episode's goal is chosen (None: :class:`~sb3_imagine.goal_choice.GoalChooser`, the
        paper's goal generator)
    :param test_goals: G_test for the ``oracle`` and ``low_precision`` variants (default: the env's
        ``test_goals`` attribute); the other methods never look at it
    :param train_goals: G_train for the ``oracle`` variant (default: the env's ``train_goals``)
    :param allowed_goals: if given, only these sentences can become known goals (e.g. the 9 ``go`` goals
        for a sanity check); the reward memory still hears every description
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
        goal_chooser: GoalChooser | None = None,
        test_goals: list[str] | None = None,
        train_goals: list[str] | None = None,
        allowed_goals: list[str] | None = None,
        seed: int | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        self.repertoire = GoalRepertoire(allowed_goals)
        self.imagination = ImaginationSchedule(imagination, imagination_onset, test_goals, train_goals)
        fit = RewardFitConfig() if reward_fit is None else reward_fit
        self.reward_schedule = RewardSchedule(reward_update_freq, first_reward_update, memory_capacity, fit)
        self.goal_chooser = GoalChooser() if goal_chooser is None else goal_chooser
        self.seed = seed
        self.target_shares: dict[str, float] = {}  # each goal family's share of the envs' draws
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
    def memory(self) -> RewardMemory:
        """The reward memory (the reward schedule's)."""
        return self.reward_schedule.memory

    @property
    def trainer(self) -> RewardTrainer | None:
        """R's trainer, once training has started (the reward schedule's)."""
        return self.reward_schedule.trainer

    @property
    def last_reward_metrics(self) -> RewardMetrics | None:
        """What the last reward fit reported (the reward schedule's)."""
        return self.reward_schedule.last_metrics

    # ------------------------------------------------------------------------------------------------
    # Set-up
    # ------------------------------------------------------------------------------------------------
    def _init_callback(self) -> None:
        policy, buffer = _policy_and_buffer(self.model)
        env = self.training_env
        self.vocabulary = _vocabulary(env, policy, self.repertoire.allowed_goals)
        seed = self.seed if self.seed is not None else (self.model.seed or 0)
        self.imagination.start(seed, lambda name: env.get_attr(name, indices=[0])[0])
        saved = getattr(self.model, GoalRepertoire.ATTRIBUTE, None)
        if saved:
            self.repertoire.load_dict(saved)
        self.reward_schedule.attach(policy.reward_network, self.vocabulary.encode_batch, seed, self.n_episodes)
        buffer.attach_reward_network(policy.reward_network)
        set_subgoals = getattr(self.model, "set_subgoals", None)  # ImagineDDPG's; a plain DDPG acts on its goals
        self.goal_chooser.start(buffer, policy, self.vocabulary, set_subgoals or (lambda subgoals: None))
        if hasattr(self.model, "goal_chooser"):
            self.model.goal_chooser = self.goal_chooser  # what ImagineDDPG acts on
        if self._resumed_state is not None:
            self.repertoire.load_dict(self._resumed_state)
            if "goal_chooser" in self._resumed_state:  # absent from checkpoints written before the chooser kept a state
                self.goal_chooser.load_state_dict(self._resumed_state["goal_chooser"])
            self._resumed_state = None
        elif self.imagination.imagining(self.n_episodes):
            self.repertoire.imagined_goals = self.imagination.imagine(self.known_goals)
        self._publish_goals()

    # ------------------------------------------------------------------------------------------------
    # Checkpoints (sb3_imagine.checkpoint)
    # ------------------------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """What resuming the run exactly needs beyond the model: the goals, the episode count, the reward schedule and
        memory, the reward fit's optimiser and generator, the imagination's random state and the goal chooser's.

        The reward network's weights are not in it: the policy owns them (``model.save``). Live objects: pickle the
        result at once, as :func:`sb3_imagine.checkpoint.save_checkpoint` does.
        """
        return {
            **self.repertoire.to_dict(),
            **self.reward_schedule.state_dict(),
            **self.imagination.state_dict(),
            "goal_chooser": self.goal_chooser.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Take back a :meth:`state_dict`; most of it is applied when training starts (the trainer is built then)."""
        self.imagination.load_state_dict(state)
        self.reward_schedule.load_state_dict(state)
        self._resumed_state = state

    # ------------------------------------------------------------------------------------------------
    # The loop
    # ------------------------------------------------------------------------------------------------
    def _on_step(self) -> bool:
        dones, infos = self.locals["dones"], self.locals["infos"]
        goals_changed, imagining = False, self.imagination.imagining(self.n_episodes)
        for index in np.flatnonzero(dones):
            goals_changed |= self._end_of_episode(infos[index])
        if self.imagination.imagining(self.n_episodes) and (goals_changed or not imagining):
            self.repertoire.imagined_goals = self.imagination.imagine(self.known_goals)
            goals_changed = True
        if goals_changed:
            self._publish_goals()
        else:
            # Exact at every step, so that a model saved mid-rollout (SB3's CheckpointCallback) records its episodes.
            getattr(self.model, GoalRepertoire.ATTRIBUTE)["n_episodes"] = self.n_episodes
        if self.reward_schedule.due(self.n_episodes):
            self._update_reward()
            self.goal_chooser.reward_fitted()
        if np.any(dones):
            self.goal_chooser.episodes_ended(self.locals["new_obs"], dones, infos)
        return True

    def _end_of_episode(self, info: dict[str, Any]) -> bool:
        """Take in one episode's feedback; True if G_known grew."""
        self.repertoire.n_episodes += 1
        feedback = read_feedback(info)
        if not feedback.present:
            return False
        # Every sentence heard becomes a known goal, the negatives too; the memory hears all of them.
        new_goals = self.repertoire.hear(feedback.positives + (feedback.negatives or []))
        self.reward_schedule.hear(info["terminal_observation"]["observation"], feedback.positives, feedback.negatives)
        return bool(new_goals)

    def _update_reward(self) -> None:
        metrics = self.reward_schedule.fit(self.n_episodes, self.logger)
        if self.verbose >= 1:
            print(
                f"reward update at {self.n_episodes} episodes: held-out F1 {metrics.f1:.3f} "
                f"(precision {metrics.precision:.3f}, recall {metrics.recall:.3f}), {metrics.n_epochs} epochs, "
                f"{metrics.n_goals} goals, {metrics.seconds:.1f} s"
            )

    def _publish_goals(self) -> None:
        """Push the goal chooser's pool to every env and G_known and G_imagined to the replay buffer; keep them on the
        model."""
        goals, weights = self.goal_chooser.pool(self.repertoire)
        self.training_env.env_method("set_goal_pool", goals, weights)
        self.target_shares = GoalChooser.family_shares(goals, weights)
        buffer = getattr(self.model, "replay_buffer", None)
        if isinstance(buffer, ImagineReplayBuffer):
            buffer.set_goals(self._encode(self.known_goals), self._encode(self.imagined_goals))
        setattr(self.model, GoalRepertoire.ATTRIBUTE, self.repertoire.to_dict())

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
        for family, share in self.target_shares.items():
            self.logger.record(f"imagine/target_share_{family}", share)
        for name, value in self.goal_chooser.logged().items():
            self.logger.record(name, value)


def _policy_and_buffer(model: BaseAlgorithm) -> tuple[ImaginePolicy, ImagineReplayBuffer]:
    """The model's policy and replay buffer, refused unless they are IMAGINE's."""
    policy = model.policy
    if not isinstance(policy, ImaginePolicy):
        raise ValueError(f"LearnedRewardCallback needs a model with ImaginePolicy, got {type(policy).__name__}")
    buffer = getattr(model, "replay_buffer", None)
    if not isinstance(buffer, ImagineReplayBuffer):
        raise ValueError(
            "LearnedRewardCallback needs the model's replay buffer to be ImagineReplayBuffer, got "
            f"{type(buffer).__name__}: any other buffer would train the policy on the env's reward; pass "
            "replay_buffer_class=ImagineReplayBuffer (ImagineDDPG does)"
        )
    return policy, buffer


def _vocabulary(env: VecEnv, policy: ImaginePolicy, allowed_goals: frozenset[str] | None) -> Vocabulary:
    """The env's vocabulary, refused unless the policy was built for it and it has every word of ``allowed_goals``."""
    vocabulary = Vocabulary(env.get_attr("vocabulary", indices=[0])[0])
    if vocabulary.size != policy.reward_network.encoder.vocab_size:
        raise ValueError(
            f"the env's vocabulary has {vocabulary.size} words but the policy was built for "
            f"{policy.reward_network.encoder.vocab_size}"
        )
    for goal in sorted(allowed_goals or ()):
        vocabulary.encode(goal)  # an unknown word raises, naming it and the known words
    return vocabulary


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
