import numpy as np
import pytest
from scenes import far_objects, make_object, make_state
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure

from playground_env import PlaygroundEnv
from playground_env.grammar import TRAIN_GOALS
from sb3_imagine import ImagineDDPG, LearnedRewardCallback, construction_grammar_heuristic
from sb3_imagine.callbacks import FeedbackScheduleCallback
from sb3_imagine.reward.trainer import RewardFitConfig


def start(callback, n_envs=2, **env_kwargs):
    env = make_vec_env(PlaygroundEnv, n_envs=n_envs, seed=0, env_kwargs=env_kwargs)
    model = ImagineDDPG("ImaginePolicy", env, buffer_size=5_000, seed=0)
    model.set_logger(configure(None, []))
    callback.init_callback(model)
    return model


def held_cat_state():
    cat = make_object("cat", "red", position=(-0.5, 0.5), held=True)
    return make_state(agent=(-0.5, 0.5), gripper_closed=True, objects=[cat, *far_objects("door", "sofa")][:3])


def end_episode(callback, descriptions, env_index=0, n_envs=2, **extra):
    infos = [{} for _ in range(n_envs)]
    infos[env_index] = {
        "descriptions": descriptions,
        "sp_present": True,
        "terminal_observation": {"observation": held_cat_state()},
        **extra,
    }
    dones = np.zeros(n_envs, dtype=bool)
    dones[env_index] = True
    # As SB3's collect_rollouts gives them: the next episodes' first observations too.
    new_obs = {"observation": np.stack([held_cat_state()] * n_envs), "desired_goal": np.zeros((n_envs, 4), dtype=np.int64)}
    callback.update_locals({"dones": dones, "infos": infos, "new_obs": new_obs})
    assert callback.on_step()


def test_descriptions_become_known_goals_and_labelled_memory():
    callback = LearnedRewardCallback(imagination=None, first_reward_update=10**6)
    model = start(callback)
    end_episode(callback, ["go left", "grasp red cat"])
    end_episode(callback, ["go top", "grasp red cat"], env_index=1)
    assert callback.known_goals == ["go left", "grasp red cat", "go top"]
    assert callback.n_episodes == 2
    memory = callback.memory
    assert len(memory) == 2
    # Exhaustive partner: silence about a known goal is a negative, also for goals heard later.
    np.testing.assert_array_equal(memory.labels[:, memory.goal_index("go top")], [-1, 1])
    np.testing.assert_array_equal(memory.labels[:, memory.goal_index("go left")], [1, -1])
    np.testing.assert_array_equal(memory.labels[:, memory.goal_index("grasp red cat")], [1, 1])
    # Every env draws its next goals from what is known; the buffer relabels with them.
    assert all(set(pool) == set(callback.known_goals) for pool in model.get_env().get_attr("goal_pool"))
    assert len(model.replay_buffer._known_ids) == 3
    assert model.imagine_state["known_goals"] == callback.known_goals


def test_explicit_negatives_label_only_what_was_named():
    callback = LearnedRewardCallback(imagination=None, first_reward_update=10**6)
    start(callback, sp_mode="one_pos_one_neg")
    end_episode(callback, ["grasp red cat"], negative_descriptions=["go bottom"])
    end_episode(callback, ["go left"], negative_descriptions=["grasp any dog"])
    memory = callback.memory
    assert set(callback.known_goals) == {"grasp red cat", "go bottom", "go left", "grasp any dog"}
    labels = {g: memory.labels[:, memory.goal_index(g)].tolist() for g in callback.known_goals}
    assert labels == {"grasp red cat": [1, 0], "go bottom": [-1, 0], "go left": [0, 1], "grasp any dog": [0, -1]}


def test_episodes_without_the_partner_teach_nothing():
    callback = LearnedRewardCallback(imagination=None, first_reward_update=10**6)
    start(callback)
    end_episode(callback, [], sp_present=False)
    assert callback.n_episodes == 1 and callback.known_goals == [] and len(callback.memory) == 0


def test_the_callback_never_reads_oracle_information():
    honest = LearnedRewardCallback(imagination=None, first_reward_update=10**6)
    start(honest)
    end_episode(honest, ["go left"])
    lying = LearnedRewardCallback(imagination=None, first_reward_update=10**6)
    start(lying)
    end_episode(lying, ["go left"], oracle_descriptions=["grow any cat"], is_success=True)
    assert honest.known_goals == lying.known_goals
    np.testing.assert_array_equal(honest.memory.labels, lying.memory.labels)


