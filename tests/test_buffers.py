import pickle

import numpy as np
import pytest
import torch as th
from scenes import far_objects, make_object, make_state
from stable_baselines3.common.env_util import make_vec_env

from playground_env import PlaygroundEnv
from playground_env.grammar import VOCABULARY, encode_goal, holds
from sb3_imagine.buffers import ImagineReplayBuffer
from sb3_imagine.language import Vocabulary
from sb3_imagine.relabelling import HindsightRelabelling
from sb3_imagine.reward.network import RewardNetwork

T = 5  # short episodes keep hand-built data small
VOCAB = Vocabulary(VOCABULARY)


def make_buffer(n_envs=1, buffer_size=1_000, env=None, **kwargs):
    """A buffer for hand-built episodes: their objects' colours vary from state to state, so the buffer is
    built without the env (which would declare colours constant) and gets it afterwards for the oracle."""
    space = PlaygroundEnv().observation_space
    buffer = ImagineReplayBuffer(
        buffer_size,
        space,
        PlaygroundEnv().action_space,
        device="cpu",
        n_envs=n_envs,
        max_episode_steps=T,
        seed=0,
        **kwargs,
    )
    buffer.env = env
    return buffer


def add_episode(buffer, states, goal, descriptions, actions=None, sp_present=True):
    """One env, T steps through the given states (T + 1 of them)."""
    goal_ids = encode_goal(goal)[None]
    for t in range(T):
        obs = {"observation": states[t][None], "achieved_goal": states[t][None], "desired_goal": goal_ids}
        nxt = {"observation": states[t + 1][None], "achieved_goal": states[t + 1][None], "desired_goal": goal_ids}
        action = np.full((1, 3), t / 10, dtype=np.float32) if actions is None else actions[t][None]
        done = np.array([t == T - 1])
        info = [{"descriptions": descriptions, "sp_present": sp_present}] if t == T - 1 else [{}]
        buffer.add(obs, nxt, action, np.array([-1.0]), done, info)


def episode_tags(buffer, slots):
    """Feature 0 of the first state of each slot's episode (the tests tag episodes with it)."""
    return np.array([buffer.episode_states(slot)[0, 0] for slot in slots])


def cat_states(held: bool):
    """T + 1 states with a red cat, held from the second state on when ``held``."""
    states = []
    for t in range(T + 1):
        cat = make_object("cat", "red", position=(0.0, 0.0), held=held and t > 0)
        states.append(make_state(gripper_closed=held and t > 0, objects=[cat, *far_objects("door", "sofa")]))
    return np.array(states)


def test_episodes_are_stored_once_per_state():
    buffer = make_buffer()
    states = cat_states(held=True)
    add_episode(buffer, states, "grasp red cat", ["grasp red cat"])
    np.testing.assert_array_equal(buffer.episode_states(0), states)
    assert buffer.lengths[0] == T and buffer.size() == T


def test_memory_per_million_transitions_is_under_half_a_gigabyte():
    env = make_vec_env(PlaygroundEnv, n_envs=1)
    space, action_space = env.observation_space, env.action_space
    buffer = ImagineReplayBuffer(1_000_000, space, action_space, env=env, device="cpu", max_episode_steps=50)
    assert len(buffer.constant_features) == 210 and buffer.n_slots * 50 == 1_000_000
    # The decision bits of 320 candidate goals (191 train goals and CGH's 124 imagined ones, and a few more).
    goals = np.random.default_rng(0).integers(1, len(VOCABULARY), size=(320, 4))
    buffer.set_goals(goals[:191], goals[191:])
    assert buffer.nbytes < 0.5e9
    # Without the env's constant features every state is stored whole, still once per step.
    whole = ImagineReplayBuffer(1_000_000, space, action_space, device="cpu", max_episode_steps=50)
    assert whole.nbytes < 1.0e9


