import pickle
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import DependencyNotInstalled
from gymnasium.utils.env_checker import check_env as gymnasium_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

import playground_env
from playground_env import PlaygroundEnv
from playground_env.expert import expert_action
from playground_env.grammar import TRAIN_GOALS, VOCABULARY, decode_goal, encode_goal
from playground_env.objects import OBS_FEATURES, STATE_FEATURES


def rollout(env, seed, n_steps=120, goal=None):
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed, options=None if goal is None else {"goal": goal})
    trace = [(obs, info)]
    for _ in range(n_steps):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 3))
        trace.append((obs, reward, terminated, truncated, info))
        if truncated:
            obs, info = env.reset()
            trace.append((obs, info))
    return trace


def assert_same_trace(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        for u, v in zip(x, y, strict=True):
            if isinstance(u, dict) and "observation" in u:
                for key in u:
                    np.testing.assert_array_equal(u[key], v[key])
            else:
                assert u == v


def test_gymnasium_and_sb3_checks_pass():
    gymnasium_check_env(gym.make("Playground-v1").unwrapped)  # gym.make's wrapped env warns: tested below
    sb3_check_env(PlaygroundEnv(), warn=False)


def test_sb3_check_env_takes_the_unwrapped_env_as_the_readme_says():
    # SB3's goal-env check calls env.compute_reward, which gymnasium 1's wrappers (TimeLimit, ...) do not pass on.
    with pytest.raises(AttributeError, match="compute_reward"):
        sb3_check_env(gym.make("Playground-v1"), warn=False)
    sb3_check_env(gym.make("Playground-v1").unwrapped, warn=False)
    readme = " ".join((Path(__file__).resolve().parents[1] / "README.md").read_text().split())
    assert "SB3's `check_env` takes `env.unwrapped`" in readme


def test_gymnasium_check_env_is_quiet_on_the_unwrapped_env_as_the_readme_says():
    # Headless (the test suite's dummy video driver), the "human" render check warns that no window shows.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gymnasium_check_env(gym.make("Playground-v1").unwrapped, skip_render_check=True)
    assert not caught, [str(warning.message) for warning in caught]
    with pytest.warns(UserWarning, match="is different from the unwrapped version"):
        gymnasium_check_env(gym.make("Playground-v1"), skip_render_check=True)
    readme = " ".join((Path(__file__).resolve().parents[1] / "README.md").read_text().split())
    assert "gymnasium's `check_env(env.unwrapped)` passes without a warning" in readme


def test_registered_id_works_in_a_fresh_interpreter():
    code = (
        "import gymnasium as gym; env = gym.make('playground_env:Playground-v1'); "
        "obs, _ = env.reset(seed=0); print(env.spec.max_episode_steps, obs['observation'].shape)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["50", "(240,)"]


def test_the_env_tells_an_agent_its_facts_through_attributes():
    env = make_vec_env("playground_env:Playground-v1", n_envs=1)  # as an agent reads them: get_attr through wrappers
    layout = env.get_attr("state_layout")[0]
    assert layout == {"body_features": 3, "n_objects": 3, "object_features": 39, "position_offset": 32, "size_offset": 34}
    families = env.get_attr("test_families")[0]
    assert families == playground_env.TEST_FAMILIES and sorted(sum(families.values(), ())) == sorted(
        env.get_attr("test_goals")[0]
    )
    families["T1"] = ()  # a copy: the env's own facts stay as they are
    assert env.get_attr("test_families")[0]["T1"] == playground_env.TEST_FAMILIES["T1"] != ()
    env.close()


def test_spaces_and_observation_layout():
    env = PlaygroundEnv()
    obs, info = env.reset(seed=0, options={"goal": "grasp red cat"})
    assert env.observation_space.contains(obs)
    assert obs["observation"].shape == (STATE_FEATURES,) and obs["observation"].dtype == np.float32
    np.testing.assert_array_equal(obs["observation"], obs["achieved_goal"])
    assert obs["observation"] is not obs["achieved_goal"]
    np.testing.assert_array_equal(obs["observation"][:3], [0, 0, -1])
    np.testing.assert_array_equal(obs["observation"][OBS_FEATURES:], 0)
    assert decode_goal(obs["desired_goal"]) == "grasp red cat"
    assert info == {"goal": "grasp red cat", "is_success": False}
    assert env.vocabulary == VOCABULARY
    obs, *_ = env.step(np.array([1.0, 0.0, 1.0]))
    np.testing.assert_allclose(obs["observation"][OBS_FEATURES : OBS_FEATURES + 3], [0.15, 0, 2])
    for _ in range(49):  # to the far corner, carrying whatever was grasped: still inside the bounds
        assert env.observation_space.contains(env.step(np.array([1.0, 1.0, 1.0]))[0])


def test_episodes_last_50_steps_and_end_with_feedback():
    env = gym.make("Playground-v1")
    env.reset(seed=0)
    for t in range(1, 51):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        assert terminated is False
        assert truncated is (t == 50)
        assert {"goal", "is_success"} <= set(info)
        if t < 50:
            assert "descriptions" not in info
    assert {"descriptions", "sp_present", "oracle_descriptions"} <= set(info)
    assert "negative_descriptions" not in info
    assert set(info["descriptions"]) <= set(TRAIN_GOALS)
    assert set(info["descriptions"]) <= set(info["oracle_descriptions"])


def test_one_pos_one_neg_mode_reports_negatives():
    env = PlaygroundEnv(sp_mode="one_pos_one_neg")
    env.reset(seed=0)
    for _ in range(50):
        *_, info = env.step(np.zeros(3))
    assert len(info["descriptions"]) == 1 and len(info["negative_descriptions"]) == 1
    assert info["negative_descriptions"][0] not in info["oracle_descriptions"]


def test_sp_presence_setter():
    env = PlaygroundEnv(sp_presence=1.0)
    env.set_sp_presence(0.0)
    env.reset(seed=0)
    for _ in range(50):
        *_, info = env.step(np.zeros(3))
    assert info["sp_present"] is False and info["descriptions"] == []
    assert info["oracle_descriptions"]
    with pytest.raises(ValueError, match="sp_presence"):
        env.set_sp_presence(-0.1)


def test_reward_is_the_oracle_and_compute_reward_agrees_batched():
    env = PlaygroundEnv()
    states, goals, rewards = [], [], []
    for i, goal in enumerate(["grasp any animal", "go left", "grow any plant", "grow red cat"]):
        obs, _ = env.reset(seed=i, options={"goal": goal})
        for _ in range(50):
            obs, reward, _, _, info = env.step(expert_action(obs["observation"], goal))
            assert reward == (0.0 if info["is_success"] else -1.0)
            assert env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == reward
            states.append(obs["achieved_goal"])
            goals.append(obs["desired_goal"])
            rewards.append(reward)
    batched = env.compute_reward(np.array(states), np.array(goals), None)
    np.testing.assert_array_equal(batched, rewards)
    assert 0 < np.mean(np.array(rewards) == 0) < 1


def test_same_seed_same_rollout_and_different_seed_differs():
    assert_same_trace(rollout(PlaygroundEnv(), seed=3), rollout(PlaygroundEnv(), seed=3))
    a, b = rollout(PlaygroundEnv(), seed=3), rollout(PlaygroundEnv(), seed=4)
    assert not np.array_equal(a[0][0]["observation"], b[0][0]["observation"])


def test_env_pickles_and_continues_identically():
    env = PlaygroundEnv(render_mode="rgb_array")
    env.reset(seed=5, options={"goal": "grasp any cat"})
    for _ in range(7):
        env.step(np.array([0.2, -0.3, 1.0]))
    copy = pickle.loads(pickle.dumps(env))
    for _ in range(80):
        a, b = env.step(np.array([0.5, 0.1, 1.0])), copy.step(np.array([0.5, 0.1, 1.0]))
        np.testing.assert_array_equal(a[0]["observation"], b[0]["observation"])
        assert a[1:] == b[1:]
        if a[3]:
            env.reset()
            copy.reset()


@pytest.mark.parametrize("steps_before", [0, 7, 50], ids=["at-reset", "mid-episode", "at-the-end"])
def test_a_snapshot_continues_identically_in_another_env(steps_before):
    env = PlaygroundEnv(sp_mode="one_pos_one_neg", sp_presence=0.5)
    env.set_goal_pool(["go left", "grasp any cat", "grow red rose"], [0.2, 0.3, 0.5])
    env.reset(seed=5)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(steps_before + 160, 3))
    for action in actions[:steps_before]:
        env.step(action)
    other = PlaygroundEnv(render_mode="rgb_array")  # another env, seeded otherwise, that may render
    other.reset(seed=99)
    other.set_state(env.get_state())
    assert other.render_mode == "rgb_array" and other.goal_pool == env.goal_pool
    for action in actions[steps_before:]:
        a, b = env.step(action), other.step(action)
        np.testing.assert_array_equal(a[0]["observation"], b[0]["observation"])
        assert a[1:] == b[1:]
        if a[3]:  # a goal drawn from the pool, a scene organised and a partner that may speak: all from np_random
            np.testing.assert_array_equal(env.reset()[0]["observation"], other.reset()[0]["observation"])
            assert env.goal == other.goal
    assert other.render().ndim == 3


def test_reset_goal_option_is_validated():
    env = PlaygroundEnv()
    with pytest.raises(ValueError, match="unknown word 'flowr'"):
        env.reset(options={"goal": "grasp red flowr"})
    with pytest.raises(ValueError, match="must be a string"):
        env.reset(options={"goal": 7})
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"target": "go left"})


