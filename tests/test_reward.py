import copy
import dataclasses
import io
import pickle

import numpy as np
import pytest
import torch as th
from hypothesis import given, settings
from hypothesis import strategies as st

import playground_env
from playground_env.expert import expert_action
from playground_env.grammar import VOCABULARY_SIZE, encode_goal, holds
from playground_env.objects import (
    BODY_FEATURES,
    HELD_INDEX,
    N_OBJECTS,
    OBJECT_FEATURES,
    OBS_FEATURES,
    SIZE_INDEX,
    STATE_FEATURES,
    sample_object,
)
from sb3_imagine.metrics import ClassificationMetrics, macro_f1, per_goal_metrics
from sb3_imagine.reward.memory import RewardMemory
from sb3_imagine.reward.network import RewardNetwork, binary_reward
from sb3_imagine.reward.trainer import RewardFitConfig, RewardTrainer

GOALS = ("grasp red cat", "grasp any dog", "grasp any blue thing", "grow any cactus", "go left", "grasp any animal")
TYPES = ("cat", "dog", "cactus", "door")


def encode(goals) -> np.ndarray:
    return np.stack([encode_goal(goal) for goal in goals])


def predict(net: RewardNetwork, states: np.ndarray) -> np.ndarray:
    """R's probabilities on every (state, goal of GOALS) pair."""
    return net.predict(th.as_tensor(states, dtype=th.float32), th.as_tensor(encode(GOALS))).numpy()


def network(seed: int = 0) -> RewardNetwork:
    th.manual_seed(seed)
    return RewardNetwork(VOCABULARY_SIZE)


def playground_states(n_states: int, seed: int) -> np.ndarray:
    """Final states with the Playground layout: cats, dogs, cacti and doors, often one held, sometimes one grown."""
    rng = np.random.default_rng(seed)
    states = np.zeros((n_states, STATE_FEATURES), dtype=np.float32)
    for state in states:
        initial = np.zeros(OBS_FEATURES)
        initial[:2] = rng.uniform(-1, 1, size=2)
        initial[2] = -1.0
        for i in range(N_OBJECTS):
            obj = sample_object(rng, object_type=TYPES[rng.integers(len(TYPES))])
            obj.position = rng.uniform(-1, 1, size=2)
            start = BODY_FEATURES + i * OBJECT_FEATURES
            initial[start : start + OBJECT_FEATURES] = obj.features()
        final = initial.copy()
        final[:2] = rng.uniform(-1, 1, size=2)
        if rng.random() < 0.6:
            held = BODY_FEATURES + rng.integers(N_OBJECTS) * OBJECT_FEATURES
            final[2], final[held + HELD_INDEX] = 1.0, 1.0
        if rng.random() < 0.3:
            final[BODY_FEATURES + rng.integers(N_OBJECTS) * OBJECT_FEATURES + SIZE_INDEX] += 0.04
        state[:OBS_FEATURES], state[OBS_FEATURES:] = final, final - initial
    return states


def oracle_labels(states: np.ndarray, goals=GOALS) -> np.ndarray:
    """(n_states, n_goals) bool: which goals hold, from the Playground's oracle."""
    return np.stack([holds(states, [goal] * len(states)) for goal in goals], axis=1)


def filled_memory(states: np.ndarray, goals=GOALS) -> RewardMemory:
    memory = RewardMemory()
    for state, row in zip(states, oracle_labels(states, goals), strict=True):
        memory.add(state, [goal for goal, true in zip(goals, row, strict=True) if true])
    return memory


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    # Tiny batches: a second thread only adds synchronisation, which is ruinous on a busy shared machine.
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


@pytest.fixture(scope="module")
def train_states() -> np.ndarray:
    return playground_states(1_000, seed=0)


def small_fit(**fields) -> RewardFitConfig:
    """The release's fit, small (the tests' fits measure the trainer, not the agent's recipe)."""
    small = {"batch_size": 128, "n_batches_per_epoch": 5, "max_epochs": 2, "n_held_out": 100}
    return dataclasses.replace(RewardFitConfig.release(), **{**small, **fields})


