"""The 2020 release's agent imported (sb3_imagine.release): the same actions as its raw tensors give, and its success.

The release's files live beside the checkout, in ../shared/reference/imagine-2020-release/; where they are absent the
fidelity tests are skipped, and say so.
"""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
import torch.nn.functional as F

import playground_env
from playground_env.objects import OBJECT_TYPES
from sb3_imagine.evaluation import evaluate_agent
from sb3_imagine.goals import GoalRepertoire
from sb3_imagine.release import ACTOR_SHAPES, REWARD_SHAPES, import_release, read_release, slot_order, word_order

RELEASE = Path(__file__).parents[1].parent / "shared" / "reference" / "imagine-2020-release"
POLICY, REWARD = RELEASE / "policy_160.pkl", RELEASE / "reward_func_checkpoint_160"
needs_release = pytest.mark.skipif(
    not (POLICY.is_file() and REWARD.is_file()),
    reason=f"the 2020 release's policy_160.pkl and reward_func_checkpoint_160 are not in {RELEASE}",
)


@pytest.fixture(scope="module")
def model():
    env = gym.make("Playground-v1")
    yield import_release(POLICY, REWARD, env, buffer_size=1, seed=0, device="cpu")
    env.close()


@pytest.fixture(scope="module")
def raw():
    """The release's tensors as its files hold them."""
    policy = th.load(POLICY, weights_only=False)
    return policy[4], th.load(REWARD, weights_only=False)


def scenes(n_goals=40, n_steps=12, seed=0):
    """Observations of scenes set up for train and test goals, after some random steps: (n, 240) states, (n, 4) ids."""
    rng = np.random.default_rng(seed)
    env = playground_env.PlaygroundEnv()
    goals = rng.choice([*playground_env.TRAIN_GOALS, *playground_env.TEST_GOALS], n_goals, replace=False)
    states, ids = [], []
    for index, goal in enumerate(goals):
        obs, _ = env.reset(seed=index, options={"goal": str(goal)})
        for _ in range(n_steps):
            obs, *_ = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
        states.append(obs["observation"])
        ids.append(obs["desired_goal"])
    return th.as_tensor(np.array(states)), th.as_tensor(np.array(ids))


def release_inputs(states, ids):
    """The release's view of our states and goals: types one-hot in alphabetical order, words 'pad' + alphabetical."""
    alphabetical = sorted(OBJECT_TYPES)
    to_release = [alphabetical.index(name) for name in OBJECT_TYPES]
    release_states = states.clone()
    # Each object's one-hot opens its block, in o_t (from 3) and in o_t - o_0 (from 123).
    for start in [3 + 39 * i for i in range(3)] + [123 + 39 * i for i in range(3)]:
        release_states[:, [start + i for i in to_release]] = states[:, start : start + 32]
    words = sorted(playground_env.VOCABULARY[1:])
    release_ids = th.tensor(
        [[0 if i == 0 else 1 + words.index(playground_env.VOCABULARY[i]) for i in row] for row in ids.tolist()]
    )
    # Padding is the all-zero word, as the release's one-hot encoder writes it.
    one_hot = F.one_hot(release_ids, 51).float() * (release_ids > 0).unsqueeze(-1)
    return release_states, one_hot


def release_embedding(reward, one_hot):
    lstm = th.nn.LSTM(51, 100, batch_first=True)
    lstm.load_state_dict({k.removeprefix("lstm."): v for k, v in reward.items() if k.startswith("lstm.")})
    with th.no_grad():
        return lstm(one_hot)[0][:, -1]


def release_slots(states):
    """(n, 240) -> (n, 3, 84): [body, Δbody, object_i, Δobject_i], written out with plain indexing."""
    body = th.cat([states[:, 0:3], states[:, 120:123]], dim=1)
    objects = [
        th.cat([body, states[:, 3 + 39 * i : 42 + 39 * i], states[:, 123 + 39 * i : 162 + 39 * i]], dim=1) for i in range(3)
    ]
    return th.stack(objects, dim=1)


def linear(x, state, name):
    return x @ state[f"{name}.weight"].T + state[f"{name}.bias"]


@needs_release
def test_the_imported_actor_acts_as_the_release_s_tensors_compute(model, raw):
    actor, reward = raw
    states, ids = scenes()
    release_states, one_hot = release_inputs(states, ids)
    embedding = release_embedding(reward, one_hot)
    gate = th.sigmoid(linear(embedding, actor, "fc_cast.fc_layers.0")).unsqueeze(1)
    hidden = F.relu(linear(release_slots(release_states) * gate, actor, "fc_actor.fc_layers.0"))
    summed = F.relu(linear(hidden, actor, "fc_actor.fc_layers.1")).sum(dim=1)
    expected = th.tanh(linear(F.relu(linear(summed, actor, "fc_pi.fc_layers.0")), actor, "fc_pi.fc_layers.1"))
    with th.no_grad():
        found = model.policy.actor({"observation": states, "desired_goal": ids})
        target = model.policy.actor_target({"observation": states, "desired_goal": ids})
    th.testing.assert_close(found, expected, rtol=0, atol=1e-5)
    th.testing.assert_close(target, found, rtol=0, atol=0)


