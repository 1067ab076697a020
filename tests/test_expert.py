import numpy as np
import pytest

from playground_env import PlaygroundEnv
from playground_env.expert import expert_action
from playground_env.grammar import TEST_GOALS, TRAIN_GOALS

N_EPISODES = 8


def expert_success_rate(goal: str, seed: int) -> float:
    env = PlaygroundEnv()
    successes = []
    for episode in range(N_EPISODES):
        obs, _ = env.reset(seed=seed + episode, options={"goal": goal})
        for _ in range(50):
            obs, _, _, truncated, info = env.step(expert_action(obs["observation"], goal))
        assert truncated
        # Judged by the oracle on the final state.
        successes.append(goal in info["oracle_descriptions"])
    return float(np.mean(successes))


@pytest.mark.parametrize(
    "split, family", [("train", "go"), ("train", "grasp"), ("train", "grow"), ("test", "grasp"), ("test", "grow")]
)
def test_expert_achieves_every_goal(split, family):
    goals = [g for g in (TRAIN_GOALS if split == "train" else TEST_GOALS) if g.startswith(family + " ")]
    assert goals
    rates = {goal: expert_success_rate(goal, seed=1000 * i) for i, goal in enumerate(goals)}
    assert min(rates.values()) >= 0.99, {g: r for g, r in rates.items() if r < 0.99}


def test_expert_is_still_without_a_goal():
    env = PlaygroundEnv()
    obs, _ = env.reset(seed=0, options={"goal": ""})
    np.testing.assert_array_equal(expert_action(obs["observation"], ""), [0.0, 0.0, -1.0])


@pytest.mark.parametrize("goal", ["go bottom center", "grow red door", "grasp blue fly"])
def test_expert_is_still_for_goals_it_cannot_act_on(goal):
    # Imagined sentences (CGH) reach the expert too: a zone that does not exist, a thing that cannot grow,
    # an object absent from the scene.
    env = PlaygroundEnv()
    obs, _ = env.reset(seed=0, options={"scene": [("door", "red"), ("cat", "green"), ("water", "blue")]})
    np.testing.assert_array_equal(expert_action(obs["observation"], goal), [0.0, 0.0, -1.0])
