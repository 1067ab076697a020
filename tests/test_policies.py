import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import DDPG, TD3
from stable_baselines3.common.utils import ConstantSchedule

import sb3_imagine
from playground_env import PlaygroundEnv
from playground_env.objects import BODY_FEATURES, N_OBJECTS, OBJECT_FEATURES, OBS_FEATURES
from sb3_imagine.policies import ImaginePolicy, ObjectSlots
from sb3_imagine.torch_layers import split_objects


def make_policy(architecture="modular", n_critics=1, seed=0, **kwargs):
    th.manual_seed(seed)
    env = PlaygroundEnv()
    return ImaginePolicy(
        env.observation_space,
        env.action_space,
        ConstantSchedule(1e-3),
        architecture=architecture,
        n_critics=n_critics,
        **kwargs,
    )


def random_obs(batch=16, seed=0):
    rng = np.random.default_rng(seed)
    return {
        "observation": th.as_tensor(rng.normal(size=(batch, 240)), dtype=th.float32),
        "desired_goal": th.as_tensor(rng.integers(0, 51, size=(batch, 4))),
    }


def permute_objects(states: th.Tensor, order: list[int]) -> th.Tensor:
    """Reorder the object blocks of o_t and of o_t - o_0 alike."""
    out = states.clone()
    for half in (0, OBS_FEATURES):
        for new, old in enumerate(order):
            start_new = half + BODY_FEATURES + new * OBJECT_FEATURES
            start_old = half + BODY_FEATURES + old * OBJECT_FEATURES
            out[:, start_new : start_new + OBJECT_FEATURES] = states[:, start_old : start_old + OBJECT_FEATURES]
    return out


def test_alias_is_registered_for_ddpg_without_touching_td3():
    assert DDPG.policy_aliases["ImaginePolicy"] is ImaginePolicy
    # ImagineDDPG declares it as a class attribute of its own, SB3's way, with DDPG's other aliases.
    assert vars(sb3_imagine.ImagineDDPG)["policy_aliases"]["ImaginePolicy"] is ImaginePolicy
    assert set(TD3.policy_aliases) < set(sb3_imagine.ImagineDDPG.policy_aliases)
    assert "ImaginePolicy" not in TD3.policy_aliases
    assert TD3.policy_aliases is not DDPG.policy_aliases
    # Importing again keeps a single registration.
    import importlib

    importlib.reload(sb3_imagine)
    assert DDPG.policy_aliases["ImaginePolicy"].__name__ == "ImaginePolicy"
    assert "ImaginePolicy" not in TD3.policy_aliases


def test_ddpg_builds_the_policy_from_its_alias():
    model = DDPG("ImaginePolicy", PlaygroundEnv(), buffer_size=1_000, seed=0)
    assert isinstance(model.policy, ImaginePolicy)
    assert model.policy.critic.n_critics == 1
    td3 = TD3(ImaginePolicy, PlaygroundEnv(), buffer_size=1_000, seed=0)
    assert td3.policy.critic.n_critics == 2
    obs, _ = PlaygroundEnv().reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (3,) and np.all(np.abs(action) <= 1)


@pytest.mark.parametrize("order", [[1, 0, 2], [2, 1, 0], [1, 2, 0]], ids=str)
def test_modular_actor_and_critic_are_invariant_to_object_order(order):
    policy = make_policy(n_critics=2)
    obs = random_obs()
    permuted = {**obs, "observation": permute_objects(obs["observation"], order)}
    actions = th.rand(16, 3) * 2 - 1
    with th.no_grad():
        th.testing.assert_close(policy.actor(obs), policy.actor(permuted), rtol=1e-5, atol=1e-5)
        for q, q_permuted in zip(policy.critic(obs, actions), policy.critic(permuted, actions), strict=True):
            th.testing.assert_close(q, q_permuted, rtol=1e-5, atol=1e-5)


def test_flat_actor_is_not_invariant_to_object_order():
    policy = make_policy("flat")
    obs = random_obs()
    permuted = {**obs, "observation": permute_objects(obs["observation"], [1, 0, 2])}
    with th.no_grad():
        assert not th.allclose(policy.actor(obs), policy.actor(permuted))
    assert policy.actor.net.gate.linear.out_features == 240
    assert policy.critic.q_networks[0].gate.linear.out_features == 243


def test_reference_layer_sizes():
    policy = make_policy()
    actor, critic = policy.actor.net, policy.critic.q_networks[0]
    assert [m.out_features for m in actor.encoder if isinstance(m, th.nn.Linear)] == [256, 252]
    assert [m.out_features for m in actor.head if isinstance(m, th.nn.Linear)] == [256, 3]
    assert actor.gate.linear.out_features == 84
    assert [m.out_features for m in critic.encoder if isinstance(m, th.nn.Linear)] == [256, 261]
    assert critic.gate.linear.in_features == 100 and critic.gate.linear.out_features == 87


def test_critic_gates_object_and_action_features_per_object():
    policy = make_policy()
    critic = policy.critic.q_networks[0]
    obs = random_obs()
    actions_a, actions_b = th.zeros(16, 3), th.ones(16, 3)
    with th.no_grad():
        assert not th.allclose(policy.critic.q1_forward(obs, actions_a), policy.critic.q1_forward(obs, actions_b))
        # Close the gates of the 3 action features of every slot: Q no longer sees the action.
        critic.gate.linear.weight[84:] = 0.0
        critic.gate.linear.bias[84:] = -1e4
        th.testing.assert_close(policy.critic.q1_forward(obs, actions_a), policy.critic.q1_forward(obs, actions_b))


