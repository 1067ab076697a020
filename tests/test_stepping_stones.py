"""Stepping stones: candidates from the agent's episodes, the choice by trial, acting through the best, and saving."""

import pickle

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from playground_env import PlaygroundEnv
from playground_env.grammar import VOCABULARY
from sb3_imagine import ImagineDDPG
from sb3_imagine.goal_choice import SteppingStoneChooser
from sb3_imagine.language import Vocabulary
from sb3_imagine.play import play
from sb3_imagine.stepping_stones import NO_STONE, SteppingStones, propose_stones, word_overlap
from sb3_imagine.subgoals import PreconditionCounts, replay_counts
from tests.test_ddpg import NoisyOracle, parameters, small_run
from tests.test_subgoals import expert_episodes_in_a_buffer

VOCAB = Vocabulary(VOCABULARY)


def play_stones(stones, goal, success_rate, n_episodes, seed=0):
    """``n_episodes`` trials of ``goal``: the stone drawn by ``stones``, the outcome drawn at ``success_rate[stone]``;
    returns the stones chosen."""
    rng = np.random.default_rng(seed)
    chosen = []
    for _ in range(n_episodes):
        stone = stones.choose(goal)
        stones.record(goal, stone, bool(rng.random() < success_rate[stone]))
        chosen.append(stone)
    return chosen


def test_a_goal_reached_only_through_a_stone_gets_that_stone_and_the_others_are_still_tried():
    stones = SteppingStones(seed=0)
    stones.propose({"grow any dog": ["grasp any food", "go left"]})
    chosen = play_stones(stones, "grow any dog", {NO_STONE: 0.02, "grasp any food": 0.8, "go left": 0.02}, 200)
    stone, estimate, without = stones.table()["grow any dog"]
    assert stone == "grasp any food" and estimate > 0.6 and without < 0.2
    late = chosen[100:]
    assert late.count("grasp any food") > 80
    assert late.count(NO_STONE) + late.count("go left") >= 1  # exploration keeps trying the alternatives


def test_a_goal_reached_directly_gets_no_stone():
    stones = SteppingStones(seed=0)
    stones.propose({"go left": ["grasp any food"], "grow any dog": ["grasp any food"]})
    play_stones(stones, "go left", {NO_STONE: 0.95, "grasp any food": 0.5}, 100)
    assert "go left" not in stones.table()
    assert "grow any dog" not in stones.table()  # never tried, and no goal sharing its words was: no stone


def test_the_best_stone_follows_the_outcomes_as_they_change():
    stones = SteppingStones(seed=1)
    stones.propose({"grow any dog": ["grasp any food"]})
    play_stones(stones, "grow any dog", {NO_STONE: 0.05, "grasp any food": 0.8}, 400)
    assert stones.table()["grow any dog"][0] == "grasp any food"
    # the flat policy learned it: 80 trials overturn 400 older ones
    play_stones(stones, "grow any dog", {NO_STONE: 0.95, "grasp any food": 0.3}, 80, seed=1)
    assert "grow any dog" not in stones.table()


def test_goals_that_share_words_lend_their_outcomes_to_a_goal_never_tried():
    stones = SteppingStones(seed=0)
    stones.propose(
        {"grow red cat": ["grasp any food", "grasp any water"], "grow blue cat": ["grasp any food", "grasp any water"]}
    )
    play_stones(stones, "grow red cat", {NO_STONE: 0.0, "grasp any food": 0.9, "grasp any water": 0.1}, 60)
    stone, _, _ = stones.table()["grow blue cat"]  # "cat" and "grow" shared: the food is its best guess
    assert stone == "grasp any food"
    # its own trials overrule the neighbours' (for a plant, water)
    play_stones(stones, "grow blue cat", {NO_STONE: 0.0, "grasp any food": 0.0, "grasp any water": 0.9}, 60)
    assert stones.table()["grow blue cat"][0] == "grasp any water"
    assert stones.table()["grow red cat"][0] == "grasp any food"


def test_word_overlap_is_the_jaccard_index_of_the_word_sets():
    overlap = word_overlap(["grow red cat", "grow blue cat", "go left"])
    np.testing.assert_allclose(overlap, [[1, 0.5, 0], [0.5, 1, 0], [0, 0, 1]])
    np.testing.assert_allclose(word_overlap(["grow red cat"], ["grow any cat", "go left"]), [[0.5, 0]])


