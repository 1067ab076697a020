"""scripts/compose_skills.py: an agent's success rates acting on its goals directly and through a given subgoal."""

import pytest

from playground_env import VOCABULARY
from sb3_imagine import ImagineDDPG
from sb3_imagine.language import Vocabulary
from sb3_imagine.subgoals import SubgoalMap


@pytest.fixture(scope="module")
def compose_skills(import_script):
    return import_script("compose_skills")


def test_families_average_the_goals_of_each_set_and_predicate(compose_skills):
    rates = {"go left": 1.0, "go right": 0.0, "grow any dog": 0.5, "grow any cactus": 0.25}  # cactus: a test goal
    assert compose_skills.success_by_family(rates) == {"test grow": 0.25, "train go": 0.5, "train grow": 0.5}


def test_only_the_grow_goals_change_and_the_model_keeps_its_own_subgoals(compose_skills):
    model = ImagineDDPG.load(compose_skills.PRETRAINED, device="cpu")
    vocabulary = Vocabulary(VOCABULARY)
    own = SubgoalMap.from_sentences({"go left": "go right"}, vocabulary.encode_batch)
    model.set_subgoals(own)
    results = compose_skills.compose(model, "grasp any supply", n_episodes=1, seed=1)
    assert list(results) == ["as trained", "goals only", "grow through 'grasp any supply'"]
    plain, chained = results["goals only"], results["grow through 'grasp any supply'"]
    for family in ("train grasp", "test grasp"):
        assert chained[family] == plain[family]
    assert chained["train grow"] > plain["train grow"] and chained["test grow"] > plain["test grow"]
    assert model.policy.subgoals.as_dict() == {"go left": "go right"}


def test_an_unknown_word_in_the_subgoal_is_named(compose_skills):
    model = ImagineDDPG.load(compose_skills.PRETRAINED, device="cpu")
    with pytest.raises(ValueError, match="unicorn"):
        compose_skills.compose(model, "grasp any unicorn", n_episodes=1, seed=1)


def test_what_came_before_a_goal_is_read_from_a_saved_replay_buffer(compose_skills, tmp_path):
    from stable_baselines3.common.save_util import save_to_pkl
    from test_subgoals import expert_episodes_in_a_buffer

    grow = ["grow any animal", "grow any dog", "grow any cat"]
    buffer = expert_episodes_in_a_buffer(grow, n_per_goal=4)
    vocabulary = Vocabulary(VOCABULARY)
    buffer.set_goals(vocabulary.encode_batch([*grow, "grasp any supply", "go center"]), vocabulary.encode_batch([]))
    buffer.env = None  # as SB3 pickles it
    save_to_pkl(tmp_path / "replay_buffer.pkl", buffer)
    model = ImagineDDPG.load(compose_skills.PRETRAINED, device="cpu")
    buffer = compose_skills.load_replay(model, tmp_path / "replay_buffer.pkl")
    # the buffer is the oracle's (reward_source="oracle"): the verdicts are the expert's episodes'
    assert buffer is model.replay_buffer and buffer.size() == 12 * 50
    events, shares = compose_skills.preconditions(buffer, ("grow any dog", "not a candidate"))["grow any dog"]
    assert events == 4 and next(iter(shares)) == "grasp any supply" and shares["grasp any supply"] == 1.0