def test_constant_features_are_stored_once_and_states_come_back_exactly():
    env = make_vec_env(PlaygroundEnv, n_envs=2, seed=0)
    buffer = ImagineReplayBuffer(1_000, env.observation_space, env.action_space, env=env, device="cpu", n_envs=2)
    obs, emitted = env.reset(), [[], []]
    for index in range(2):
        emitted[index].append(obs["observation"][index])
    for _ in range(50):
        actions = np.random.default_rng(0).uniform(-1, 1, (2, 3)).astype(np.float32)
        next_obs, _, dones, infos = env.step(actions)
        real_next = {key: value.copy() for key, value in next_obs.items()}
        for index in np.flatnonzero(dones):
            for key in real_next:
                real_next[key][index] = infos[index]["terminal_observation"][key]
        buffer.add(obs, real_next, actions, np.zeros(2), dones, infos)
        for index in range(2):
            emitted[index].append(real_next["observation"][index])
        obs = next_obs
    for index in range(2):
        np.testing.assert_array_equal(buffer.episode_states(index), np.array(emitted[index]))


def test_a_changing_constant_feature_is_refused():
    env = make_vec_env(PlaygroundEnv, n_envs=1)
    buffer = ImagineReplayBuffer(1_000, env.observation_space, env.action_space, env=env, device="cpu")
    obs = env.reset()
    changed = {key: value.copy() for key, value in obs.items()}
    changed["observation"][0, buffer.constant_features[0]] += 1.0
    with pytest.raises(ValueError, match="episode_constant_features"):
        buffer.add(obs, changed, np.zeros((1, 3)), np.zeros(1), np.array([False]), [{}])


def test_sampled_transitions_pair_each_state_with_its_successor_and_action():
    buffer = make_buffer()
    states = cat_states(held=True)
    actions = np.random.default_rng(0).uniform(-1, 1, (T, 3)).astype(np.float32)
    add_episode(buffer, states, "grasp red cat", ["grasp red cat"], actions)
    buffer.set_goals(VOCAB.encode_batch(["grasp red cat"]), np.zeros((0, 4)))
    buffer.reward_source = "oracle"
    buffer.env = make_vec_env(PlaygroundEnv, n_envs=1)
    batch = buffer.sample(64)
    obs, nxt = batch.observations["observation"].numpy(), batch.next_observations["observation"].numpy()
    for s, s_next, a in zip(obs, nxt, batch.actions.numpy(), strict=True):
        t = next(i for i in range(T) if np.array_equal(states[i], s))
        np.testing.assert_array_equal(states[t + 1], s_next)
        np.testing.assert_array_equal(actions[t], a)
    assert batch.observations["desired_goal"] is batch.next_observations["desired_goal"]
    assert not batch.dones.any()


def test_relabelled_rewards_match_the_oracle_with_reward_source_oracle():
    vec_env = make_vec_env(PlaygroundEnv, n_envs=1)
    buffer = make_buffer(env=vec_env, reward_source="oracle")
    add_episode(buffer, cat_states(held=True), "grasp red cat", ["grasp red cat"])
    add_episode(buffer, cat_states(held=False), "go center", ["go center"])
    goals = ["grasp red cat", "grasp any animal", "go center", "go left", "grasp blue door"]
    buffer.set_goals(VOCAB.encode_batch(goals[:3]), VOCAB.encode_batch(goals[3:]))
    batch = buffer.sample(256)
    states = batch.observations["observation"].numpy()
    sentences = VOCAB.decode_batch(batch.observations["desired_goal"].numpy())
    oracle = holds(states, sentences)
    np.testing.assert_array_equal(batch.rewards.numpy()[:, 0], np.where(oracle, 0.0, -1.0))
    assert set(sentences) <= set(goals)
    # Half of the batch is positive where possible.
    assert abs(buffer.last_stats.positive_ratio - 0.5) < 0.01
    assert buffer.last_stats.n_candidates == 5 and buffer.last_stats.n_imagined_candidates == 2