def test_the_policy_reads_the_reward_encoder_and_keeps_it_out_of_actor_and_critic():
    policy = make_policy()
    encoder = policy.reward_network.encoder
    assert policy.actor.goal_embedder.encoder is encoder and policy.critic.goal_embedder.encoder is encoder
    encoder_params = {id(p) for p in encoder.parameters()}
    for module in (policy.actor, policy.critic, policy.actor_target, policy.critic_target):
        assert not encoder_params & {id(p) for p in module.parameters()}
    for optimizer in (policy.actor.optimizer, policy.critic.optimizer):
        assert not encoder_params & {id(p) for group in optimizer.param_groups for p in group["params"]}
    # The policy's state dict carries the encoder (once, under the reward network), so model.save keeps it.
    assert any(key.startswith("reward_network.encoder.") for key in policy.state_dict())


def test_goal_embeddings_carry_no_gradient_and_follow_encoder_changes():
    policy = make_policy()
    obs = random_obs()
    loss = policy.actor(obs).sum() + policy.critic.q1_forward(obs, th.zeros(16, 3)).sum()
    loss.backward()
    assert all(p.grad is None for p in policy.reward_network.encoder.parameters())
    before = policy.actor(obs).detach()
    with th.no_grad():
        for p in policy.reward_network.encoder.parameters():
            p.add_(0.5)
    # Same tensor object: the cached embedding hides in-place edits until the reward network's version moves.
    th.testing.assert_close(before, policy.actor(obs).detach())
    policy.reward_network.bump_version()
    assert not th.allclose(before, policy.actor(obs))


def test_loading_reward_weights_refreshes_the_policy_goal_embeddings():
    policy, other = make_policy(), make_policy(seed=1)
    obs = random_obs()
    before = policy.actor(obs).detach()
    policy.reward_network.load_state_dict(other.reward_network.state_dict())
    assert not th.allclose(before, policy.actor(obs))


@pytest.mark.parametrize("architecture", ["modular", "flat"])
def test_critic_layer_norm_normalises_every_hidden_layer_of_the_critic_only(architecture):
    policy = make_policy(architecture)  # the default
    plain = make_policy(architecture, critic_layer_norm=False)  # the paper's critic
    critic = policy.critic.q_networks[0]
    norms = [m for m in critic.modules() if isinstance(m, th.nn.LayerNorm)]
    hidden = [m for m in plain.critic.q_networks[0].modules() if isinstance(m, th.nn.Linear)][1:-1]  # not gate, output
    assert len(norms) == len(hidden) and [n.normalized_shape[0] for n in norms] == [h.out_features for h in hidden]
    assert not any(isinstance(m, th.nn.LayerNorm) for m in (*policy.actor.modules(), *plain.critic.modules()))
    # Each hidden layer's pre-activations reach its ReLU standardised, whatever the input's scale.
    seen = []
    handles = [n.register_forward_hook(lambda module, args, out: seen.append(out)) for n in norms]
    obs = random_obs()
    obs["observation"] = 50.0 * obs["observation"]
    (q,) = policy.critic(obs, th.zeros(16, 3))
    for handle in handles:
        handle.remove()
    assert q.shape == (16, 1) and len(seen) == len(norms)
    assert all(x.std(dim=-1, unbiased=False).mean().item() == pytest.approx(1.0, abs=1e-3) for x in seen)
    assert policy._get_constructor_parameters()["critic_layer_norm"] is True
    assert plain._get_constructor_parameters()["critic_layer_norm"] is False


def test_bad_observation_space_is_rejected():
    box = spaces.Box(-1, 1, (240,))
    with pytest.raises(ValueError, match="goal-env Dict"):
        ImaginePolicy(box, spaces.Box(-1, 1, (3,)), ConstantSchedule(1e-3))
    with pytest.raises(ValueError, match="architecture"):
        env = PlaygroundEnv()
        ImaginePolicy(env.observation_space, env.action_space, ConstantSchedule(1e-3), architecture="deep")


def test_constructor_parameters_round_trip():
    policy = make_policy("flat", n_critics=2)
    params = policy._get_constructor_parameters()
    assert params["architecture"] == "flat" and params["n_critics"] == 2 and params["n_objects"] == N_OBJECTS
    rebuilt = ImaginePolicy(**params)
    rebuilt.load_state_dict(policy.state_dict())
    obs = random_obs()
    with th.no_grad():
        th.testing.assert_close(rebuilt.actor(obs), policy.actor(obs))


def test_object_slots_are_cut_once_per_batch_and_follow_in_place_edits():
    slots = ObjectSlots(n_objects=3, body_features=3)
    states = random_obs()["observation"]
    first = slots(states)
    assert slots(states) is first
    th.testing.assert_close(first, split_objects(states, 3, 3))
    states.add_(1.0)
    th.testing.assert_close(slots(states), split_objects(states, 3, 3))


@pytest.mark.parametrize(
    ("where", "value", "message"),
    [
        ("observation", np.nan, "NaN or infinite"),
        ("observation", np.inf, "NaN or infinite"),
        ("desired_goal", 0.5, "must be whole numbers"),
        ("desired_goal", 10_000, "outside the vocabulary"),
    ],
    ids=["nan-state", "inf-state", "fractional-goal-id", "goal-id-past-vocabulary"],
)
def test_predict_refuses_what_the_networks_cannot_read(where, value, message):
    policy = make_policy()
    obs, _ = PlaygroundEnv().reset(seed=0)
    assert np.all(np.isfinite(policy.predict(obs, deterministic=True)[0]))
    bad = {key: np.array(array, dtype=np.float64) for key, array in obs.items()}
    bad[where][1] = value if where == "observation" else bad[where][1] + value
    with pytest.raises(ValueError, match=message):
        policy.predict(bad, deterministic=True)