def test_reset_scene_option_sets_the_objects():
    env = PlaygroundEnv()
    scene = [("rose", "red"), ("water", "blue"), ("food", "green")]
    env.reset(seed=0, options={"goal": "grow red rose", "scene": scene})
    assert [(o.object_type, o.colour) for o in env.objects] == scene
    with pytest.raises(ValueError, match="unknown colour"):
        env.reset(options={"scene": [("rose", "pink"), ("water", "blue"), ("food", "green")]})
    with pytest.raises(ValueError, match="unknown object type"):
        env.reset(options={"scene": [("rosa", "red"), ("water", "blue"), ("food", "green")]})
    with pytest.raises(ValueError, match="3 \\(type, colour\\) pairs"):
        env.reset(options={"scene": [("rose", "red")]})


def test_goal_pool_steers_resets():
    env = PlaygroundEnv()
    env.reset(seed=0)
    env.set_goal_pool(["go left", "grasp any cat"], weights=[0.0, 1.0])
    assert {env.reset()[1]["goal"] for _ in range(20)} == {"grasp any cat"}
    env.set_goal_pool(["go left", "grasp any cat"])
    assert {env.reset()[1]["goal"] for _ in range(50)} == {"go left", "grasp any cat"}
    env.set_goal_pool([])
    obs, info = env.reset()
    assert info["goal"] == "" and not obs["desired_goal"].any()
    with pytest.raises(ValueError, match="weights"):
        env.set_goal_pool(["go left"], weights=[-1.0])
    with pytest.raises(ValueError, match="unknown word"):
        env.set_goal_pool(["go leftt"])


