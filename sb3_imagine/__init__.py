"""IMAGINE on Stable-Baselines3: language goals, goal imagination and a learned reward function.

``ImagineDDPG`` declares the ``"ImaginePolicy"`` alias in its ``policy_aliases``; ``import sb3_imagine`` also
registers it for SB3's own DDPG, without touching TD3's aliases::

    from stable_baselines3 import DDPG
    import sb3_imagine

    model = DDPG("ImaginePolicy", env, replay_buffer_class=sb3_imagine.ImagineReplayBuffer)
"""

from importlib.metadata import PackageNotFoundError, version

from stable_baselines3 import DDPG

from sb3_imagine.behaviour import InteractionCountCallback
from sb3_imagine.buffers import ImagineReplayBuffer
from sb3_imagine.callbacks import FeedbackScheduleCallback, LearnedRewardCallback
from sb3_imagine.checkpoint import EpisodeCheckpointCallback
from sb3_imagine.ddpg import ImagineDDPG
from sb3_imagine.evaluation import GoalEvalCallback
from sb3_imagine.goal_choice import GoalChooser, SteppingStoneChooser
from sb3_imagine.goals import GoalRepertoire
from sb3_imagine.imagination import IMAGINATION_METHODS, GoalImagination, construction_grammar_heuristic, imagine_goals
from sb3_imagine.language import Vocabulary
from sb3_imagine.policies import ImaginePolicy

try:
    __version__ = version("sb3-imagine")  # one source: pyproject.toml
except PackageNotFoundError:  # a source tree on sys.path that was never installed
    __version__ = "unknown"


# SB3's DDPG has no hook for a plugin's policy: its class attribute is the only place a string alias is looked up. It
# gets a copy with ours added (copy-on-write: DDPG shares TD3's dict, so assigning into it would change TD3 too).
if DDPG.policy_aliases.get("ImaginePolicy") is not ImaginePolicy:
    DDPG.policy_aliases = {**DDPG.policy_aliases, "ImaginePolicy": ImaginePolicy}

__all__ = [
    "IMAGINATION_METHODS",
    "EpisodeCheckpointCallback",
    "FeedbackScheduleCallback",
    "GoalChooser",
    "GoalEvalCallback",
    "GoalImagination",
    "GoalRepertoire",
    "ImagineDDPG",
    "ImaginePolicy",
    "ImagineReplayBuffer",
    "InteractionCountCallback",
    "LearnedRewardCallback",
    "SteppingStoneChooser",
    "Vocabulary",
    "construction_grammar_heuristic",
    "imagine_goals",
]
