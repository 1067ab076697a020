import copy
import re
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium.wrappers import FlattenObservation
from runs import REMOVED_AT_TODAYS_VALUES, saved_with, with_saved_data
from stable_baselines3 import DDPG
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import playground_env  # noqa: F401 (registers Playground-v1 for the subprocess workers)
from playground_env import TEST_GOALS, TRAIN_GOALS, PlaygroundEnv
from sb3_imagine import ImagineDDPG, ImagineReplayBuffer, LearnedRewardCallback, removed
from sb3_imagine.checkpoint import save_atomically
from sb3_imagine.ddpg import bf16_is_fast
from sb3_imagine.evaluation import success_rates
from sb3_imagine.play import play, run_episode_ends
from sb3_imagine.reward.trainer import RewardFitConfig

SENTENCES = [*TRAIN_GOALS, *TEST_GOALS]
PRETRAINED = Path(__file__).resolve().parents[1] / "pretrained"
SMALL = {"buffer_size": 20_000, "batch_size": 32, "gradient_steps": 5}
FAST_REWARD = RewardFitConfig(n_batches_per_epoch=5, max_epochs=2, batch_size=64)


class NoisyOracle(gym.Wrapper):
    """Replaces all the oracle says by noise from a generator of its own: the four channels through which an agent
    could learn from the env's judgement instead of the social partner's words (the step reward, ``is_success``,
    ``oracle_descriptions`` and ``compute_reward``)."""

    def __init__(self, env):
        super().__init__(env)
        self.noise = np.random.default_rng(12345)

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        info = {**info, "is_success": bool(self.noise.random() < 0.5)}
        if "oracle_descriptions" in info:
            info["oracle_descriptions"] = list(self.noise.choice(SENTENCES, size=5, replace=False))
        return obs, float(self.noise.normal()), terminated, truncated, info

    def compute_reward(self, achieved_goal, desired_goal, info):
        # (..., state_dim) -> (...,) rewards in {-1, 0}
        return -self.noise.integers(0, 2, size=np.shape(achieved_goal)[:-1]).astype(float)


def small_run(n_episodes=16, seed=0, wrapper=None, vec_env_cls=DummyVecEnv, imagination="cgh", goal_chooser=None, **kwargs):
    env = make_vec_env("playground_env:Playground-v1", n_envs=2, seed=seed, wrapper_class=wrapper, vec_env_cls=vec_env_cls)
    model = ImagineDDPG("ImaginePolicy", env, seed=seed, **{**SMALL, **kwargs})
    callback = LearnedRewardCallback(
        imagination=imagination,
        imagination_onset=4,
        first_reward_update=6,
        reward_update_freq=6,
        reward_fit=FAST_REWARD,
        goal_chooser=goal_chooser,
    )
    model.learn(n_episodes * 50, callback=callback)
    return model, callback


def parameters(model):
    return {name: value.detach().clone() for name, value in model.policy.state_dict().items()}


@pytest.mark.parametrize("vec_env_cls", [DummyVecEnv, SubprocVecEnv], ids=["dummy", "subproc"])
def test_short_training_run_completes(vec_env_cls):
    model, callback = small_run(n_episodes=60, vec_env_cls=vec_env_cls)  # 3,000 env steps
    try:
        assert callback.n_episodes == 60 and model._n_updates == 5 * 15
        assert len(callback.known_goals) > 3 and callback.imagined_goals
        assert callback.last_reward_metrics is not None
        pools = model.get_env().get_attr("goal_pool")
        assert all(set(pool) == set(callback.known_goals + callback.imagined_goals) for pool in pools)
        assert isinstance(model.replay_buffer, ImagineReplayBuffer) and model.replay_buffer.size() == 60 * 50
    finally:
        model.get_env().close()


