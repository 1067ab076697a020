"""scripts/critic_bias.py: the critic's values against the returns of the policy's own episodes."""

import gymnasium as gym
import numpy as np
import pytest

from sb3_imagine import ImagineDDPG
from sb3_imagine.evaluation import goal_episodes

GOALS = ["go left", "grasp any animal", "grasp blue cat", "grow any animal"]


@pytest.fixture(scope="module")
def critic_bias(import_script):
    return import_script("critic_bias")


def test_returns_discount_each_step_s_reward_and_bootstrap_from_the_critic(critic_bias):
    rewards = np.array([[-1.0, -1.0], [-1.0, 0.0], [0.0, 0.0]])
    returns = critic_bias.discounted_returns(rewards, bootstrap=np.array([-10.0, 0.0]), gamma=0.5)
    np.testing.assert_allclose(returns[:, 0], [-1 - 0.5 - 0.25 * 0 - 0.125 * 10, -1 + 0.5 * (0 + 0.5 * -10), 0 + 0.5 * -10])
    np.testing.assert_allclose(returns[:, 1], [-1.0, 0.0, 0.0])


def test_families_are_judged_on_the_policy_s_own_episodes(critic_bias):
    model = ImagineDDPG.load(critic_bias.PRETRAINED, device="cpu")
    families = critic_bias.critic_bias(model, GOALS, n_episodes=3, seed=11)
    assert [(family, bias.n_episodes) for family, bias in families.items()] == [("go", 3), ("grasp", 6), ("grow", 3)]
    # The same seeds as the evaluation's episodes: the same successes.
    ends = goal_episodes(model, lambda: gym.make("Playground-v1"), GOALS, n_episodes=3, seed=11)
    successes = np.array([end.info["is_success"] for end in ends])
    assert [bias.success for bias in families.values()] == pytest.approx(
        [successes[:3].mean(), successes[3:9].mean(), successes[9:].mean()]
    )
    for bias in families.values():
        assert -50.0 <= bias.start_return <= 0.0 and 0.0 <= bias.overrated_steps <= 1.0
