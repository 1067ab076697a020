"""IMAGINE on Stable-Baselines3: language goals, goal imagination and a learned reward function.

``import sb3_imagine`` registers ``"ImaginePolicy"`` for DDPG (and TD3) without touching TD3's aliases::

    from stable_baselines3 import DDPG
    import sb3_imagine

    model = DDPG("ImaginePolicy", env, replay_buffer_class=sb3_imagine.ImagineReplayBuffer)
"""

from importlib.metadata import PackageNotFoundError, version

from stable_baselines3 import DDPG

from sb3_imagine.buffers import ImagineReplayBuffer
from sb3_imagine.callbacks import LearnedRewardCallback
from sb3_imagine.ddpg import ImagineDDPG
from sb3_imagine.imagination import IMAGINATION_METHODS, GoalImagination, construction_grammar_heuristic, imagine_goals
from sb3_imagine.language import Vocabulary
from sb3_imagine.policies import ImaginePolicy

try:
    __version__ = version("sb3-imagine")  # one source: pyproject.toml
except PackageNotFoundError:  # a source tree on sys.path that was never installed
    __version__ = "unknown"


def _register(algorithm: type[DDPG]) -> None:
    # Copy-on-write: DDPG shares TD3's alias dict, so assigning into it in place would change TD3 too.
    if algorithm.policy_aliases.get("ImaginePolicy") is not ImaginePolicy:
        algorithm.policy_aliases = {**algorithm.policy_aliases, "ImaginePolicy": ImaginePolicy}


for _algorithm in (DDPG, ImagineDDPG):
    _register(_algorithm)

__all__ = [
    "IMAGINATION_METHODS",
    "GoalImagination",
    "ImagineDDPG",
    "ImaginePolicy",
    "ImagineReplayBuffer",
    "LearnedRewardCallback",
    "Vocabulary",
    "construction_grammar_heuristic",
    "imagine_goals",
]