def test_positives_go_to_transitions_and_achieved_goals_drawn_uniformly():
    vec_env = make_vec_env(PlaygroundEnv, n_envs=1)
    buffer = make_buffer(env=vec_env, reward_source="oracle")
    # "go center" holds in every state of both episodes, the grasp goals only while the cat is held (4 of 5 steps
    # of the first episode): the rare goals of a batch.
    add_episode(buffer, cat_states(held=True), "grasp red cat", ["grasp red cat"])
    add_episode(buffer, cat_states(held=False), "go center", ["go center"])
    goals = ["grasp red cat", "grasp any animal", "go center", "grasp blue door"]  # the door: a negative for every state
    buffer.set_goals(VOCAB.encode_batch(goals), VOCAB.encode_batch([]))
    rare, rare_given_rare = 0, 0
    for _ in range(10):
        batch = buffer.sample(256)
        states = batch.observations["observation"].numpy()
        sentences = VOCAB.decode_batch(batch.observations["desired_goal"].numpy())
        oracle = holds(states, sentences)
        np.testing.assert_array_equal(batch.rewards.numpy()[:, 0], np.where(oracle, 0.0, -1.0))  # R's verdicts, always
        assert holds(states, ["go center"] * len(states)).all()
        assert abs(buffer.last_stats.positive_ratio - 0.5) < 0.01  # half of the batch positive
        cat_held = holds(states, ["grasp red cat"] * len(states))
        assert 0.2 < cat_held.mean() < 0.5  # fewer than the positives to give
        rare += cat_held.sum()
        rare_given_rare += (cat_held & oracle & np.array([s.startswith("grasp") for s in sentences])).sum()
    share = rare_given_rare / rare  # of the transitions where a grasp goal holds, the share relabelled with one
    assert 0.2 < share < 0.45  # half of them are chosen to be positive, then 2 goals of the 3 that hold


class OnlyNegatives(HindsightRelabelling):
    """A rule that never gives a transition a goal that holds."""

    def assign(self, positive, generator):
        choice, _ = super().assign(th.zeros_like(positive), generator)
        return choice, th.zeros(len(positive), dtype=th.bool)


def test_the_buffer_relabels_with_the_rule_it_is_given():
    vec_env = make_vec_env(PlaygroundEnv, n_envs=1)
    buffer = make_buffer(env=vec_env, reward_source="oracle", relabelling_class=OnlyNegatives, n_candidate_goals=2)
    assert isinstance(buffer.relabelling, OnlyNegatives) and buffer.relabelling.n_candidate_goals == 2
    add_episode(buffer, cat_states(held=True), "grasp red cat", ["grasp red cat"])
    buffer.set_goals(VOCAB.encode_batch(["grasp red cat", "go center", "grasp blue door"]), VOCAB.encode_batch([]))
    batch = buffer.sample(64)
    assert (batch.rewards == -1.0).all() and buffer.last_stats.positive_ratio == 0.0
    assert buffer.last_stats.n_candidates == 2
    with pytest.raises(ValueError, match="n_candidate_goals must be positive, got 0"):
        make_buffer(n_candidate_goals=0)


def test_relabelled_rewards_match_the_learned_reward_network():
    th.manual_seed(0)
    network = RewardNetwork(len(VOCABULARY))
    buffer = make_buffer()
    buffer.attach_reward_network(network)
    rng = np.random.default_rng(0)
    for _ in range(4):
        add_episode(buffer, rng.normal(size=(T + 1, 240)).astype(np.float32), "go left", ["go left"])
    goals = ["go left", "grasp red cat", "grow any plant", "go top"]
    buffer.set_goals(VOCAB.encode_batch(goals), np.zeros((0, 4)))
    batch = buffer.sample(128)
    with th.no_grad():
        probabilities = network(batch.observations["observation"], batch.observations["desired_goal"])
    np.testing.assert_array_equal(batch.rewards[:, 0].numpy(), np.where(probabilities.numpy() > 0.5, 0.0, -1.0))


def test_reward_state_next_scores_the_successor():
    vec_env = make_vec_env(PlaygroundEnv, n_envs=1)
    buffer = make_buffer(env=vec_env, reward_source="oracle", reward_state="next")
    add_episode(buffer, cat_states(held=True), "grasp red cat", ["grasp red cat"])
    buffer.set_goals(VOCAB.encode_batch(["grasp red cat"]), np.zeros((0, 4)))
    batch = buffer.sample(200)
    # The cat is held from state 1 on: every successor state holds it.
    assert (batch.rewards == 0).all()
    buffer.reward_state = "current"
    batch = buffer.sample(2000)
    states = batch.observations["observation"].numpy()
    first = np.array([np.array_equal(s, buffer.episode_states(0)[0]) for s in states])
    assert 0 < first.sum() < len(first)
    assert (batch.rewards[first] == -1).all() and (batch.rewards[~first] == 0).all()


