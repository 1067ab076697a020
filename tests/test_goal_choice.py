"""How each episode's goal is chosen (sb3_imagine.goal_choice): the paper's goal generator and its target goals."""

import pytest

from sb3_imagine.goal_choice import GoalChooser, SteppingStoneChooser
from sb3_imagine.goals import GoalRepertoire


def test_the_pool_is_empty_until_a_goal_is_known_then_draws_half_imagined():
    chooser, repertoire = GoalChooser(), GoalRepertoire()
    assert chooser.pool(repertoire) == ([], None)  # the empty goal while nothing is known
    repertoire.hear(["go top", "go left", "go right"])
    assert chooser.pool(repertoire) == (["go top", "go left", "go right"], None)
    repertoire.imagined_goals = ["go bottom"]
    goals, weights = chooser.pool(repertoire)
    assert goals == ["go top", "go left", "go right", "go bottom"] and weights == [0.5 / 3] * 3 + [0.5]
    assert GoalChooser.family_shares(goals, weights) == pytest.approx({"go": 1.0, "grasp": 0.0, "grow": 0.0})
    assert GoalChooser.family_shares(["go left", "grasp any cat"], None) == {"go": 0.5, "grasp": 0.5, "grow": 0.0}
    assert GoalChooser.family_shares([], None) == {"go": 0.0, "grasp": 0.0, "grow": 0.0}


@pytest.mark.parametrize("chooser_class", [GoalChooser, SteppingStoneChooser], ids=["uniform", "stones"])
def test_target_goals_limit_the_pool_but_not_what_is_known(chooser_class):
    chooser, repertoire = chooser_class(target_goals=["grow any dog", "grow any cat"]), GoalRepertoire()
    assert repertoire.hear(["go left", "grasp any food"]) == ["go left", "grasp any food"]
    assert chooser.pool(repertoire) == ([], None)  # known goals, none of them a target: the empty goal
    repertoire.hear(["grow any dog"])
    repertoire.imagined_goals = ["grow any cat", "grow any lamp"]
    goals, weights = chooser.pool(repertoire)
    assert repertoire.known_goals == ["go left", "grasp any food", "grow any dog"]
    assert goals == ["grow any dog", "grow any cat"] and weights == [0.5, 0.5]
    with pytest.raises(ValueError, match="target_goals"):
        chooser_class(target_goals="grow any dog")


def test_the_paper_s_chooser_acts_on_the_episodes_goals_and_keeps_no_state():
    chooser = GoalChooser()
    assert chooser.acted_goals({"observation": None, "desired_goal": None}, lambda states, goals: None) is None
    assert chooser.state_dict() == {} and chooser.logged() == {}
