"""The shipped agent (pretrained/imagine.zip): it loads the SB3 way and does what its run's final.json says."""

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import DDPG

import playground_env
from sb3_imagine import ImagineDDPG
from sb3_imagine.evaluation import success_rates

PRETRAINED = Path(__file__).resolve().parent.parent / "pretrained"
MAX_BYTES = 10 * 2**20


def test_the_shipped_agent_is_small_and_carries_its_run_files():
    assert (PRETRAINED / "imagine.zip").stat().st_size <= MAX_BYTES
    args, final = json.loads((PRETRAINED / "args.json").read_text()), json.loads((PRETRAINED / "final.json").read_text())
    assert args["total_episodes"] == final["episodes"]
    assert set(final["sr"]) >= {"train", "test"}


def test_the_shipped_agent_loads_and_succeeds_on_its_best_goals():
    env_fn = lambda: gym.make("Playground-v1")  # noqa: E731
    model = ImagineDDPG.load(PRETRAINED / "imagine.zip", env=None, device="cpu")
    per_goal = json.loads((PRETRAINED / "final.json").read_text())["sr_per_goal"]
    per_goal = {goal: rate for goal, rate in per_goal.items() if goal in playground_env.TRAIN_GOALS}
    # Its best go goals and its best grasp goals, on scenes its final evaluation never saw (another seed).
    ranked = sorted(per_goal, key=lambda goal: (-per_goal[goal], goal))
    best = [goal for goal in ranked if goal.startswith("go ")][:2] + [goal for goal in ranked if goal.startswith("grasp ")][:3]
    rates = success_rates(model, env_fn, best, n_episodes=6, seed=12_345)
    assert np.mean(list(rates.values())) >= 0.6, rates


def test_sb3_s_ddpg_load_of_the_shipped_agent_says_to_load_it_with_imagine_ddpg():
    for env in (None, gym.make("Playground-v1")):
        with pytest.raises(ValueError, match=r"saved by sb3_imagine's ImagineDDPG: load it with ImagineDDPG\.load\(path\)"):
            DDPG.load(PRETRAINED / "imagine.zip", env=env, device="cpu")
