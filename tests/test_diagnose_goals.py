"""scripts/diagnose_goals.py: the expert, the agent and R on the same scenes, per goal family."""

import math

import gymnasium as gym
import pytest

from sb3_imagine import ImagineDDPG
from sb3_imagine.evaluation import success_rates

GOALS = ["go left", "grasp any animal", "grasp blue cat", "grow any animal"]


@pytest.fixture(scope="module")
def diagnose_goals(import_script):
    return import_script("diagnose_goals")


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
    table = diagnose_goals.table(families)
    assert table.count("\n") == 4 and "| grow | 1 | 3 | 1.00 |" in table


def test_bad_arguments_are_refused(diagnose_goals, tmp_path):
    with pytest.raises(SystemExit, match="--episodes must be positive"):
        diagnose_goals.main(diagnose_goals.Args(episodes=0))
    with pytest.raises(SystemExit, match="no model at"):
        diagnose_goals.main(diagnose_goals.Args(model=tmp_path / "missing.zip"))
