"""The former home of the reward memory, now :mod:`sb3_imagine.reward.memory`; kept so that files pickled with this
module's path (checkpoints' ``state.pkl``) and code importing from it still work."""

from sb3_imagine.reward.memory import RewardMemory

__all__ = ["RewardMemory"]