def small_trainer(memory: RewardMemory, seed: int = 0, **fields) -> RewardTrainer:
    return RewardTrainer(network(seed), memory, encode, small_fit(**fields), seed)


def weights(net: th.nn.Module) -> dict[str, th.Tensor]:
    return {name: value.clone() for name, value in net.state_dict().items()}


def assert_same_weights(first: dict[str, th.Tensor], second: dict[str, th.Tensor]) -> None:
    assert first.keys() == second.keys()
    for name in first:
        th.testing.assert_close(first[name], second[name], rtol=0, atol=0, msg=name)


# ---------------------------------------------------------------------------------------------------
# Network
# ---------------------------------------------------------------------------------------------------
def test_network_shapes() -> None:
    net = network()
    states, ids = th.randn(9, STATE_FEATURES), th.as_tensor(encode(GOALS[:5]))
    embeddings = net.embed(ids)
    assert embeddings.shape == (5, 100)
    assert net(states[:5], ids).shape == (5,)
    assert net.score(states[:5], embeddings).shape == (5,)
    probabilities = net.pairwise(states, embeddings)
    assert probabilities.shape == (9, 5)
    assert th.all((probabilities > 0) & (probabilities < 1))


def test_pairwise_equals_forward_on_every_pair() -> None:
    net = network(1)
    states, ids = th.randn(32, STATE_FEATURES), th.randint(0, VOCABULARY_SIZE, (7, 4))
    pairwise = net.pairwise(states, net.embed(ids))
    loop = th.stack([net(states, ids[j].expand(len(states), 4)) for j in range(len(ids))], dim=1)
    th.testing.assert_close(pairwise, loop, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize(("chunk_size", "goal_chunk_size"), [(5, 3), (64, 16), (7, 40), (1, 1)])
def test_pairwise_scores_every_pair_whatever_the_chunks(chunk_size: int, goal_chunk_size: int) -> None:
    """Chunks of states and goals (ragged at the ends included) cover every pair once: the same probabilities as
    one pass over all of them."""
    net = network(2)
    states, ids = th.randn(23, STATE_FEATURES), th.randint(0, VOCABULARY_SIZE, (37, 4))
    embeddings = net.embed(ids).detach()
    whole = net.pairwise(states, embeddings, chunk_size=len(states), goal_chunk_size=len(ids))
    chunked = net.pairwise(states, embeddings, chunk_size=chunk_size, goal_chunk_size=goal_chunk_size)
    th.testing.assert_close(chunked, whole, rtol=1e-6, atol=1e-7)
    assert net.pairwise(states[:0], embeddings).shape == (0, len(ids))


def playground_episodes(n_episodes: int, n_steps: int, seed: int) -> th.Tensor:
    """(n_episodes, n_steps + 1, 240) states of real Playground-v1 episodes played by the scripted expert on the env's
    goals (objects get grasped, carried and grown after the first steps)."""
    env = playground_env.PlaygroundEnv()
    rng = np.random.default_rng(seed)
    episodes = []
    for episode in range(n_episodes):
        observation, _ = env.reset(seed=seed + episode)
        rows = [observation["observation"]]
        for _ in range(n_steps):
            observation = env.step(expert_action(observation["observation"], env.goal) + rng.normal(0, 0.1, size=3))[0]
            rows.append(observation["observation"])
        episodes.append(np.stack(rows))
    return th.as_tensor(np.stack(episodes), dtype=th.float32)


@pytest.mark.parametrize(("chunk_size", "goal_chunk_size"), [(4, 32), (3, 5), (1, 1), (10, 40)])
def test_pairwise_episodes_equals_pairwise_on_real_episodes(chunk_size: int, goal_chunk_size: int) -> None:
    """Scoring by episode (the first layer's steady part once per episode) gives pairwise's probabilities on every
    state of every episode, whatever the chunks (ragged at the ends included)."""
    net = network(3)
    episodes, ids = playground_episodes(5, 30, seed=0), th.randint(0, VOCABULARY_SIZE, (37, 4))
    embeddings = net.embed(ids).detach()
    with th.no_grad():
        by_episode = net.pairwise_episodes(episodes, embeddings, chunk_size=chunk_size, goal_chunk_size=goal_chunk_size)
        flat = net.pairwise(episodes.reshape(-1, STATE_FEATURES), embeddings)
    assert by_episode.shape == (5, 31, 37)
    th.testing.assert_close(by_episode.reshape(-1, 37), flat, rtol=1e-5, atol=1e-6)
    with th.no_grad():
        th.testing.assert_close(
            net.predict_episodes(episodes, ids), net.pairwise_episodes(episodes, embeddings), rtol=0, atol=0
        )


def test_pairwise_episodes_multiplies_only_what_changes_and_stays_right_when_everything_does() -> None:
    net = network(4)
    episodes = playground_episodes(3, 20, seed=1)
    objects = net._objects(episodes.reshape(-1, STATE_FEATURES)).view(3, 21, N_OBJECTS, -1)
    changing = (objects != objects[:, :1]).flatten(0, 2).any(dim=0)
    # Playground-v1: the body's position and grasp, the objects' positions, size and grasp, and their changes
    assert 6 <= int(changing.sum()) <= 14
    # Random states: every input changes, and the scores still match.
    noisy, ids = th.randn(4, 9, STATE_FEATURES), th.randint(0, VOCABULARY_SIZE, (6, 4))
    embeddings = net.embed(ids).detach()
    with th.no_grad():
        th.testing.assert_close(
            net.pairwise_episodes(noisy, embeddings).reshape(-1, 6),
            net.pairwise(noisy.reshape(-1, STATE_FEATURES), embeddings),
        )
    with pytest.raises(ValueError, match="episodes must have shape"):
        net.pairwise_episodes(noisy[0], embeddings)


def permute_objects(states: th.Tensor, order: list[int]) -> th.Tensor:
    """Reorder the object blocks of o_t and of o_t - o_0 alike."""
    halves = []
    for half in (states[:, :OBS_FEATURES], states[:, OBS_FEATURES:]):
        objects = half[:, BODY_FEATURES:].reshape(len(states), N_OBJECTS, OBJECT_FEATURES)
        halves += [half[:, :BODY_FEATURES], objects[:, order].reshape(len(states), -1)]
    return th.cat(halves, dim=1)


@settings(max_examples=12, deadline=None)
@given(order=st.permutations(range(N_OBJECTS)), seed=st.integers(0, 2**16))
def test_reward_is_invariant_to_the_order_of_objects(order: list[int], seed: int) -> None:
    net = network(seed % 5)
    states = th.as_tensor(playground_states(16, seed))
    embeddings = net.embed(th.as_tensor(encode(GOALS)))
    th.testing.assert_close(net.pairwise(permute_objects(states, order), embeddings), net.pairwise(states, embeddings))


def test_only_the_or_is_frozen() -> None:
    net = network()
    frozen = {name for name, param in net.named_parameters() if not param.requires_grad}
    assert frozen == {name for name, _ in net.or_net.named_parameters(prefix="or_net")}
    trainer = RewardTrainer(net, RewardMemory(), encode, RewardFitConfig())
    optimised = {id(param) for group in trainer.optimizer.param_groups for param in group["params"]}
    assert optimised == {id(param) for param in net.parameters() if param.requires_grad}
    assert not optimised & {id(param) for param in net.or_net.parameters()}


def test_state_dict_round_trip_restores_outputs() -> None:
    source, target = network(0), network(1)
    states, ids = th.randn(20, STATE_FEATURES), th.randint(0, VOCABULARY_SIZE, (20, 4))
    assert not th.allclose(source(states, ids), target(states, ids))
    target.load_state_dict(source.state_dict())
    th.testing.assert_close(target(states, ids), source(states, ids), rtol=0, atol=0)


@pytest.mark.slow
def test_other_object_counts_train_their_own_or() -> None:
    th.manual_seed(0)
    net = RewardNetwork(VOCABULARY_SIZE, n_objects=2)
    assert net.state_dict()["or_net.net.0.weight"].shape == (16, 2)
    assert net(th.randn(5, 2 * (3 + 2 * 39)), th.as_tensor(encode(GOALS[:5]))).shape == (5,)


def test_binary_reward() -> None:
    rewards = binary_reward(th.tensor([0.01, 0.5, 0.51, 0.99]))
    th.testing.assert_close(rewards, th.tensor([-1.0, -1.0, 0.0, 0.0]))


def test_network_rejects_states_of_the_wrong_size() -> None:
    net = network()
    with pytest.raises(ValueError, match=r"states must have shape \(batch, 240\)"):
        net.pairwise(th.zeros(3, 120), th.zeros(2, 100))


# ---------------------------------------------------------------------------------------------------
# Memory
# ---------------------------------------------------------------------------------------------------
def state(value: float) -> np.ndarray:
    return np.full(STATE_FEATURES, value, dtype=np.float32)


def test_memory_evicts_the_oldest_state_with_its_labels() -> None:
    memory = RewardMemory(capacity=3)
    memory.add(state(0), ["go left"])
    for value in (1, 2, 3, 4):
        memory.add(state(value), ["go right"])
    assert len(memory) == 3
    assert sorted(memory.states[:, 0]) == [2, 3, 4]
    assert memory.positive_ids("go left").size == 0, "the evicted state took its label with it"
    assert sorted(memory.positive_states("go right")[:, 0]) == [2, 3, 4]
    np.testing.assert_array_equal(memory.states[memory.recent_ids(3), 0], [2, 3, 4])
    np.testing.assert_array_equal(memory.states[memory.recent_ids(2), 0], [3, 4])


def test_exhaustive_mode_infers_negatives_from_silence_including_later_goals() -> None:
    memory = RewardMemory()
    memory.add(state(0), ["go left"])
    memory.add(state(1), ["go right", "grasp any cat"])
    memory.add(state(2), [])
    assert memory.known_goals == ("go left", "go right", "grasp any cat")
    # Rows: states; columns: goals in discovery order. "go right" came after state 0: still a negative there.
    np.testing.assert_array_equal(memory.labels, [[1, -1, -1], [-1, 1, 1], [-1, -1, -1]])
    np.testing.assert_array_equal(memory.negative_states("go left")[:, 0], [1, 2])


def test_explicit_negatives_label_only_what_was_said() -> None:
    memory = RewardMemory()
    memory.add(state(0), ["go left"], negatives=["grasp red cat"])
    memory.add(state(1), [])  # exhaustive: nothing known holds
    memory.add(state(2), ["go top"], negatives=[])
    np.testing.assert_array_equal(memory.labels, [[1, -1, 0], [-1, -1, -1], [0, 0, 1]])
    assert memory.known_goals == ("go left", "grasp red cat", "go top")


def test_memory_grows_past_its_first_allocation() -> None:
    memory = RewardMemory(capacity=3_000)
    for i in range(2_500):
        memory.add(state(i), [f"goal {i % 70}"])
    assert len(memory) == 2_500 and len(memory.known_goals) == 70
    np.testing.assert_array_equal(memory.positive_states("goal 3")[:, 0], np.arange(3, 2_500, 70))
    assert memory.labels[2_499].tolist().count(1) == 1


def test_memory_pickles() -> None:
    memory = RewardMemory(capacity=4)
    for i in range(6):
        memory.add(state(i), [f"goal {i % 2}"], negatives=None if i % 3 else ["go left"])
    restored = pickle.loads(pickle.dumps(memory))
    assert restored.known_goals == memory.known_goals
    np.testing.assert_array_equal(restored.labels, memory.labels)
    np.testing.assert_array_equal(restored.states, memory.states)
    restored.add(state(9), ["goal 7"])
    memory.add(state(9), ["goal 7"])
    np.testing.assert_array_equal(restored.labels, memory.labels)


@pytest.mark.parametrize(
    ("positives", "negatives", "match"),
    [
        ("go left", None, "wrap it in a list"),
        (["go left"], ["go left"], "both positive and negative"),
        ([""], None, "non-empty"),
    ],
    ids=["string", "overlap", "empty-goal"],
)
def test_memory_rejects_bad_labels(positives, negatives, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        RewardMemory().add(state(0), positives, negatives)


def test_memory_rejects_bad_states_and_goals() -> None:
    memory = RewardMemory()
    memory.add(state(0), ["go left"])
    with pytest.raises(ValueError, match=r"shape \(240,\)"):
        memory.add(np.zeros(120), ["go left"])
    with pytest.raises(ValueError, match="unknown goal 'go right'"):
        memory.positive_ids("go right")


# ---------------------------------------------------------------------------------------------------
# Metrics
# ---------------------------------------------------------------------------------------------------
def test_macro_metrics_by_hand() -> None:
    # goal 0: tp 1, fp 1, fn 1 -> P 1/2, R 1/2, F1 1/2; goal 1: tp 2, fp 1 -> P 2/3, R 1, F1 4/5; goal 2: no positive
    predictions = np.array([[1, 1, 1], [1, 1, 0], [0, 0, 1], [1, 1, 1]], dtype=bool)
    labels = np.array([[1, 1, -1], [-1, 1, -1], [1, 0, 0], [0, -1, -1]], dtype=np.int8)
    f1, precision, recall = per_goal_metrics(predictions, labels)
    np.testing.assert_allclose(f1, [0.5, 0.8, np.nan])
    np.testing.assert_allclose(precision, [0.5, 2 / 3, np.nan])
    np.testing.assert_allclose(recall, [0.5, 1.0, np.nan])
    assert macro_f1(predictions, labels) == pytest.approx((0.65, 7 / 12, 0.75))


def test_macro_metrics_without_positives_are_nan() -> None:
    assert np.isnan(macro_f1(np.ones((3, 2), dtype=bool), -np.ones((3, 2), dtype=np.int8))).all()


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**16))
def test_macro_f1_ignores_unlabelled_cells(seed: int) -> None:
    rng = np.random.default_rng(seed)
    labels = rng.integers(-1, 2, size=(20, 4)).astype(np.int8)
    labels[0] = 1
    predictions = rng.random((20, 4)) < 0.5
    flipped = np.where(labels == 0, ~predictions, predictions)
    assert macro_f1(flipped, labels) == macro_f1(predictions, labels)
    assert macro_f1(labels == 1, labels) == (1.0, 1.0, 1.0)
    assert 0.0 <= macro_f1(predictions, labels).f1 <= 1.0