def test_imagination_starts_at_its_onset_and_follows_known_goals():
    callback = LearnedRewardCallback(imagination="cgh", imagination_onset=3, first_reward_update=10**6)
    model = start(callback)
    descriptions = [["grasp red cat", "grasp blue dog"], ["grasp red dog"], ["go left"], ["grasp blue cat", "grow red cat"]]
    for i, heard in enumerate(descriptions[:2]):
        end_episode(callback, heard, env_index=i % 2)
        assert callback.imagined_goals == []
    end_episode(callback, descriptions[2])
    assert callback.imagined_goals == construction_grammar_heuristic(callback.known_goals)
    assert "grasp blue cat" in callback.imagined_goals
    end_episode(callback, descriptions[3], env_index=1)
    assert callback.imagined_goals == construction_grammar_heuristic(callback.known_goals)
    # Half of the goal draws go to imagined goals. A reset first seeds the envs (make_vec_env's seed applies at the first
    # VecEnv reset; without it each env's generator is seeded from OS entropy and the share varies from run to run).
    env = model.get_env()
    env.reset()
    goals = [env.env_method("reset", indices=[0])[0][1]["goal"] for _ in range(400)]
    share_imagined = np.mean([g in callback.imagined_goals for g in goals])
    assert share_imagined == pytest.approx(0.5, abs=0.08)
    # The families' shares of the draws, as logged: half known, half imagined, uniformly within each half.
    known, imagined = callback.known_goals, callback.imagined_goals
    expected = {
        family: sum(goal.startswith(family + " ") for goal in known) / len(known) / 2
        + sum(goal.startswith(family + " ") for goal in imagined) / len(imagined) / 2
        for family in ("go", "grasp", "grow")
    }
    assert callback.target_shares == pytest.approx(expected)


def test_reward_updates_follow_the_schedule(monkeypatch):
    callback = LearnedRewardCallback(
        imagination=None,
        first_reward_update=2,
        reward_update_freq=3,
        reward_fit=RewardFitConfig(n_batches_per_epoch=2, max_epochs=1),
    )
    start(callback)
    updates = []
    original = callback._update_reward

    def record():
        updates.append(callback.n_episodes)
        original()

    monkeypatch.setattr(callback, "_update_reward", record)
    for i in range(9):
        end_episode(callback, ["go left"] if i % 2 else ["go left", "grasp red cat"], env_index=i % 2)
    assert updates == [2, 5, 8]
    assert callback.last_reward_metrics is not None


def test_allowed_goals_filter_what_becomes_known():
    go_goals = [g for g in TRAIN_GOALS if g.startswith("go ")]
    callback = LearnedRewardCallback(imagination=None, allowed_goals=go_goals, first_reward_update=10**6)
    start(callback)
    end_episode(callback, ["go left", "grasp red cat"])
    assert callback.known_goals == ["go left"]
    assert "grasp red cat" in callback.memory.known_goals  # the reward memory still hears everything


def test_feedback_schedule_silences_the_partner():
    callback = FeedbackScheduleCallback(n_episodes=2)
    env = make_vec_env(PlaygroundEnv, n_envs=2, seed=0)
    model = ImagineDDPG("ImaginePolicy", env, buffer_size=5_000, seed=0)
    callback.init_callback(model)
    callback.update_locals({"dones": np.array([True, False]), "infos": [{}, {}]})
    callback.on_step()
    assert env.get_attr("social_partner")[0].presence == 1.0
    callback.update_locals({"dones": np.array([False, True]), "infos": [{}, {}]})
    callback.on_step()
    assert [sp.presence for sp in env.get_attr("social_partner")] == [0.0, 0.0]


def test_bad_arguments():
    with pytest.raises(ValueError, match="imagination"):
        LearnedRewardCallback(imagination="dream")
    with pytest.raises(ValueError, match="an integer >= 1"):
        LearnedRewardCallback(reward_update_freq=0)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"imagination_onset": float("nan")}, "imagination_onset must be an integer"),
        ({"first_reward_update": float("nan")}, "first_reward_update must be an integer"),
        ({"reward_update_freq": 0}, "reward_update_freq must be an integer >= 1"),
        ({"memory_capacity": 2.5}, "memory_capacity must be an integer"),
        ({"allowed_goals": "go left"}, "list of sentences"),
    ],
    ids=["nan-onset", "nan-first-fit", "zero-freq", "float-capacity", "string-goals"],
)
def test_bad_settings_are_refused_at_construction(kwargs, message):
    with pytest.raises(ValueError, match=message):
        LearnedRewardCallback(**kwargs)


def test_misspelt_allowed_goals_and_a_buffer_that_would_read_the_env_reward_are_refused():
    with pytest.raises(ValueError, match="unknown word 'lefft'"):
        start(LearnedRewardCallback(allowed_goals=["go lefft"]))
    from stable_baselines3 import DDPG

    env = make_vec_env(PlaygroundEnv, n_envs=2)
    model = DDPG("ImaginePolicy", env, buffer_size=5_000, batch_size=32, learning_starts=0)  # SB3's DictReplayBuffer
    with pytest.raises(ValueError, match="ImagineReplayBuffer"):
        model.learn(100, callback=LearnedRewardCallback())
