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
