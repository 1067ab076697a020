"""The Playground: the language-goal environment of IMAGINE, on gymnasium and pymunk.

``import playground_env`` registers ``Playground-v1``::

    import gymnasium as gym
    import playground_env

    env = gym.make("Playground-v1")
"""

from importlib.metadata import PackageNotFoundError, version

from gymnasium.envs.registration import register, registry

from playground_env.env import PlaygroundEnv
from playground_env.grammar import EXTRA_DESCRIPTIONS, TEST_FAMILIES, TEST_GOALS, TRAIN_GOALS, VOCABULARY
from playground_env.objects import EPISODE_LENGTH
from playground_env.social_partner import grow_plant_scenes

try:
    __version__ = version("sb3-imagine")  # one source: pyproject.toml
except PackageNotFoundError:  # a source tree on sys.path that was never installed
    __version__ = "unknown"

if "Playground-v1" not in registry:
    register(id="Playground-v1", entry_point="playground_env.env:PlaygroundEnv", max_episode_steps=EPISODE_LENGTH)

__all__ = [
    "EXTRA_DESCRIPTIONS",
    "TEST_FAMILIES",
    "TEST_GOALS",
    "TRAIN_GOALS",
    "VOCABULARY",
    "PlaygroundEnv",
    "grow_plant_scenes",
]