def counts(before, events, episodes_held, n_episodes):
    return PreconditionCounts(np.array(before), np.array(events), np.array(episodes_held), n_episodes)


def test_candidates_are_what_most_often_precedes_a_goal_among_what_precedes_it_more_often_than_it_happens_anyway():
    goals = ["grow any dog", "grasp any food", "go left", "grasp blue dog", "grow any cat", "grasp any cat"]
    before = np.zeros((6, 6), dtype=np.int64)
    before[0, 1], before[0, 2], before[0, 3] = 8, 10, 2  # the dog grew 10 times: food grasped before 8, "go left"
    before[0, 5] = 3  # reached before all, the blue dog grasped (and carried) before 2; the cat (imagined) before 3
    episodes_held = [10, 20, 100, 1, 0, 30]  # "go left" is reached in every episode, the blue dog grasped in one
    replay = counts(before, [10, 0, 0, 0, 0, 0], episodes_held, 100)
    proposed = propose_stones(replay, goals, n_known=4)
    # go left precedes it no more than it precedes anything; the blue dog far more, but less often than the food
    assert proposed["grow any dog"] == ["grasp any food", "grasp blue dog"]
    assert propose_stones(replay, goals, n_known=4, n_candidates=1)["grow any dog"] == ["grasp any food"]
    # "grow any cat", never reached, shares "grow any" with the dog: it gets the dog's candidates
    assert proposed["grow any cat"] == ["grasp any food", "grasp blue dog"]
    assert "grasp any food" not in proposed and "go left" not in proposed
    assert propose_stones(replay, goals, n_known=4, min_support=9) == {}


def test_counts_of_other_goals_are_refused():
    with pytest.raises(ValueError, match="3 goals"):
        propose_stones(counts(np.zeros((3, 3)), np.zeros(3), np.zeros(3), 1), ["go left"], n_known=1)
    with pytest.raises(ValueError, match="decay"):
        SteppingStones(decay=0.0)


def test_the_expert_s_grow_episodes_propose_grasping_a_supply():
    grow = ["grow any animal", "grow any dog", "grow any cat"]
    known = [*grow, "grasp any supply", "grasp any water", "grasp any food", "grasp any animal", "go center", "go left"]
    buffer = expert_episodes_in_a_buffer([*grow, "go left", "go center"], n_per_goal=4)
    buffer.set_goals(VOCAB.encode_batch(known), VOCAB.encode_batch(["grow any cow"]))
    goals, replay = replay_counts(buffer, VOCAB.decode)
    proposed = propose_stones(replay, goals, buffer.n_known)
    for goal in [*grow, "grow any cow"]:  # the imagined cow from its neighbours
        assert proposed[goal][0] in ("grasp any supply", "grasp any water", "grasp any food"), (goal, proposed[goal])
        assert not {"go center", "go left"} & set(proposed[goal])


def test_the_table_and_trials_survive_a_state_dict_and_the_generator_goes_on_where_it_was():
    stones = SteppingStones(seed=3)
    stones.propose({"grow any dog": ["grasp any food", "go left"]})
    play_stones(stones, "grow any dog", {NO_STONE: 0.1, "grasp any food": 0.7, "go left": 0.1}, 30)
    again = SteppingStones.from_state_dict(stones.state_dict())
    assert again.table() == stones.table()
    np.testing.assert_array_equal(again.trials, stones.trials)
    assert [again.choose("grow any dog") for _ in range(20)] == [stones.choose("grow any dog") for _ in range(20)]
    # pickled (as a saved model's data is) as that plain data, so that later versions of the class still load it
    assert stones.__reduce_ex__(4)[2] == stones.state_dict()
    assert pickle.loads(pickle.dumps(stones)).table() == stones.table()


def chooser_of(model):
    """A stepping-stone chooser of ``model`` whose 'grow any dog' goes through 'grasp any supply', its best stone."""
    chooser = SteppingStoneChooser()
    chooser.start(model.replay_buffer, model.policy, VOCAB, model.set_subgoals)
    chooser.stones.propose({"grow any dog": ["grasp any supply"]})
    play_trials(chooser.stones)
    chooser.act_through_stones()
    return chooser