def test_metrics_reject_bad_labels() -> None:
    with pytest.raises(ValueError, match=r"labels must be \+1, -1 or 0"):
        macro_f1(np.zeros((2, 2), dtype=bool), np.full((2, 2), 2))


# ---------------------------------------------------------------------------------------------------
# Training
# ---------------------------------------------------------------------------------------------------
def test_training_learns_playground_goals(train_states: np.ndarray) -> None:
    memory = filled_memory(train_states)
    trainer = small_trainer(memory, n_batches_per_epoch=40, max_epochs=12, patience=4)
    or_weights = weights(trainer.network.or_net)
    metrics = trainer.fit()
    assert metrics.f1 >= 0.9, metrics
    assert metrics.n_goals == len(GOALS) and metrics.n_states == len(train_states) - 100
    assert 1 <= metrics.n_epochs <= 12
    assert_same_weights(weights(trainer.network.or_net), or_weights)
    # Fresh states, scored against the oracle.
    test_states = playground_states(400, seed=1)
    predictions = predict(trainer.network, test_states) > 0.5
    labels = np.where(oracle_labels(test_states), 1, -1).astype(np.int8)
    assert macro_f1(predictions, labels).f1 >= 0.85


def test_fit_is_deterministic_for_a_seed(train_states: np.ndarray) -> None:
    memory = filled_memory(train_states[:300])
    first, second = small_trainer(memory), small_trainer(memory)
    assert first.fit()[:6] == second.fit()[:6]
    assert_same_weights(weights(first.network), weights(second.network))


