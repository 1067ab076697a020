"""The former home of the reward fit, now :mod:`sb3_imagine.reward.trainer`; kept so that files pickled with this
module's path (checkpoints' ``state.pkl``) and code importing from it still work."""

from sb3_imagine.reward.trainer import RewardFitConfig, RewardMetrics, RewardTrainer

__all__ = ["RewardFitConfig", "RewardMetrics", "RewardTrainer"]