def test_same_seed_same_run_and_the_oracle_is_never_read():
    first, _ = small_run(seed=3)
    again, _ = small_run(seed=3)
    noisy, _ = small_run(seed=3, wrapper=NoisyOracle)  # learned rewards: the agent hears only the partner's words
    subprocesses, _ = small_run(seed=3, vec_env_cls=SubprocVecEnv)
    subprocesses.get_env().close()
    reference = parameters(first)
    for other in (again, noisy, subprocesses):
        for name, value in parameters(other).items():
            assert th.equal(value, reference[name]), name
    different, _ = small_run(seed=4)
    assert any(not th.equal(value, reference[name]) for name, value in parameters(different).items())
    # The noise does reach an agent that asks the oracle (reward_source="oracle", through compute_reward).
    oracle = {"imagination": None, "replay_buffer_kwargs": {"reward_source": "oracle"}}
    honest, _ = small_run(seed=3, **oracle)
    fooled, _ = small_run(seed=3, wrapper=NoisyOracle, **oracle)
    assert any(not th.equal(value, parameters(honest)[name]) for name, value in parameters(fooled).items())


def test_rl_updates_leave_the_language_encoder_alone():
    env = make_vec_env("playground_env:Playground-v1", n_envs=2, seed=0)
    model = ImagineDDPG("ImaginePolicy", env, seed=0, **SMALL)
    callback = LearnedRewardCallback(imagination=None, first_reward_update=10**6)
    encoder = model.policy.reward_network.encoder
    before = {k: v.clone() for k, v in encoder.state_dict().items()}
    actor_before = model.actor.net.head[0].weight.clone()
    model.learn(8 * 50, callback=callback)
    assert model._n_updates > 0
    assert all(th.equal(before[k], v) for k, v in encoder.state_dict().items())
    assert all(p.grad is None for p in encoder.parameters())
    assert not th.equal(actor_before, model.actor.net.head[0].weight)


def test_one_polyak_update_per_round():
    env = make_vec_env("playground_env:Playground-v1", n_envs=2, seed=0)
    model = ImagineDDPG("ImaginePolicy", env, seed=0, **SMALL)
    model.learn(4 * 50, callback=LearnedRewardCallback(imagination=None, first_reward_update=10**6))
    target_before = model.critic_target.q_networks[0].head[0].weight.clone()
    model.train(gradient_steps=7, batch_size=32)
    online = model.critic.q_networks[0].head[0].weight
    th.testing.assert_close(model.critic_target.q_networks[0].head[0].weight, 0.95 * target_before + 0.05 * online)


def test_critic_warmup_steps_train_the_critic_alone_until_they_are_spent():
    env = make_vec_env("playground_env:Playground-v1", n_envs=2, seed=0)
    model = ImagineDDPG("ImaginePolicy", env, seed=0, critic_warmup_steps=13, **SMALL)
    actor, critic = parameters(model), model.critic.q_networks[0].head[0].weight.clone()
    model.learn(4 * 50, callback=LearnedRewardCallback(imagination=None, first_reward_update=10**6))
    assert model._n_updates == 5
    model.train(gradient_steps=8, batch_size=32)  # up to the 13th step: still the critic only
    assert all(th.equal(value, parameters(model)[name]) for name, value in actor.items() if name.startswith("actor."))
    assert not th.equal(critic, model.critic.q_networks[0].head[0].weight)
    model.train(gradient_steps=1, batch_size=32)
    assert not th.equal(actor["actor.net.head.0.weight"], model.actor.net.head[0].weight)


def test_the_critic_target_follows_every_warm_up_step():
    env = make_vec_env("playground_env:Playground-v1", n_envs=2, seed=0)
    model = ImagineDDPG("ImaginePolicy", env, seed=0, critic_warmup_steps=8, **SMALL)
    model.learn(2 * 50, callback=LearnedRewardCallback(imagination=None, first_reward_update=10**6))
    actor_target = {name: value.clone() for name, value in model.actor_target.state_dict().items()}
    assert model._n_updates == 5
    for _ in range(3):
        target_before = model.critic_target.q_networks[0].head[0].weight.clone()
        model.train(gradient_steps=1, batch_size=32)  # a warm-up step: the target follows it at once
        online = model.critic.q_networks[0].head[0].weight
        th.testing.assert_close(model.critic_target.q_networks[0].head[0].weight, 0.95 * target_before + 0.05 * online)
    assert all(th.equal(value, model.actor_target.state_dict()[name]) for name, value in actor_target.items())
    target_before = model.critic_target.q_networks[0].head[0].weight.clone()
    model.train(gradient_steps=2, batch_size=32)  # past the warm-up: one target update a round again
    online = model.critic.q_networks[0].head[0].weight
    th.testing.assert_close(model.critic_target.q_networks[0].head[0].weight, 0.95 * target_before + 0.05 * online)
    for bad in (-1, 2.5, True):
        with pytest.raises(ValueError, match="critic_warmup_steps"):
            ImagineDDPG("ImaginePolicy", env, critic_warmup_steps=bad, **SMALL)