def test_the_model_acts_through_its_best_stone_saves_it_and_gives_the_flat_policy_on_request(tmp_path):
    env = make_vec_env(PlaygroundEnv, n_envs=2, seed=0)
    model = ImagineDDPG("ImaginePolicy", env, buffer_size=10_000, batch_size=32, seed=0, device="cpu")
    chooser_of(model)
    obs = env.reset()
    obs["desired_goal"][:] = VOCAB.encode("grow any dog")
    with th.no_grad():  # R says nothing holds (every object's score 0), so that the stone is pending
        model.policy.reward_network.object_mlp[-2].bias.fill_(-30.0)
    holds = model.policy.reward_holds(
        np.concatenate([obs["observation"]] * 2), VOCAB.encode_batch(["grasp any supply"] * 2 + ["grow any dog"] * 2)
    )
    assert not holds.any()
    through_stone = {**obs, "desired_goal": VOCAB.encode_batch(["grasp any supply"] * 2)}
    with th.no_grad():
        acted, _ = model.predict(obs, deterministic=True)
        on_stone, _ = model.predict(through_stone, deterministic=True)
        model.policy.use_subgoals = False
        flat, _ = model.predict(obs, deterministic=True)
        model.policy.use_subgoals = True
    np.testing.assert_array_equal(acted, on_stone)
    assert not np.allclose(flat, on_stone)
    model.save(tmp_path / "model")
    loaded = ImagineDDPG.load(tmp_path / "model", env=env, device="cpu")
    assert loaded.policy.subgoals is not None and loaded.policy.subgoals.as_dict() == {"grow any dog": "grasp any supply"}
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], acted)
    env.close()


def test_stone_trials_follow_r_s_verdicts_not_the_env_s_oracle():
    model, loop = small_run(n_episodes=24, seed=3, imagination=None, goal_chooser=SteppingStoneChooser(seed=3))
    noisy, noisy_loop = small_run(
        n_episodes=24, seed=3, imagination=None, goal_chooser=SteppingStoneChooser(seed=3), wrapper=NoisyOracle
    )
    stones, noisy_stones = loop.goal_chooser.stones, noisy_loop.goal_chooser.stones
    assert stones.trials.sum() > 0  # trials ran, judged by R after its first fit
    np.testing.assert_array_equal(stones.trials, noisy_stones.trials)
    np.testing.assert_array_equal(stones.successes, noisy_stones.successes)
    reference = parameters(model)
    for name, value in parameters(noisy).items():
        assert th.equal(value, reference[name]), name


def test_play_says_which_goal_the_agent_acted_on_at_each_step():
    env = make_vec_env(PlaygroundEnv, n_envs=1, seed=0)
    model = ImagineDDPG("ImaginePolicy", env, buffer_size=1_000, batch_size=32, seed=0, device="cpu")
    chooser_of(model)
    single = PlaygroundEnv()
    with th.no_grad():  # R says nothing holds: the stone stays pending all episode
        model.policy.reward_network.object_mlp[-2].bias.fill_(-30.0)
    episode = play(model, single, "grow any dog", seed=0)
    assert episode.acted_goals == ["grasp any supply"] * 50
    assert play(model, single, "go left", seed=0).acted_goals == ["go left"] * 50  # no stone of its own
    model.policy.use_subgoals = False
    assert play(model, single, "grow any dog", seed=0).acted_goals == ["grow any dog"] * 50
    env.close()


def play_trials(stones):
    play_stones(stones, "grow any dog", {NO_STONE: 0.0, "grasp any supply": 0.9}, 40)


def test_a_stone_never_tried_borrows_from_stones_that_share_its_words():
    stones = SteppingStones(seed=0)
    stones.propose({"grow any dog": ["grasp any food", "go left"], "grow any cat": ["grasp red food", "go left"]})
    play_stones(stones, "grow any dog", {NO_STONE: 0.0, "grasp any food": 0.9, "go left": 0.0}, 60)
    # the cat's "grasp red food" was never tried: the dog's "grasp any food" speaks for it (goals and stones alike)
    arms = stones.arms("grow any cat")
    assert arms["grasp red food"][1] == 0.0 and arms["grasp red food"][0] > 0.6  # 0.5 with nothing to borrow
    assert stones.table()["grow any cat"][0] == "grasp red food"