@needs_release
def test_the_imported_reward_scores_objects_as_the_release_s_tensors_compute(model, raw):
    _, reward = raw
    states, ids = scenes(seed=1)
    release_states, one_hot = release_inputs(states, ids)
    embedding = release_embedding(reward, one_hot)
    gate = th.sigmoid(linear(embedding, reward, "fc_cast.fc_layers.0")).unsqueeze(1)
    hidden = F.relu(linear(release_slots(release_states) * gate, reward, "fc_reward.fc_layers.0"))
    expected = th.sigmoid(linear(hidden, reward, "fc_reward.fc_layers.1")).squeeze(-1)  # (n, 3) per-object scores
    network = model.policy.reward_network
    with th.no_grad():
        ours = network.object_mlp(network._objects(states) * network.cast(network.embed(ids)).unsqueeze(1)).squeeze(-1)
    th.testing.assert_close(ours, expected, rtol=0, atol=1e-5)
    for ours_name, release_name in (("net.0", "fc1"), ("net.2", "fc2"), ("net.4", "fc3")):
        assert th.equal(network.or_net.state_dict()[f"{ours_name}.weight"], reward[f"or_model.{release_name}.weight"])


@needs_release
def test_the_imported_agent_reaches_train_goals_and_its_reward_agrees_with_the_oracle(model):
    train = playground_env.TRAIN_GOALS
    sample = [*train[:9], *train[9:145:8], *train[145::3]]  # the 9 go goals, 17 grasp goals, 16 grow goals
    evaluation = evaluate_agent(
        model,
        lambda: gym.make("Playground-v1"),
        {"train": sample},
        n_episodes=1,
        seed=1,
        reward_sets=["train"],
        vocabulary=playground_env.VOCABULARY,
    )
    assert evaluation.sr["train"] >= 0.95
    assert evaluation.reward["train"].f1 >= 0.98
    assert GoalRepertoire.of(model).known_goals == list(train)
    assert model.release_import["critic"].startswith("fresh")


@needs_release
def test_the_saved_model_loads_with_the_release_s_weights_and_record(model, tmp_path):
    from sb3_imagine import ImagineDDPG

    model.save(tmp_path / "release.zip")
    loaded = ImagineDDPG.load(tmp_path / "release.zip", device="cpu", buffer_size=1)
    for name, value in model.policy.state_dict().items():
        assert th.equal(value, loaded.policy.state_dict()[name]), name
    assert loaded.release_import == model.release_import
    assert GoalRepertoire.of(loaded).known_goals == list(playground_env.TRAIN_GOALS)


def test_orders_are_mapped_by_name():
    assert word_order(["<pad>", "b", "c", "a"]).tolist() == [0, 2, 3, 1]
    # Body (2 + 2), then an object block of 3 features, the first 2 of which are types named "z" and "a".
    assert slot_order(["z", "a"], body_features=2, object_features=3).tolist() == [0, 1, 2, 3, 5, 4, 6, 8, 7, 9]
    with pytest.raises(ValueError, match="distinct"):
        slot_order(["a", "a"], 2, 3)


def fake_release(tmp_path, actor=None, reward=None, normalisers=None):
    actor = {name: th.zeros(shape) for name, shape in ACTOR_SHAPES.items()} if actor is None else actor
    reward = {name: th.zeros(shape) for name, shape in REWARD_SHAPES.items()} if reward is None else reward
    normalisers = normalisers or [np.zeros(240), np.ones(240), np.zeros(100), np.ones(100)]
    th.save([*normalisers, actor], tmp_path / "policy.pkl")
    th.save(reward, tmp_path / "reward")
    return tmp_path / "policy.pkl", tmp_path / "reward"


def test_files_of_another_layout_are_refused_with_what_differs(tmp_path):
    read_release(*fake_release(tmp_path))  # the expected layout reads
    renamed = {name.replace("fc_pi", "fc_head"): th.zeros(shape) for name, shape in ACTOR_SHAPES.items()}
    with pytest.raises(ValueError, match=r"missing tensors \['fc_pi.fc_layers.0.bias"):
        read_release(*fake_release(tmp_path, actor=renamed))
    reshaped = {name: th.zeros(shape) for name, shape in REWARD_SHAPES.items()} | {"lstm.weight_ih_l0": th.zeros(400, 52)}
    with pytest.raises(ValueError, match=r"lstm.weight_ih_l0 is \(400, 52\), expected \(400, 51\)"):
        read_release(*fake_release(tmp_path, reward=reshaped))
    with pytest.raises(ValueError, match="o_std is not all 1"):
        read_release(*fake_release(tmp_path, normalisers=[np.zeros(240), np.full(240, 2.0), np.zeros(100), np.ones(100)]))
    th.save({"actor": {}}, tmp_path / "dict.pkl")
    with pytest.raises(ValueError, match="expected a list"):
        read_release(tmp_path / "dict.pkl", tmp_path / "reward")
    with pytest.raises(FileNotFoundError, match="no release policy file"):
        read_release(tmp_path / "absent.pkl", tmp_path / "reward")


@needs_release
@pytest.mark.parametrize("layer_norm", [True, False], ids=["layer_norm", "paper_critic"])
def test_the_script_gives_the_fresh_critic_the_layer_norm_asked_for(import_script, tmp_path, layer_norm):
    from sb3_imagine import ImagineDDPG

    script = import_script("import_release")
    flag = [] if layer_norm else ["--no-critic-layer-norm"]
    path = script.main(
        script.tyro.cli(script.Args, args=[str(POLICY), str(REWARD), "--model-zip", str(tmp_path / "r.zip"), *flag])
    )
    loaded = ImagineDDPG.load(path, device="cpu", buffer_size=1)
    assert loaded.policy.critic_layer_norm == layer_norm
    norms = [module for module in loaded.critic.modules() if isinstance(module, th.nn.LayerNorm)]
    assert bool(norms) == layer_norm