def test_the_actor_can_learn_at_a_rate_of_its_own():
    env = make_vec_env("playground_env:Playground-v1", n_envs=2, seed=0)
    model = ImagineDDPG("ImaginePolicy", env, seed=0, actor_learning_rate=1e-5, **SMALL)
    model.learn(4 * 50, callback=LearnedRewardCallback(imagination=None, first_reward_update=10**6))
    assert [group["lr"] for group in model.actor.optimizer.param_groups] == [1e-5]
    assert [group["lr"] for group in model.critic.optimizer.param_groups] == [1e-3]
    for bad in (0.0, -1e-4):
        with pytest.raises(ValueError, match="actor_learning_rate"):
            ImagineDDPG("ImaginePolicy", env, actor_learning_rate=bad, **SMALL)


def test_exploration_modes():
    env = make_vec_env("playground_env:Playground-v1", n_envs=4, seed=0)
    model = ImagineDDPG("ImaginePolicy", env, seed=0, random_action_prob=0.0, noise_std=0.0, **SMALL)
    model._last_obs = env.reset()
    greedy, _ = model.predict(model._last_obs, deterministic=True)
    np.testing.assert_allclose(model._sample_action(0, n_envs=4)[0], greedy, atol=1e-6)
    model.noise_std = 0.2
    noisy = np.stack([model._sample_action(0, n_envs=4)[0] for _ in range(200)])
    assert np.std(noisy - greedy, axis=0).mean() == pytest.approx(0.2, abs=0.05)
    model._noise_free_round = True
    np.testing.assert_allclose(model._sample_action(0, n_envs=4)[0], greedy, atol=1e-6)
    model._noise_free_round, model.noise_std, model.random_action_prob = False, 0.0, 1.0
    random = np.stack([model._sample_action(0, n_envs=4)[0] for _ in range(200)])
    assert np.abs(random.mean()) < 0.1 and random.min() < -0.9 and random.max() > 0.9


def test_save_and_load_keep_actions_and_goals(tmp_path):
    model, callback = small_run()
    obs, _ = PlaygroundEnv().reset(seed=0, options={"goal": "grasp any animal"})
    path = save_atomically(model, tmp_path / "imagine")
    assert path.exists() and not list(tmp_path.glob(".*"))
    loaded = ImagineDDPG.load(path, env=make_vec_env("playground_env:Playground-v1", n_envs=2, seed=0))
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    assert loaded.imagine_state["known_goals"] == callback.known_goals
    assert loaded.imagine_state["imagined_goals"] == callback.imagined_goals
    for name, value in loaded.policy.state_dict().items():
        assert th.equal(value, model.policy.state_dict()[name]), name
    # A new callback on the loaded model takes the repertoire back and keeps training.
    resumed = LearnedRewardCallback(imagination="cgh", imagination_onset=4, first_reward_update=10**6)
    loaded.learn(4 * 50, callback=resumed, reset_num_timesteps=False)  # one round: 2 episodes per env
    assert resumed.known_goals[: len(callback.known_goals)] == callback.known_goals
    assert resumed.n_episodes == callback.n_episodes + 4
    assert copy.deepcopy(loaded.load_with) is loaded.load_with


def test_a_model_loads_without_an_env_to_act_and_takes_one_later(tmp_path):
    # What SB3's load(path) and rl_zoo3's enjoy do: no env, and buffer_size=1.
    model, _ = small_run(n_episodes=8, imagination=None)
    obs, _ = PlaygroundEnv().reset(seed=0, options={"goal": "grasp any animal"})
    path = save_atomically(model, tmp_path / "imagine")
    loaded = ImagineDDPG.load(path, buffer_size=1)
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    assert loaded.get_env() is None and loaded.replay_buffer.env is None
    loaded.set_env(make_vec_env("playground_env:Playground-v1", n_envs=2, seed=0))
    assert loaded.replay_buffer.env is loaded.get_env()  # the oracle reward source reads it


