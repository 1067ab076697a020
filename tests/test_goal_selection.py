import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env

from sb3_imagine import ImagineDDPG, LearnedRewardCallback
from sb3_imagine.goal_selection import LearningProgress, family_of
from sb3_imagine.goals import GoalRepertoire


def test_families_are_the_first_word_of_a_predicate():
    assert [family_of(g) for g in ["go left", "grasp any cat", "grow red dog", "red go"]] == ["go", "grasp", "grow", "other"]


def test_the_progressing_family_is_targeted_most_and_the_others_keep_epsilon():
    progress = LearningProgress(epsilon=0.2, window=10)
    for i in range(10):
        progress.record("grow any cat", i >= 5)  # 0 -> 1: progress 1
        progress.record("go left", True)  # mastered: no progress
        progress.record("grasp any cat", i % 2 == 0)  # noisy but flat: |0.6 - 0.4| = 0.2
    assert progress.competence()["go"] == 1.0 and progress.progress()["grow"] == 1.0
    probabilities = progress.family_probabilities(["go", "grasp", "grow"])
    assert sum(probabilities.values()) == pytest.approx(1.0)
    assert probabilities["grow"] == pytest.approx(0.2 / 3 + 0.8 * 1.0 / 1.2)
    assert probabilities["go"] == pytest.approx(0.2 / 3)
    goals = ["go left", "go right", "grow any cat"]
    weights = progress.goal_weights(goals)
    assert weights[0] == weights[1] and sum(weights) == pytest.approx(1.0)
    assert weights[2] > weights[0] + weights[1]


def test_no_progress_anywhere_is_uniform_over_families_and_state_round_trips():
    progress = LearningProgress(epsilon=0.3, window=4)
    progress.record("go left", True)  # window not full: no progress yet
    assert progress.family_probabilities(["go", "grow"]) == {"go": 0.5, "grow": 0.5}
    copy = LearningProgress()
    copy.load_state_dict(progress.state_dict())
    assert copy.competence()["go"] == 1.0 and copy.window == 4
    for kwargs in ({"epsilon": 1.5}, {"window": 3}):
        with pytest.raises(ValueError, match=next(iter(kwargs))):
            LearningProgress(**kwargs)


def test_repertoire_spreads_each_half_by_family_progress():
    repertoire = GoalRepertoire()
    repertoire.hear(["go left", "go right", "go top", "grow any cat"])
    progress = LearningProgress(epsilon=0.0, window=2)
    progress.record("grow any cat", False)
    progress.record("grow any cat", True)
    goals, weights = repertoire.goal_pool(progress)
    assert dict(zip(goals, weights, strict=True))["grow any cat"] == pytest.approx(1.0)
    repertoire.imagined_goals = ["go bottom", "grow red dog"]
    goals, weights = repertoire.goal_pool(progress)
    assert sum(weights) == pytest.approx(1.0) and dict(zip(goals, weights, strict=True))["grow red dog"] == pytest.approx(0.5)
    assert repertoire.goal_pool() == (goals, [0.5 / 4] * 4 + [0.5 / 2] * 2)  # without progress: the paper's


def test_training_with_learning_progress_logs_the_families_and_resumes_its_state():
    env = make_vec_env("playground_env:Playground-v1", n_envs=2, seed=0)
    model = ImagineDDPG(
        "ImaginePolicy", env, seed=0, buffer_size=20_000, batch_size=32, gradient_steps=2, noise_free_fraction=1.0
    )
    callback = LearnedRewardCallback(
        imagination=None,
        first_reward_update=6,
        reward_update_freq=6,
        reward_trainer_kwargs={"n_batches_per_epoch": 2, "max_epochs": 1, "batch_size": 32},
        goal_selection="learning_progress",
        learning_progress_kwargs={"window": 4},
    )
    model.learn(12 * 50, callback=callback)
    judged = [len(o) for o in callback.progress.outcomes.values()]
    assert sum(judged) >= 6 and max(judged) <= 4  # the episodes after the first known goal, within the window
    shares = callback._target_shares
    assert sum(shares.values()) == pytest.approx(1.0, abs=1e-6)
    assert callback.state_dict()["learning_progress"]["outcomes"] == callback.progress.state_dict()["outcomes"]
    with pytest.raises(ValueError, match="goal_selection"):
        LearnedRewardCallback(goal_selection="curious")
    assert np.isfinite(list(shares.values())).all()