def test_default_goal_pool_is_the_train_set_uniformly():
    env = PlaygroundEnv()
    env.reset(seed=0)
    goals = [env.reset()[1]["goal"] for _ in range(3000)]
    assert set(goals) <= set(TRAIN_GOALS) and len(set(goals)) > 170


@pytest.mark.parametrize(
    "action, message",
    [(np.array([np.nan, 0, 0]), "finite"), (np.zeros(2), "shape"), (np.zeros((1, 3)), "shape"), ([0, np.inf, 0], "finite")],
    ids=["nan", "too-short", "batched", "inf"],
)
def test_bad_actions_raise(action, message):
    env = PlaygroundEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)


def test_subproc_workers_get_goal_pools_for_auto_resets():
    vec_env = make_vec_env("playground_env:Playground-v1", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv)
    try:
        vec_env.reset()
        vec_env.env_method("set_goal_pool", ["grow any cat"])
        auto_reset_goals = []
        for _ in range(100):  # two auto-resets per worker
            obs, _, dones, _ = vec_env.step(np.zeros((2, 3)))
            if dones.any():
                assert dones.all()
                auto_reset_goals.append([decode_goal(ids) for ids in obs["desired_goal"]])
        assert auto_reset_goals == [["grow any cat", "grow any cat"]] * 2
        assert vec_env.get_attr("goal") == ["grow any cat", "grow any cat"]
    finally:
        vec_env.close()


def test_rgb_array_render():
    env = PlaygroundEnv(render_mode="rgb_array")
    env.reset(seed=0, options={"goal": "go left"})
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    for _ in range(50):
        env.step(np.array([-1.0, 0.0, -1.0]))
    assert env.render().shape == frame.shape
    assert not np.array_equal(env.render(), frame)


def test_human_render_with_a_dummy_display(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = PlaygroundEnv(render_mode="human")
    env.reset(seed=0)
    assert env.step(np.zeros(3))[0]["observation"].shape == (STATE_FEATURES,)
    env.close()


@pytest.mark.parametrize("render_mode", ["rgb_array", "human"])
def test_a_render_mode_without_pygame_is_refused_when_the_env_is_made(monkeypatch, render_mode):
    monkeypatch.setitem(sys.modules, "pygame", None)  # makes `import pygame` raise ImportError
    with pytest.raises(DependencyNotInstalled, match=r"sb3-imagine\[render\]"):
        PlaygroundEnv(render_mode=render_mode)
    PlaygroundEnv().reset(seed=0)  # without a render mode the env needs no pygame


def test_package_exports_the_language():
    assert playground_env.TRAIN_GOALS == TRAIN_GOALS
    assert playground_env.VOCABULARY == VOCABULARY
    np.testing.assert_array_equal(encode_goal("go left")[2:], [0, 0])


@pytest.mark.parametrize(
    "goal_ids, message",
    [
        ([24 + 51 * 31, 0, 0, 0], r"must lie in \[0, 51\)"),  # would alias "go left" through the base-51 code
        ([-1, 0, 0, 0], r"must lie in \[0, 51\)"),
        ([24.4, 0.0, 0.0, 0.0], "whole numbers"),
    ],
    ids=["too-large", "negative", "fractional"],
)
def test_compute_reward_refuses_ids_outside_the_vocabulary(goal_ids, message):
    env = PlaygroundEnv()
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.compute_reward(obs["achieved_goal"], np.array(goal_ids), None)


@pytest.mark.parametrize("goal", ["grow any cat", "grow green plant", "grasp any cat"])
def test_every_episode_starts_empty_handed_at_the_centre(goal):
    env = PlaygroundEnv()
    for seed in range(5):
        obs, _ = env.reset(seed=seed, options={"goal": goal})
        assert not env.world.gripper_closed and not any(obj.held for obj in env.world.objects)
        np.testing.assert_allclose(env.world.agent_position, 0.0)
        assert not obs["observation"][OBS_FEATURES:].any()  # no change since reset yet