@pytest.mark.parametrize("given", ["nope.zip", "nope"], ids=["with-suffix", "without-suffix"])
def test_loading_a_missing_model_names_the_path_as_given(tmp_path, given):
    with pytest.raises(FileNotFoundError, match=re.escape(f"no saved model at '{tmp_path / given}'")) as error:
        ImagineDDPG.load(tmp_path / given)
    assert ".zip.zip" not in str(error.value)
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "model.zip").touch()
    with pytest.raises(IsADirectoryError, match=re.escape("is a folder, not a saved model (it holds a model.zip: pass that)")):
        ImagineDDPG.load(tmp_path / "run")


PLAIN_LOAD = re.escape("saved by sb3_imagine's ImagineDDPG: load it with ImagineDDPG.load(path)")


def test_plain_ddpg_load_of_an_imagine_model_says_to_load_it_with_imagine_ddpg(tmp_path):
    model, _ = small_run(n_episodes=8, imagination=None)
    path = save_atomically(model, tmp_path / "imagine")
    for env in (None, make_vec_env("playground_env:Playground-v1", n_envs=2, seed=0)):  # with an env, it built a DDPG
        with pytest.raises(ValueError, match=PLAIN_LOAD):
            DDPG.load(path, env=env)
    assert isinstance(ImagineDDPG.load(path), ImagineDDPG)
    # A plain DDPG with IMAGINE's policy and buffer is SB3's own: DDPG.load loads it.
    plain = DDPG("ImaginePolicy", model.get_env(), replay_buffer_class=ImagineReplayBuffer, buffer_size=1000)
    plain.save(tmp_path / "plain")
    assert type(DDPG.load(tmp_path / "plain", env=model.get_env())) is DDPG


def test_a_model_saved_with_options_that_left_the_package_loads_without_them(tmp_path):
    model, _ = small_run(n_episodes=8, imagination=None)
    path = save_atomically(model, tmp_path / "imagine")
    obs, _ = PlaygroundEnv().reset(seed=0, options={"goal": "grasp any animal"})
    env = make_vec_env("playground_env:Playground-v1", n_envs=2, seed=0)
    # At the values that are the package's behaviour now: dropped, without a word.
    older = with_saved_data(path, tmp_path / "older.zip", saved_with(REMOVED_AT_TODAYS_VALUES))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        loaded = ImagineDDPG.load(older, env=env)
    assert not any(hasattr(loaded, name) for name in removed.MODEL_ATTRIBUTES)
    assert not set(loaded.replay_buffer_kwargs) & set(removed.BUFFER_KWARGS)
    assert not set(loaded.policy_kwargs) & set(removed.POLICY_KWARGS)
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    loaded.learn(4 * 50, callback=LearnedRewardCallback(imagination=None, first_reward_update=10**6))
    # Trained with other values: it acts as trained, and says that it trains on without them.
    trained = with_saved_data(path, tmp_path / "trained.zip", saved_with({"future_fraction": 0.25, "imitation_weight": 1.0}))
    left = f"imitation_weight=1.0, future_fraction=0.25, which left sb3_imagine \\(commit {removed.COMMIT}"
    with pytest.warns(UserWarning, match=left):
        loaded = ImagineDDPG.load(trained, env=env)
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])


def test_one_critic_is_trained_and_twin_critics_are_refused_with_the_commit_that_has_them(tmp_path):
    env = make_vec_env("playground_env:Playground-v1", n_envs=2, seed=0)
    twin = f"not policy_kwargs' n_critics=2: twin critics left the package \\(commit {removed.COMMIT}"
    with pytest.raises(ValueError, match=twin):
        ImagineDDPG("ImaginePolicy", env, policy_kwargs={"n_critics": 2}, **SMALL)
    model = ImagineDDPG("ImaginePolicy", env, seed=0, **SMALL)
    assert model.policy.critic.n_critics == 1
    path = save_atomically(model, tmp_path / "imagine")
    trained_with_twins = with_saved_data(path, tmp_path / "twins.zip", lambda data: data["policy_kwargs"].update(n_critics=2))
    with pytest.raises(ValueError, match=twin):
        ImagineDDPG.load(trained_with_twins, env=env)


