"""scripts/probe_critic.py: the critic trained alone on a fixed replay, then followed by the actor."""

import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure

from sb3_imagine import ImagineDDPG, LearnedRewardCallback
from sb3_imagine.checkpoint import load_checkpoint_model, save_checkpoint


@pytest.fixture(scope="module")
def probe_critic(import_script):
    return import_script("probe_critic")


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    env = make_vec_env("playground_env:Playground-v1", n_envs=2, seed=0)
    model = ImagineDDPG("ImaginePolicy", env, seed=0, buffer_size=20_000, batch_size=32, gradient_steps=5)
    model.learn(4 * 50, callback=LearnedRewardCallback(imagination=None, first_reward_update=10**6))
    return save_checkpoint(model, tmp_path_factory.mktemp("run") / "model_4_episodes")


def weights(module):
    return {name: value.clone() for name, value in module.state_dict().items()}


@pytest.mark.parametrize("target_every_step", [False, True], ids=["paper_target", "every_step"])
def test_the_critic_learns_alone_and_its_target_follows_as_asked(probe_critic, checkpoint, target_every_step):
    model = load_checkpoint_model(checkpoint, make_vec_env("playground_env:Playground-v1", n_envs=2), "cpu")
    model.set_logger(configure(None, []))
    actor, actor_target, critic = weights(model.actor), weights(model.actor_target), weights(model.critic_target)
    target_before = model.critic_target.q_networks[0].head[0].weight.clone()
    probe_critic.fit_critic(model, rounds=1, target_every_step=target_every_step)
    assert all(th.equal(value, model.actor.state_dict()[name]) for name, value in actor.items())
    # The warm-up's rule leaves the actor's target too; the paper's once-a-round update moves it towards the actor.
    same_actor_target = all(th.equal(value, model.actor_target.state_dict()[name]) for name, value in actor_target.items())
    assert same_actor_target == target_every_step
    assert not th.equal(critic["q_networks.0.head.0.weight"], model.critic_target.q_networks[0].head[0].weight)
    once = 0.95 * target_before + 0.05 * model.critic.q_networks[0].head[0].weight
    # One polyak step a round lands exactly on `once`; fifty steps, one after each update, do not.
    assert th.allclose(model.critic_target.q_networks[0].head[0].weight, once) != target_every_step
    model.train(gradient_steps=1, batch_size=32)  # then the actor follows the critic
    assert not th.equal(actor["net.head.0.weight"], model.actor.net.head[0].weight)


def test_the_probe_reads_the_critic_on_the_replay(probe_critic, checkpoint):
    model = load_checkpoint_model(checkpoint, make_vec_env("playground_env:Playground-v1", n_envs=2), "cpu")
    line = probe_critic.probe(model, batch_size=64)
    for name in ("Q(pi)", "Q(pi/2)", "Q(0)", "Q(stored)", "Q(random)", "cos(dQ/da, move)", "mean move^2"):
        assert name in line