def test_episodes_are_balanced_across_reached_goals():
    buffer = make_buffer()
    rng = np.random.default_rng(0)
    # Nine episodes reach "go left", one reaches "go top": goal-balanced sampling picks each goal half of the time.
    for i in range(10):
        states = rng.normal(size=(T + 1, 240)).astype(np.float32)
        states[:, 0] = i  # tag the episode
        add_episode(buffer, states, "go left", ["go top"] if i == 9 else ["go left"])
    buffer.attach_reward_network(RewardNetwork(len(VOCABULARY)))
    slots, _ = buffer._sample_transitions(20_000)
    share_of_rare = np.mean(episode_tags(buffer, slots) == 9)
    assert share_of_rare == pytest.approx(0.5, abs=0.02)
    buffer.goal_balanced = False
    slots, _ = buffer._sample_transitions(20_000)
    assert np.mean(episode_tags(buffer, slots) == 9) == pytest.approx(0.1, abs=0.01)


def test_reached_goals_are_what_a_present_partner_said():
    buffer = make_buffer()
    states = np.zeros((T + 1, 240), dtype=np.float32)
    add_episode(buffer, states, "go left", ["go left"])
    add_episode(buffer, states, "go left", ["go top"], sp_present=False)  # read as the callback reads it: nothing said
    assert buffer.reached.episodes == {"go left": [0]}


def test_overwritten_episodes_are_never_sampled():
    buffer = make_buffer(buffer_size=3 * T)  # three episodes fit
    buffer.attach_reward_network(RewardNetwork(len(VOCABULARY)))
    rng = np.random.default_rng(0)
    for i in range(7):
        states = rng.normal(size=(T + 1, 240)).astype(np.float32)
        states[:, 0] = i
        add_episode(buffer, states, "go left", ["go left"] if i < 5 else ["go top"])
    slots, _ = buffer._sample_transitions(5_000)
    assert set(np.unique(episode_tags(buffer, slots)).tolist()) == {4.0, 5.0, 6.0}
    assert buffer.full and buffer.size() == 3 * T


def test_parallel_envs_write_their_own_episodes():
    buffer = make_buffer(n_envs=2)
    goal_ids = np.stack([encode_goal("go left"), encode_goal("go top")])
    for t in range(T):
        obs = np.full((2, 240), t, dtype=np.float32)
        obs[1] += 100
        nxt = obs + 1
        infos = [{"descriptions": ["go left"]}, {"descriptions": ["go top"]}] if t == T - 1 else [{}, {}]
        buffer.add(
            {"observation": obs, "achieved_goal": obs, "desired_goal": goal_ids},
            {"observation": nxt, "achieved_goal": nxt, "desired_goal": goal_ids},
            np.zeros((2, 3)),
            np.zeros(2),
            np.array([t == T - 1] * 2),
            infos,
        )
    np.testing.assert_array_equal(buffer.episode_states(0)[:, 0], np.arange(T + 1))
    np.testing.assert_array_equal(buffer.episode_states(1)[:, 0], np.arange(T + 1) + 100)
    assert VOCAB.decode_batch(buffer.goals[:2]) == ["go left", "go top"]


def test_sampling_without_a_reward_function_says_what_to_do():
    buffer = make_buffer()
    with pytest.raises(RuntimeError, match="no complete episode"):
        buffer.sample(4)
    add_episode(buffer, cat_states(held=True), "grasp red cat", ["grasp red cat"])
    with pytest.raises(RuntimeError, match="LearnedRewardCallback"):
        buffer.sample(4)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"reward_source": "env"}, "reward_source"),
        ({"reward_state": "later"}, "reward_state"),
        ({"positive_fraction": 1.5}, "positive_fraction"),
        ({"optimize_memory_usage": True}, "optimize_memory_usage"),
    ],
    ids=["source", "state", "fraction", "memory"],
)
def test_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_buffer(**kwargs)


