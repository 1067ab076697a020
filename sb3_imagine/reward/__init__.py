"""The learned reward function R of IMAGINE and everything it is made and trained with.

Colas, Karch, Lair et al. (2020), Section 3.2 and Supp. Sections 11.1-11.2:

- :mod:`~sb3_imagine.reward.network`: ``RewardNetwork`` (MA-R), R over pairs and over states x goals;
- :mod:`~sb3_imagine.reward.neural_or`: the frozen pre-trained OR that combines R's per-object scores;
- :mod:`~sb3_imagine.reward.memory`: ``RewardMemory``, final states labelled by the social partner's words;
- :mod:`~sb3_imagine.reward.trainer`: ``RewardTrainer``, the fit with held-out macro-F1 early stopping, and
  ``RewardFitConfig``, its settings and their defaults;
- :mod:`~sb3_imagine.reward.schedule`: ``RewardSchedule``, the memory and when R is fitted on it.
"""

from sb3_imagine.reward.memory import RewardMemory
from sb3_imagine.reward.network import RewardNetwork, binary_reward
from sb3_imagine.reward.neural_or import NeuralOR, pretrained_neural_or
from sb3_imagine.reward.schedule import RewardSchedule
from sb3_imagine.reward.trainer import RewardFitConfig, RewardMetrics, RewardTrainer

__all__ = [
    "NeuralOR",
    "RewardFitConfig",
    "RewardMemory",
    "RewardMetrics",
    "RewardNetwork",
    "RewardSchedule",
    "RewardTrainer",
    "binary_reward",
    "pretrained_neural_or",
]