def test_fit_is_deterministic_on_two_threads(train_states: np.ndarray) -> None:
    # With two threads, the gradient of an indexing (index_put_ with accumulate) adds the rows of repeated goals in a
    # racing order: two fits of 3 batches differed in every one of 3 tries before the fit gathered with index_select.
    memory = filled_memory(train_states[:300])
    th.set_num_threads(2)
    try:
        fits = [small_trainer(memory, batch_size=512, n_batches_per_epoch=3, max_epochs=1) for _ in range(2)]
        for trainer in fits:
            trainer.fit()
    finally:
        th.set_num_threads(1)
    assert_same_weights(weights(fits[0].network), weights(fits[1].network))


def test_trainer_state_round_trip_continues_identically(train_states: np.ndarray) -> None:
    memory = filled_memory(train_states[:300])
    original = small_trainer(memory)
    original.fit()
    buffer = io.BytesIO()
    th.save(original.state_dict(), buffer)
    buffer.seek(0)
    restored = small_trainer(memory, seed=1)  # other weights and generator, all overwritten by the load
    restored.load_state_dict(th.load(buffer, weights_only=True))
    test_states = playground_states(50, seed=2)
    np.testing.assert_array_equal(predict(restored.network, test_states), predict(original.network, test_states))
    # The optimiser and the sampling generator came along: the next fits match too.
    assert restored.fit()[:6] == original.fit()[:6]
    assert_same_weights(weights(restored.network), weights(original.network))


