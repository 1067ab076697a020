"""scripts/diagnose_goals.py: the expert, the agent and R on the same scenes, per goal family."""

import math

import gymnasium as gym
import numpy as np
import pytest

from playground_env.objects import BODY_FEATURES, HELD_INDEX, N_OBJECTS, OBJECT_FEATURES, OBJECT_TYPES, TYPE_SLICE, category_of
from sb3_imagine import ImagineDDPG
from sb3_imagine.evaluation import goal_episodes, success_rates

GOALS = ["go left", "grasp any animal", "grasp blue cat", "grow any animal"]


@pytest.fixture(scope="module")
def diagnose_goals(import_script):
    return import_script("diagnose_goals")


def holds_a_supply(state):
    """From the final state's object slots: is the held object a supply?"""
    for i in range(N_OBJECTS):
        slot = state[BODY_FEATURES + i * OBJECT_FEATURES : BODY_FEATURES + (i + 1) * OBJECT_FEATURES]
        if slot[HELD_INDEX] > 0 and category_of(OBJECT_TYPES[int(np.argmax(slot[TYPE_SLICE]))]) == "supply":
            return True
    return False


def make_env():
    return gym.make("Playground-v1")


def test_families_compare_the_expert_and_the_agent_on_the_same_scenes(diagnose_goals):
    model = ImagineDDPG.load(diagnose_goals.PRETRAINED, device="cpu")
    families = diagnose_goals.diagnose(model, make_env, GOALS, n_episodes=3, seed=7)
    assert list(families) == ["go", "grasp", "grow"]
    assert [(d.n_goals, d.n_episodes) for d in families.values()] == [(1, 3), (2, 6), (1, 3)]
    # The expert achieves every goal in its social partner's scene; the agent's rates are the evaluation's own.
    assert all(d.expert_success == 1.0 for d in families.values())
    rates = success_rates(model, make_env, GOALS, n_episodes=3, seed=7)
    assert families["grasp"].agent_success == pytest.approx((rates["grasp any animal"] + rates["grasp blue cat"]) / 2)
    assert families["grow"].agent_success == pytest.approx(rates["grow any animal"])
    # R sees the expert reach a zone; a rate over no episode is NaN, never a made-up 0.
    assert families["go"].reward_recall == 1.0
    for d in families.values():
        assert math.isnan(d.reward_false_positives) if d.agent_success == 1.0 else 0.0 <= d.reward_false_positives <= 1.0
    # The grow family's first stage: the episodes that end with the supply fetched.
    ends = goal_episodes(model, make_env, ["grow any animal"], 3, 7)
    fetched = sum(holds_a_supply(end.observation["observation"]) for end in ends) / 3
    assert families["grow"].agent_ends_with_supply == pytest.approx(fetched)
    # This scene's episode ends with a supply in hand (read from the final state's slots).
    one = diagnose_goals.diagnose(model, make_env, ["grow any animal"], n_episodes=1, seed=5)["grow"]
    assert one.agent_ends_with_supply == 1.0
    assert math.isnan(families["go"].agent_ends_with_supply) and math.isnan(families["grasp"].agent_ends_with_supply)
    table = diagnose_goals.table(families)
    assert table.count("\n") == 4 and "| grow | 1 | 3 | 1.00 |" in table
    assert table.splitlines()[2].endswith("| - |") and not table.splitlines()[-1].endswith("| - |")


def test_bad_arguments_are_refused(diagnose_goals, tmp_path):
    with pytest.raises(SystemExit, match="--episodes must be positive"):
        diagnose_goals.main(diagnose_goals.Args(episodes=0))
    with pytest.raises(SystemExit, match="no model at"):
        diagnose_goals.main(diagnose_goals.Args(model=tmp_path / "missing.zip"))
