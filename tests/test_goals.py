"""The goal repertoire and the social partner's feedback (sb3_imagine.goals)."""

import pytest

from sb3_imagine.goals import Feedback, GoalRepertoire, family_of, read_feedback


def test_feedback_is_read_the_same_way_for_every_reader():
    assert read_feedback({"descriptions": ["go left"], "sp_present": True}) == Feedback(True, ["go left"], None)
    assert read_feedback({"descriptions": ["go left"]}) == Feedback(True, ["go left"], None)  # present unless told
    # A silent partner says nothing, whatever the info holds.
    assert read_feedback({"descriptions": ["go left"], "sp_present": False}) == Feedback(False, [], None)
    one_pos_one_neg = {"descriptions": ["go left"], "negative_descriptions": ["go top"], "sp_present": True}
    assert read_feedback(one_pos_one_neg) == Feedback(True, ["go left"], ["go top"])
    assert read_feedback({"is_success": True, "oracle_descriptions": ["go left"]}) == Feedback(True, [], None)


def test_the_repertoire_hears_new_allowed_goals_in_order_and_keeps_them_on_a_model():
    repertoire = GoalRepertoire(allowed_goals=["go left", "go top", "go right"])
    assert repertoire.hear(["go top", "grasp red cat", "go top", "go left"]) == ["go top", "go left"]
    assert repertoire.hear(["go left", "go right"]) == ["go right"]
    assert repertoire.known_goals == ["go top", "go left", "go right"]
    repertoire.imagined_goals = ["go bottom"]
    repertoire.n_episodes = 7
    again = GoalRepertoire.of(type("Model", (), {GoalRepertoire.ATTRIBUTE: repertoire.to_dict()})())
    assert (
        again.to_dict()
        == repertoire.to_dict()
        == {
            "known_goals": ["go top", "go left", "go right"],
            "imagined_goals": ["go bottom"],
            "n_episodes": 7,
        }
    )
    assert GoalRepertoire.of(object()).to_dict() == {"known_goals": [], "imagined_goals": [], "n_episodes": 0}
    assert GoalRepertoire().hear(["grasp red cat"]) == ["grasp red cat"]  # no allowed_goals: every goal
    with pytest.raises(ValueError, match="wrap it in a list"):
        GoalRepertoire(allowed_goals="go left")


def test_families_are_the_first_word_of_a_predicate():
    assert [family_of(g) for g in ["go left", "grasp any cat", "grow red dog", "red go"]] == ["go", "grasp", "grow", "other"]
