"""When the learned reward R is fitted, and on what: the reward memory and its fits on IMAGINE's schedule.

The paper, Algorithm 1 and Supp. Section 11.2: every final state the social partner describes joins the reward memory;
R and its language encoder are fitted on it every ``reward_update_freq`` episodes, the first after
``first_reward_update``. :class:`~sb3_imagine.callbacks.LearnedRewardCallback` keeps one and logs its fits.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.logger import Logger

from sb3_imagine.reward.memory import RewardMemory
from sb3_imagine.reward.network import RewardNetwork
from sb3_imagine.reward.trainer import RewardFitConfig, RewardMetrics, RewardTrainer


class RewardSchedule:
    """The reward memory, and the fits of R on it every ``reward_update_freq`` episodes.

    Its settings have no defaults here: :class:`~sb3_imagine.callbacks.LearnedRewardCallback`'s are the agent's. The
    trainer is built by :meth:`attach`, once the reward network and the vocabulary are known; a checkpoint's state
    (:meth:`load_state_dict`) is applied then.

    :param reward_update_freq: episodes between two fits
    :param first_reward_update: episodes before the first fit
    :param memory_capacity: final states kept in the reward memory
    :param reward_fit: the settings of every fit
    """

    def __init__(
        self, reward_update_freq: int, first_reward_update: int, memory_capacity: int, reward_fit: RewardFitConfig
    ) -> None:
        for name, value in (
            ("reward_update_freq", reward_update_freq),
            ("first_reward_update", first_reward_update),
            ("memory_capacity", memory_capacity),
        ):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1 (a number of episodes or states), got {value!r}")
        self.reward_update_freq = reward_update_freq
        self.first_reward_update = first_reward_update
        self.reward_fit = reward_fit
        self.memory = RewardMemory(memory_capacity)
        self.trainer: RewardTrainer | None = None
        self.next_update = first_reward_update
        self.last_metrics: RewardMetrics | None = None
        self._resumed_state: dict[str, Any] | None = None  # a checkpoint's state, applied by attach

    def attach(
        self, network: RewardNetwork, encode: Callable[[Sequence[str]], np.ndarray], seed: int, n_episodes: int
    ) -> None:
        """Build the trainer of ``network`` (goal sentences to word ids by ``encode``) and schedule the next fit after
        ``n_episodes``; or, after :meth:`load_state_dict`, take back the checkpoint's schedule and trainer state."""
        self.trainer = RewardTrainer(network, self.memory, encode, self.reward_fit, seed)
        self.next_update = self._first_update_after(n_episodes)
        if self._resumed_state is not None:
            self.next_update = int(self._resumed_state["next_reward_update"])
            self.last_metrics = self._resumed_state["last_reward_metrics"]
            self.trainer.load_state_dict(self._resumed_state["trainer"])
            self._resumed_state = None

    def hear(self, final_state: np.ndarray, positives: list[str], negatives: list[str] | None) -> None:
        """One described final state: positive for ``positives``; negative for ``negatives``, or, with an exhaustive
        partner (None), for every other known goal (:meth:`RewardMemory.add`)."""
        self.memory.add(final_state, positives, negatives)

    def due(self, n_episodes: int) -> bool:
        """Whether a fit is due after ``n_episodes`` episodes."""
        return n_episodes >= self.next_update

    def fit(self, n_episodes: int, logger: Logger) -> RewardMetrics:
        """Fit R now, after ``n_episodes`` episodes, log its metrics (``imagine/reward_*``) and schedule the next fit."""
        assert self.trainer is not None, "attach the reward network first"
        metrics = self.last_metrics = self.trainer.fit()
        for name in ("f1", "precision", "recall", "n_epochs", "n_goals", "n_states", "seconds"):
            logger.record(f"imagine/reward_{name}", getattr(metrics, name))
        self.next_update = self._first_update_after(n_episodes)
        return metrics

    def _first_update_after(self, n_episodes: int) -> int:
        if n_episodes < self.first_reward_update:
            return self.first_reward_update
        n_done = (n_episodes - self.first_reward_update) // self.reward_update_freq + 1
        return self.first_reward_update + n_done * self.reward_update_freq

    def state_dict(self) -> dict[str, Any]:
        """The schedule, the last fit's metrics, the memory and the trainer's optimiser and generator (not the network's
        weights: the policy owns them)."""
        assert self.trainer is not None, "attach the reward network first"
        trainer_state = self.trainer.state_dict()
        del trainer_state["network"]
        return {
            "next_reward_update": self.next_update,
            "last_reward_metrics": self.last_metrics,
            "memory": self.memory,
            "trainer": trainer_state,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Take back a :meth:`state_dict`: the memory now, the rest at :meth:`attach`."""
        memory = state["memory"]
        if memory.capacity != self.memory.capacity:
            raise ValueError(
                f"the checkpoint's reward memory holds {memory.capacity} states but this callback was built with "
                f"memory_capacity={self.memory.capacity}: build it with the run's settings"
            )
        self.memory = memory
        self._resumed_state = state


__all__ = ["RewardSchedule"]