def test_zero_weight_decay_is_plain_adam_and_decay_shrinks_the_trained_weights(train_states: np.ndarray) -> None:
    memory = filled_memory(train_states[:300])
    adam, no_decay, decay = small_trainer(memory), small_trainer(memory), small_trainer(memory, weight_decay=50.0)
    adam.optimizer = th.optim.Adam([p for p in adam.network.parameters() if p.requires_grad], lr=adam.config.learning_rate)
    or_weights = weights(decay.network.or_net)
    for trainer in (adam, no_decay, decay):
        trainer.fit()
    assert_same_weights(weights(no_decay.network), weights(adam.network))

    def trained_norm(trainer: RewardTrainer) -> float:
        return float(th.linalg.vector_norm(th.cat([p.flatten() for p in trainer.network.parameters() if p.requires_grad])))

    assert trained_norm(decay) < 0.8 * trained_norm(no_decay)  # (1 - 1e-3 * 50) ** 10 = 0.6
    assert_same_weights(weights(decay.network.or_net), or_weights)


@pytest.mark.parametrize("lr_drops", [0, 1, 2])
def test_each_lr_drop_meets_a_plateau_at_a_tenth_of_the_learning_rate(
    train_states: np.ndarray, lr_drops: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A learning rate too small to change any prediction: every epoch after the first is a plateau.
    trainer = small_trainer(
        filled_memory(train_states[:300]), learning_rate=1e-9, patience=1, max_epochs=10, lr_drops=lr_drops
    )
    epoch_lrs, evaluate = [], trainer._evaluate

    def evaluate_and_record(*args):
        epoch_lrs.append(trainer.optimizer.param_groups[0]["lr"])
        return evaluate(*args)

    monkeypatch.setattr(trainer, "_evaluate", evaluate_and_record)
    metrics = trainer.fit()
    assert metrics.n_epochs == 2 + lr_drops
    np.testing.assert_allclose(epoch_lrs, [1e-9, 1e-9] + [1e-9 / 10**k for k in range(1, lr_drops + 1)], rtol=1e-12)
    assert trainer.optimizer.param_groups[0]["lr"] == 1e-9, "the next fit starts at the learning rate again"


def test_a_gain_below_min_improvement_is_a_plateau(train_states: np.ndarray) -> None:
    memory = filled_memory(train_states[:300])
    settings = {"learning_rate": 3e-3, "patience": 2, "lr_drops": 0, "n_batches_per_epoch": 10}
    # Any gain counts: held-out F1 rises on this data for more than the first epoch, so the fit goes on past 3 epochs.
    assert small_trainer(copy.deepcopy(memory), max_epochs=12, **settings).fit().n_epochs > 3
    # No gain can reach 0.99 after the first epoch: it is the best, and the fit ends after `patience` more, with its weights.
    strict = small_trainer(copy.deepcopy(memory), max_epochs=12, min_improvement=0.99, **settings)
    assert strict.fit().n_epochs == 3
    first_epoch = small_trainer(copy.deepcopy(memory), max_epochs=1, **settings)
    first_epoch.fit()
    assert_same_weights(weights(strict.network), weights(first_epoch.network))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"weight_decay": -0.1}, r"non-negative, got -0.1 and 0$"),
        ({"lr_drops": -1}, r"non-negative, got 0.0 and -1$"),
        ({"learning_rate": 0.0}, r"learning_rate must be positive, got 0.0$"),
        ({"learning_rate": float("nan")}, r"learning_rate must be positive, got nan$"),
        ({"min_improvement": -0.01}, r"min_improvement must lie in \[0, 1\), got -0.01$"),
        ({"min_improvement": 1.0}, r"min_improvement must lie in \[0, 1\), got 1.0$"),
        ({"held_out": "oldest"}, r"unknown held_out 'oldest'; choose one of \('recent', 'spread'\)"),
    ],
)
def test_fit_config_rejects_bad_optimiser_settings(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(RewardFitConfig.release(), **kwargs)


@pytest.mark.parametrize(
    ("recipe", "expected"),
    [
        ("agent", RewardFitConfig()),
        ("release", RewardFitConfig.release()),
        ("paper", RewardFitConfig.paper()),
        ("paper:max_epochs=30", dataclasses.replace(RewardFitConfig.paper(), max_epochs=30)),
        ("agent:n_batches_per_epoch=4,min_improvement=0.01", RewardFitConfig(n_batches_per_epoch=4, min_improvement=0.01)),
    ],
    ids=["agent", "release", "paper", "paper-capped", "agent-two-fields"],
)
def test_a_recipe_names_its_fit_with_the_fields_it_replaces(recipe: str, expected: RewardFitConfig) -> None:
    assert RewardFitConfig.of(recipe) == expected
    assert RewardFitConfig.of("release") == RewardFitConfig(learning_rate=1e-3, weight_decay=0.0, lr_drops=0)


@pytest.mark.parametrize(
    ("recipe", "match"),
    [
        ("papr", r"unknown reward-fit recipe 'papr' in 'papr'; choose one of agent, release, paper"),
        ("agent:patiance=5", r"'patiance=5' in 'agent:patiance=5' is not FIELD=VALUE with a field of batch_size, "),
        ("agent:patience", r"'patience' in 'agent:patience' is not FIELD=VALUE"),
        ("agent:patience=2.5", r"patience takes an integer, got '2.5' in 'agent:patience=2.5'"),
        ("agent:patience=0", r"patience must be >= 1"),
    ],
    ids=["recipe", "field", "no-value", "type", "range"],
)
def test_a_bad_recipe_is_refused_naming_what_is_known(recipe: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        RewardFitConfig.of(recipe)


def test_held_out_states_and_one_sided_goals_are_not_trained() -> None:
    memory = RewardMemory()
    for i in range(10):
        memory.add(state(i), ["go left"] if i % 2 else ["go right"])
    memory.add(state(10), ["go left", "grasp any cat"])  # the newest state: held out (11 // 5 = 2 of them)
    metrics = small_trainer(memory, max_epochs=1).fit()
    assert metrics.n_states == 9
    assert metrics.n_goals == 2, "'grasp any cat' has a positive only in the held-out set"


def test_a_spread_held_out_set_is_drawn_over_the_whole_memory() -> None:
    """'grasp any cat' holds only in the 20 newest states: held out whole with "recent", so never trained on; with
    "spread" the 20 held-out states are drawn over the memory and the cat's states are trained on."""
    memory = RewardMemory()
    for i in range(80):
        memory.add(state(i), ["go left"] if i % 2 else ["go right"])
    for i in range(80, 100):
        memory.add(state(i), ["go left", "grasp any cat"])
    recent = small_trainer(memory, max_epochs=1, n_held_out=20).fit()
    spread = small_trainer(memory, max_epochs=1, n_held_out=20, held_out="spread").fit()
    assert recent.n_states == spread.n_states == 80
    assert (recent.n_goals, spread.n_goals) == (2, 3)


def test_fit_without_trainable_goals_trains_nothing() -> None:
    memory = RewardMemory()
    for i in range(10):
        memory.add(state(i), ["go left"])
    trainer = small_trainer(memory)
    before = weights(trainer.network)
    metrics = trainer.fit()
    assert metrics.n_epochs == 0 and np.isnan(metrics.f1)
    assert_same_weights(weights(trainer.network), before)
    with pytest.raises(ValueError, match="memory is empty"):
        small_trainer(RewardMemory()).fit()


def test_predict_scores_states_by_goals_in_batches_without_gradient() -> None:
    net = network()
    states, goal_ids = th.as_tensor(playground_states(70, seed=3)), th.as_tensor(encode(GOALS))
    with th.no_grad():
        expected = net.pairwise(states, net.embed(goal_ids))
    whole = net.predict(states, goal_ids)
    assert whole.shape == (70, len(GOALS)) and not whole.requires_grad
    th.testing.assert_close(whole, expected, rtol=0, atol=0)
    th.testing.assert_close(net.predict(states, goal_ids, batch_size=32), expected)
    assert net.predict(states[:0], goal_ids, batch_size=32).shape == (0, len(GOALS))


def test_trainer_rejects_a_bad_encoder() -> None:
    memory = RewardMemory()
    memory.add(state(0), ["go left"])
    memory.add(state(1), ["go right"])  # go left now has a negative too: trainable, so the fit encodes it
    trainer = RewardTrainer(network(), memory, lambda goals: np.zeros((len(goals), 3), dtype=np.int64), RewardFitConfig())
    with pytest.raises(ValueError, match=r"encode must return word ids of shape \(2, 4\)"):
        trainer.fit()


def test_lr_drops_fall_where_torchs_reduce_lr_on_plateau_would_put_them(
    train_states: np.ndarray, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Scripted held-out F1s; RewardTrainer also reloads the best weights at each drop and stops after the last.
    scores = [0.5, 0.6, 0.6, 0.55, 0.7, 0.7, 0.7, 0.8, 0.8, 0.8, 0.8, 0.9]
    trainer = small_trainer(filled_memory(train_states[:300]), learning_rate=1e-3, patience=2, max_epochs=12, lr_drops=2)
    epoch_lrs: list[float] = []

    def scripted(*args):
        epoch_lrs.append(trainer.optimizer.param_groups[0]["lr"])
        return ClassificationMetrics(f1=scores[len(epoch_lrs) - 1], precision=1.0, recall=1.0)

    monkeypatch.setattr(trainer, "_evaluate", scripted)
    metrics = trainer.fit()
    optimizer = th.optim.SGD([th.zeros(1, requires_grad=True)], lr=1e-3)
    scheduler = th.optim.lr_scheduler.ReduceLROnPlateau(
        optimizer, mode="max", factor=0.1, patience=1, threshold=0.0, threshold_mode="abs", eps=0.0
    )
    torch_lrs = []
    for score in scores[: metrics.n_epochs]:
        torch_lrs.append(optimizer.param_groups[0]["lr"])
        scheduler.step(score)
    # Two epochs without a better F1 after epochs 4 and 7 (1-based): drops; after epoch 10: the end of the fit.
    assert metrics.n_epochs == 10 and metrics.f1 == 0.8
    assert epoch_lrs == torch_lrs == [1e-3] * 4 + [1e-4] * 3 + [1e-5] * 3