@pytest.mark.parametrize("name", ["imagine.zip", "imagine_2020_release.zip"])
def test_the_committed_models_load_without_the_options_that_left_the_package(name):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = ImagineDDPG.load(PRETRAINED / name, device="cpu")
    assert not any(hasattr(model, attribute) for attribute in removed.MODEL_ATTRIBUTES)
    assert not set(model.policy_kwargs) & set(removed.POLICY_KWARGS)
    assert not set(model.replay_buffer_kwargs) & set(removed.BUFFER_KWARGS)


def test_oracle_reward_source_trains_without_a_reward_fit():
    model, _ = small_run(replay_buffer_kwargs={"reward_source": "oracle"}, imagination=None)
    assert model._n_updates == 20 and model.replay_buffer.last_stats.n_candidates > 0


def test_plain_ddpg_trains_with_the_imagine_pieces():
    env = make_vec_env("playground_env:Playground-v1", n_envs=2, seed=0)
    model = DDPG(
        "ImaginePolicy",
        env,
        replay_buffer_class=ImagineReplayBuffer,
        train_freq=(100, "step"),
        gradient_steps=5,
        batch_size=32,
        buffer_size=20_000,
        learning_starts=0,
        seed=0,
    )
    callback = LearnedRewardCallback(imagination=None, first_reward_update=4, reward_fit=FAST_REWARD)
    model.learn(8 * 50, callback=callback)
    assert model._n_updates == 10 and callback.last_reward_metrics is not None


def test_play_runs_an_episode_on_a_sentence():
    model, _ = small_run(n_episodes=4, imagination=None)
    episode = play(model, PlaygroundEnv(render_mode="rgb_array"), "grasp red cat", seed=0)
    assert episode.goal == "grasp red cat" and len(episode.actions) == 50
    assert len(episode.frames) == 51 and episode.frames[0].ndim == 3
    assert len(episode.observations) == 51
    assert "descriptions" in episode.final_info and isinstance(episode.success, bool)
    again = play(model, PlaygroundEnv(), "grasp red cat", seed=0)
    np.testing.assert_array_equal(np.stack(again.actions), np.stack(episode.actions))
    with pytest.raises(ValueError, match="unknown word"):
        play(model, PlaygroundEnv(), "grasp red unicorn")


def test_success_rates_are_judged_by_the_env():
    model, _ = small_run(n_episodes=4, imagination=None)
    rates = success_rates(model, PlaygroundEnv, ["go center", "grow red plant"], n_episodes=3)
    assert set(rates) == {"go center", "grow red plant"} and all(0.0 <= r <= 1.0 for r in rates.values())
    ends = run_episode_ends(model, PlaygroundEnv, ["go center"] * 3, [0, 1, 2], n_parallel=2)
    assert len(ends) == 3 and all("oracle_descriptions" in end.info for end in ends)


def test_mixed_precision_resolves_per_device_and_bad_values_are_refused():
    env = make_vec_env("playground_env:Playground-v1", n_envs=2, seed=0)
    assert not ImagineDDPG("ImaginePolicy", env, mixed_precision="fp32", **SMALL).use_bf16
    assert ImagineDDPG("ImaginePolicy", env, mixed_precision="bf16", **SMALL).use_bf16
    auto = ImagineDDPG("ImaginePolicy", env, **SMALL)
    assert auto.use_bf16 == bf16_is_fast(auto.device)
    with pytest.raises(ValueError, match="mixed_precision"):
        ImagineDDPG("ImaginePolicy", env, mixed_precision="fp16", **SMALL)


def test_fp32_updates_are_deterministic_and_differ_from_bf16():
    first, _ = small_run(n_episodes=8, seed=5, mixed_precision="fp32")
    again, _ = small_run(n_episodes=8, seed=5, mixed_precision="fp32")
    bf16, _ = small_run(n_episodes=8, seed=5, mixed_precision="bf16")
    reference = parameters(first)
    assert all(th.equal(value, reference[name]) for name, value in parameters(again).items())
    assert any(not th.equal(value, reference[name]) for name, value in parameters(bf16).items())