def test_sb3_save_and_load_replay_buffer_round_trip(tmp_path):
    from sb3_imagine import ImagineDDPG, LearnedRewardCallback

    env = make_vec_env(PlaygroundEnv, n_envs=2, seed=0)
    fewer_positives = {"positive_fraction": 0.25}  # trains, and travels with the buffer
    model = ImagineDDPG(
        "ImaginePolicy", env, buffer_size=50_000, batch_size=32, gradient_steps=2, seed=0, replay_buffer_kwargs=fewer_positives
    )
    model.learn(8 * 50, callback=LearnedRewardCallback(imagination=None, first_reward_update=10**6))
    buffer = model.replay_buffer
    model.save_replay_buffer(tmp_path / "buffer")
    # Only the episodes written so far are pickled, not the preallocated capacity (1,000 slots here).
    assert (tmp_path / "buffer.pkl").stat().st_size < 0.1 * buffer.n_slots * 51 * buffer.varying.shape[2] * 4
    loaded_model = ImagineDDPG("ImaginePolicy", env, buffer_size=50_000, batch_size=32, gradient_steps=2, seed=0)
    loaded_model.load_replay_buffer(tmp_path / "buffer")
    loaded = loaded_model.replay_buffer
    assert isinstance(loaded, ImagineReplayBuffer) and loaded.env is env and loaded.size() == buffer.size()
    assert loaded.relabelling.positive_fraction == 0.25
    older = buffer.__getstate__()
    # A buffer pickled with options that left the package: they are dropped.
    older.update(future_fraction=0.0, n_steps=1, gamma=0.98, positive_choice="uniform")
    restored = ImagineReplayBuffer.__new__(ImagineReplayBuffer)
    restored.__setstate__(older)
    assert not any(hasattr(restored, name) for name in ("future_fraction", "n_steps", "gamma", "positive_choice"))
    for slot in range(8):
        np.testing.assert_array_equal(loaded.episode_states(slot), buffer.episode_states(slot))
    loaded.attach_reward_network(model.policy.reward_network)
    first, again = buffer.sample(64), loaded.sample(64)  # the generators travel too: the same batch
    for name in ("actions", "rewards"):
        assert th.equal(getattr(first, name), getattr(again, name))
    assert th.equal(first.observations["observation"], again.observations["observation"])
    assert th.equal(first.observations["desired_goal"], again.observations["desired_goal"])
    # Training goes on from the loaded buffer.
    loaded_model.learn(4 * 50, callback=LearnedRewardCallback(imagination=None, first_reward_update=10**6))
    assert loaded.size() == buffer.size() + 4 * 50


@pytest.mark.parametrize("buffer_size, n_envs, n_slots", [(1, 1, 1), (1, 3, 3), (2 * T + 1, 1, 2), (T, 4, 4)])
def test_capacity_rounds_to_whole_episodes_at_least_one_per_env(buffer_size, n_envs, n_slots):
    # SB3's buffers keep at least one step per env; this one keeps whole episodes, one per env at least,
    # so two envs never write into one slot (rl_zoo3's enjoy asks for buffer_size=1).
    assert make_buffer(n_envs=n_envs, buffer_size=buffer_size).n_slots == n_slots


def test_a_buffer_pickled_before_the_decision_cache_and_the_rule_had_classes_loads_and_samples_the_same():
    vec_env = make_vec_env(PlaygroundEnv, n_envs=1)
    buffer = make_buffer(env=vec_env, reward_source="oracle")
    add_episode(buffer, cat_states(held=True), "grasp red cat", ["grasp red cat"])
    add_episode(buffer, cat_states(held=False), "go center", ["go center"])
    buffer.set_goals(VOCAB.encode_batch(["grasp red cat", "go center"]), VOCAB.encode_batch(["grasp any animal"]))
    buffer.sample(8)
    state = buffer.__getstate__()
    cache = state.pop("decisions")
    # The layout of then: the cache's columns and scores as attributes of the buffer, its bits not pickled.
    state.update(
        _column_of=cache.column_of,
        _column_goals=cache.column_goals,
        _n_columns_allocated=cache.n_columns_allocated,
        _scored_version=cache.scored_version,
        _scored_columns=cache.scored_columns,
        _decisions=None,
    )
    # ... and the relabelling rule's settings as attributes of the buffer.
    rule = state.pop("relabelling")
    state.update(n_candidate_goals=rule.n_candidate_goals, imagined_fraction=0.5, positive_fraction=0.5)
    old, new = ImagineReplayBuffer.__new__(ImagineReplayBuffer), pickle.loads(pickle.dumps(buffer))
    old.__setstate__(pickle.loads(pickle.dumps(state)))
    for loaded in (old, new):
        loaded.set_env(vec_env)
        assert not hasattr(loaded, "_column_of") and loaded.decisions.column_goals == buffer.decisions.column_goals
        assert not hasattr(loaded, "positive_fraction") and vars(loaded.relabelling) == vars(buffer.relabelling)
    first, second = old.sample(64), new.sample(64)
    assert th.equal(first.rewards, second.rewards) and th.equal(
        first.observations["desired_goal"], second.observations["desired_goal"]
    )