@pytest.mark.skipif(not th.cuda.is_available(), reason="needs a CUDA GPU")
def test_the_loop_runs_on_the_gpu():
    model, callback = small_run(n_episodes=16, seed=0, device="cuda")
    buffer = model.replay_buffer
    assert isinstance(buffer, ImagineReplayBuffer) and buffer.varying.is_cuda and buffer.decisions.bits.is_cuda
    batch = buffer.sample(64)
    assert batch.observations["observation"].is_cuda and batch.rewards.is_cuda
    assert next(model.policy.reward_network.parameters()).is_cuda and callback.last_reward_metrics is not None


def test_sb3_arguments_and_a_non_goal_env_get_clear_answers():
    env = make_vec_env("playground_env:Playground-v1", n_envs=2, seed=0)
    model = ImagineDDPG("ImaginePolicy", env, stats_window_size=10, **SMALL)
    assert model._stats_window_size == 10
    from stable_baselines3.common.noise import NormalActionNoise

    with pytest.raises(ValueError, match="action_noise is not used"):
        ImagineDDPG("ImaginePolicy", env, action_noise=NormalActionNoise(np.zeros(3), np.ones(3)), **SMALL)
    with pytest.raises(ValueError, match=r"needs a goal env.*got Box of shape"):
        ImagineDDPG("ImaginePolicy", make_vec_env("Pendulum-v1", n_envs=1), **SMALL)


@pytest.mark.parametrize(
    "make_env",
    [
        lambda: FlattenObservation(gym.make("Playground-v1")),
        lambda: make_vec_env("playground_env:Playground-v1", n_envs=2, wrapper_class=FlattenObservation),
    ],
    ids=["env", "vec-env"],
)
def test_a_flattened_playground_is_named(make_env):
    with pytest.raises(
        ValueError, match=r"flattened into a Box of shape \(684,\) by gymnasium.s FlattenObservation wrapper: remove it"
    ):
        ImagineDDPG("ImaginePolicy", make_env(), **SMALL)


@pytest.mark.parametrize("options", [{"goal_encoder": "own"}, {"normalize_goals": True}], ids=["own-encoders", "standardised"])
def test_a_model_whose_networks_were_built_with_an_option_that_left_is_refused_with_its_commit(tmp_path, options):
    model, _ = small_run(n_episodes=8, imagination=None)
    path = with_saved_data(save_atomically(model, tmp_path / "imagine"), tmp_path / "older.zip", saved_with(options))
    [(name, value)] = options.items()
    built = (
        f"saved with {name}={value!r}, which sb3_imagine no longer builds: load it with the package at commit {removed.COMMIT}"
    )
    with pytest.raises(ValueError, match=re.escape(built)):
        ImagineDDPG.load(path)


def test_the_critic_is_normalised_by_default_and_older_models_load_as_saved(tmp_path):
    env = make_vec_env("playground_env:Playground-v1", n_envs=2, seed=0)

    def layer_norms(model):
        return sum(isinstance(module, th.nn.LayerNorm) for module in model.policy.critic.modules())

    model = ImagineDDPG("ImaginePolicy", env, **SMALL)
    assert model.policy.critic_layer_norm is True and layer_norms(model) > 0
    model.save(tmp_path / "normalised")
    assert ImagineDDPG.load(tmp_path / "normalised", env=env).policy.critic_layer_norm is True
    # ImaginePolicy's own default, so plain DDPG builds it too; the paper's critic is asked for explicitly.
    assert DDPG("ImaginePolicy", env, batch_size=32).policy.critic_layer_norm is True
    paper = ImagineDDPG("ImaginePolicy", env, policy_kwargs={"critic_layer_norm": False}, **SMALL)
    assert layer_norms(paper) == 0
    # A model saved before the default existed has no such key: it loads without the layer norm, weights intact.
    del paper.policy_kwargs["critic_layer_norm"]
    paper.save(tmp_path / "older")
    loaded = ImagineDDPG.load(tmp_path / "older", env=env)
    assert loaded.policy.critic_layer_norm is False
    for name, value in loaded.policy.state_dict().items():
        assert th.equal(value, paper.policy.state_dict()[name]), name
    with (tmp_path / "older.zip").open("rb") as file:  # from a file object, which is read from where it stood
        assert ImagineDDPG.load(file, env=env).policy.critic_layer_norm is False
