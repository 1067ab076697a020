import csv
import math
import warnings
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from scenes import far_objects, make_object, make_state
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import Logger, configure
from torch import nn

import playground_env  # noqa: F401 (registers Playground-v1)
from playground_env import EXTRA_DESCRIPTIONS, TEST_FAMILIES, PlaygroundEnv, grow_plant_scenes
from playground_env.expert import ExpertPolicy
from playground_env.grammar import TEST_GOALS, TRAIN_GOALS, VOCABULARY, holds, true_sentences
from playground_env.objects import (
    BODY_FEATURES,
    N_OBJECTS,
    OBJECT_FEATURES,
    POSITION_SLICE,
    SIZE_INDEX,
)
from sb3_imagine import ImagineDDPG, LearnedRewardCallback, construction_grammar_heuristic
from sb3_imagine.behaviour import (
    InteractionCountCallback,
    InteractionCounter,
    StateLayout,
    behavioural_adaptation,
    in_contact,
    interaction_counts,
    interaction_sets,
    supply_shares,
)
from sb3_imagine.evaluation import (
    Evaluation,
    GoalEvalCallback,
    append_csv_row,
    evaluate_agent,
    goal_sets,
    imagination_scores,
    oracle_labels,
    reward_function_scores,
    reward_predictions,
    success_rates,
    success_rates_of,
)
from sb3_imagine.language import Vocabulary
from sb3_imagine.play import EpisodeEnd, play, run_episode_ends
from sb3_imagine.reward.network import RewardNetwork

SETS = {"train": ["a", "b"], "test": ["c"], "extra": ["x"]}
LAYOUT = StateLayout.of(PlaygroundEnv())


def make_env():
    return gym.make("Playground-v1")


class Still:
    def predict(self, obs, deterministic=True):
        return np.zeros((len(obs["observation"]), 3)), None


class StillOne:
    """Still, on one (non-vectorised) observation."""

    def predict(self, obs, deterministic=True):
        return np.zeros(3, dtype=np.float32), None


# ---------------------------------------------------------------------------------------------------
# Interesting-interaction counts
# ---------------------------------------------------------------------------------------------------
def test_interaction_counts_count_episode_sentence_pairs():
    episodes = [["a", "b", "c"], ["a"], [], ["x", "a", "a", "unknown"]]
    # train: 2 + 1 + 0 + 1 (a sentence counts once per episode); test: 1; extra: 1
    assert interaction_counts(episodes, SETS) == {"train": 4, "test": 1, "extra": 1}
    assert interaction_counts([], SETS) == {"train": 0, "test": 0, "extra": 0}


def test_interaction_counter_keeps_a_sliding_window():
    counter = InteractionCounter(SETS, window=2)
    assert counter.counts() == {"train": 0, "test": 0, "extra": 0} and all(math.isnan(r) for r in counter.rates().values())
    for episode in (["a", "b", "c"], ["a"], ["c", "x"]):
        counter.add(episode)
    assert counter.n_total == 3 and counter.n_episodes == 2
    assert counter.counts() == {"train": 1, "test": 1, "extra": 1}  # the first episode left the window
    assert counter.rates() == {"train": 0.5, "test": 0.5, "extra": 0.5}
    with pytest.raises(ValueError, match="window"):
        InteractionCounter(SETS, window=0)


def test_interaction_sets_of_the_playground_match_the_oracle():
    cat = make_object("cat", "red", position=(-0.5, 0.5), held=True)
    state = make_state(agent=(-0.5, 0.5), gripper_closed=True, objects=[cat, *far_objects("door", "sofa")][:3])
    sets = interaction_sets(TRAIN_GOALS, TEST_GOALS, EXTRA_DESCRIPTIONS)
    counts = interaction_counts([true_sentences(state)], sets)
    # train: grasp red cat / any cat / red living_thing / any living_thing / any red thing, go left / top / top left;
    # test (T3): grasp red animal, grasp any animal
    assert counts == {"train": 8, "test": 2, "extra": 0}


def driven_callback(callback, n_envs=2):
    logger = Logger(folder=None, output_formats=[])
    callback.model = SimpleNamespace(logger=logger, num_timesteps=0)
    return logger


def end_episodes(callback, descriptions_per_env):
    dones = np.array([d is not None for d in descriptions_per_env])
    infos = [{} if d is None else {"oracle_descriptions": d} for d in descriptions_per_env]
    callback.update_locals({"dones": dones, "infos": infos})
    assert callback._on_step()


def test_interaction_count_callback_logs_every_log_freq_episodes():
    callback = InteractionCountCallback(SETS["train"], SETS["test"], SETS["extra"], window=3, log_freq=2)
    logger = driven_callback(callback)
    end_episodes(callback, [["a", "b"], None])
    assert "eval/ic_train" not in logger.name_to_value
    end_episodes(callback, [["a", "c"], ["x"]])  # episodes 2 and 3: the log at 2 is crossed
    assert logger.name_to_value["eval/ic_train"] == 3 and logger.name_to_value["eval/ic_test"] == 1
    assert logger.name_to_value["eval/ic_extra"] == 1 and logger.name_to_value["eval/ic_episodes"] == 3
    assert logger.name_to_value["eval/ic_train_rate"] == 1.0
    end_episodes(callback, [None, []])  # the window holds the last 3 episodes: ["a","c"], ["x"], []
    assert callback.counter.counts() == {"train": 1, "test": 1, "extra": 1}


def test_interaction_count_callback_needs_oracle_descriptions():
    callback = InteractionCountCallback(*SETS.values())
    driven_callback(callback)
    callback.update_locals({"dones": np.array([True]), "infos": [{"descriptions": ["a"]}]})
    with pytest.raises(ValueError, match="oracle_descriptions"):
        callback._on_step()


# ---------------------------------------------------------------------------------------------------
# Behavioural adaptation
# ---------------------------------------------------------------------------------------------------
def test_the_layout_is_the_one_the_env_gives():
    assert StateLayout.of(gym.make("Playground-v1")) == LAYOUT  # through gymnasium's wrappers too
    assert LAYOUT.body_features == BODY_FEATURES and LAYOUT.n_objects == N_OBJECTS
    assert LAYOUT.object_features == OBJECT_FEATURES
    assert LAYOUT.position_offset == POSITION_SLICE.start and LAYOUT.size_offset == SIZE_INDEX
    with pytest.raises(ValueError, match="outside"):
        LAYOUT.object_start(3)
    with pytest.raises(ValueError, match="no state_layout"):
        StateLayout.of(gym.make("CartPole-v1"))


def test_goal_sets_keep_the_families_of_the_test_goals_given():
    sets = goal_sets(TRAIN_GOALS, TEST_GOALS, TEST_FAMILIES)
    assert list(sets) == ["train", "test", "test_no_flower", "T1", "T2", "T3", "T4", "T5"]
    assert all(sets[name] == list(TEST_FAMILIES[name]) for name in TEST_FAMILIES)
    assert sets["test_no_flower"] == [g for g in TEST_GOALS if "flower" not in g.split()]
    subset = ["grasp blue flower", "grow red rose"]
    assert goal_sets([], subset, TEST_FAMILIES) == {
        "train": [],
        "test": subset,
        "test_no_flower": ["grow red rose"],
        **{"T1": [], "T2": ["grasp blue flower"], "T3": [], "T4": [], "T5": ["grow red rose"]},
    }


def test_supply_shares_on_hand_built_states():
    rose = make_object("rose", "red", position=(0.0, 0.0), size=0.2)
    far_food = make_object("food", "blue", position=(0.8, 0.8), size=0.2)
    # water 0.15 from the rose, sizes 0.2 + 0.2: contact (0.15 < 0.2)
    water_on = make_state(objects=[rose, make_object("water", "blue", position=(0.15, 0.0), size=0.2), far_food])
    # food 0.25 away, sizes 0.2 + 0.3: contact (0.25 < 0.25 is false, so 0.24)
    food_on = make_state(
        objects=[rose, make_object("water", "green", (-0.8, -0.8), 0.2), make_object("food", "red", (0.24, 0.0), 0.3)]
    )
    just_apart = make_state(objects=[rose, make_object("water", "blue", position=(0.2, 0.0), size=0.2), far_food])
    states = np.stack([water_on, food_on, just_apart, water_on])
    assert in_contact(states, 0, 1, LAYOUT).tolist() == [True, False, False, True]
    assert in_contact(states, 0, 2, LAYOUT).tolist() == [False, True, False, False]
    assert supply_shares(states, LAYOUT) == {"water_share": 0.5, "food_share": 0.25}
    assert supply_shares(water_on, LAYOUT) == {"water_share": 1.0, "food_share": 0.0}  # one state
    assert all(math.isnan(v) for v in supply_shares(np.zeros((0, 240)), LAYOUT).values())


def test_contact_agrees_with_the_oracle_on_random_states():
    rng = np.random.default_rng(0)
    states = []
    for _ in range(200):
        door = make_object("door", "red", rng.uniform(-1, 1, 2), rng.uniform(0.2, 0.3))
        water = make_object("water", "blue", rng.uniform(-1, 1, 2), rng.uniform(0.2, 0.3))
        states.append(make_state(objects=[door, water, make_object("cat", "green", (5.0, 5.0))]))
    states = np.stack(states)
    oracle = holds(states, ["attempted grow any door"] * len(states))  # furniture touched by a supply
    assert 0 < oracle.sum() < len(states)
    np.testing.assert_array_equal(in_contact(states, 0, 1, LAYOUT), oracle)


def test_behavioural_adaptation_of_the_expert_and_of_a_still_agent():
    scenes = grow_plant_scenes(["grow red rose", "grow any tree", "grow green plant"], n_per_goal=3)
    # The expert carries water onto the plant (water makes plants grow, food does not).
    expert = behavioural_adaptation(ExpertPolicy(), make_env, scenes)
    assert expert["water_share"] == 1.0 and expert["adaptation_sr"] == 1.0
    assert behavioural_adaptation(Still(), make_env, scenes) == {"water_share": 0.0, "food_share": 0.0, "adaptation_sr": 0.0}


def test_run_episode_ends_keeps_final_observations_and_scenes():
    scene = [("cat", "red"), ("water", "blue"), ("food", "green")]
    ends = run_episode_ends(ExpertPolicy(), make_env, ["grasp red cat", "go left"], [0, 1], scenes=[scene, scene])
    assert all(isinstance(end, EpisodeEnd) for end in ends) and ends[0].info["is_success"]
    state = ends[0].observation["observation"]
    assert state.shape == (240,) and "grasp red cat" in true_sentences(state)
    ends = run_episode_ends(ExpertPolicy(), make_env, ["grasp red cat", "go left"], [0, 1])
    assert [end.info["is_success"] for end in ends] == [True, True]
    with pytest.raises(ValueError, match="one scene per episode"):
        run_episode_ends(ExpertPolicy(), make_env, ["go left"], [0], scenes=[scene, scene])


# ---------------------------------------------------------------------------------------------------
# Success rates, the reward function against the oracle, the imagined set
# ---------------------------------------------------------------------------------------------------
def test_sentences_outside_the_grammar_are_played_with_a_warning():
    with pytest.warns(UserWarning, match="'grasp red' is outside the env's grammar.*scores 0"):
        rates = success_rates(ExpertPolicy(), make_env, ["grasp red", "go left"], n_episodes=2)
    assert rates == {"grasp red": 0.0, "go left": 1.0}  # the env took it
    with pytest.warns(UserWarning, match="'grow red door' is outside"):
        episode = play(StillOne(), PlaygroundEnv(), "grow red door", seed=0)
    with pytest.warns(UserWarning, match="'go', 'grow red door' are outside"):
        run_episode_ends(ExpertPolicy(), make_env, ["go", "go left", "grow red door"], [0, 1, 2])
    assert episode.goal == "grow red door" and not episode.success
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        success_rates(ExpertPolicy(), make_env, ["grasp red cat", "go left"], n_episodes=1)
        play(StillOne(), PlaygroundEnv(), "grow any flower", seed=0)  # a test goal
        with pytest.raises(ValueError, match="unknown word 'unicorn'"):  # refused by the env, without a warning first
            play(StillOne(), PlaygroundEnv(), "grasp red unicorn")


def test_success_rates_of_episodes_laid_out_goal_by_goal():
    ends = [EpisodeEnd({"is_success": s}, {}) for s in (True, False, True, True)]
    assert success_rates_of(["a", "b"], ends) == {"a": 0.5, "b": 1.0}
    with pytest.raises(ValueError, match="same number per goal"):
        success_rates_of(["a", "b", "c"], ends)


def test_oracle_labels():
    labels = oracle_labels([["g1", "other"], [], ["g2", "g1"]], ["g1", "g2"])
    np.testing.assert_array_equal(labels, [[1, -1], [-1, -1], [1, 1]])


class LookupReward(nn.Module):
    """R(s, g) = [s[0] == id of g]: a reward network whose predictions are known."""

    def __init__(self):
        super().__init__()
        self.dummy = nn.Parameter(th.zeros(1))

    def embed(self, goal_ids):
        return goal_ids[:, :1].float()

    def pairwise(self, states, embeddings):
        return (states[:, :1] == embeddings[:, 0][None]).float()

    predict = RewardNetwork.predict  # the real batching, over these embed and pairwise


def test_reward_function_scores_on_known_predictions():
    goals = ["g1", "g2", "g3"]
    encode = Vocabulary(["<pad>", *goals]).encode_batch  # ids 1, 2, 3
    states = np.zeros((4, 5), dtype=np.float32)
    states[:, 0] = [1, 1, 2, 3]  # R says: g1, g1, g2, g3
    labels = np.array([[1, -1, -1], [-1, 1, -1], [-1, 1, -1], [-1, -1, -1]])
    predictions = reward_predictions(LookupReward(), encode, states, goals, batch_size=3)
    np.testing.assert_array_equal(predictions, [[1, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    # g1: TP 1, FP 1, FN 0 -> F1 2/3, P 1/2, R 1; g2: TP 1, FP 0, FN 1 -> F1 2/3, P 1, R 1/2; g3: no positive, left out
    scores = reward_function_scores(LookupReward(), encode, states, goals, labels, {"all": goals, "g1": ["g1"], "g3": ["g3"]})
    np.testing.assert_allclose(scores["all"], (2 / 3, 0.75, 0.75))
    np.testing.assert_allclose(scores["g1"], (2 / 3, 0.5, 1.0))
    assert all(math.isnan(v) for v in scores["g3"])
    np.testing.assert_allclose(
        reward_function_scores(LookupReward(), encode, states, goals, labels == 1)["all"], scores["all"]
    )
    with pytest.raises(ValueError, match="not among"):
        reward_function_scores(LookupReward(), encode, states, goals, labels, {"bad": ["g4"]})


def test_reward_predictions_of_a_real_network_match_its_pairwise_scores():
    network = RewardNetwork(len(VOCABULARY))
    encode = Vocabulary(VOCABULARY).encode_batch
    states = np.random.default_rng(0).normal(size=(7, 240)).astype(np.float32)
    goals = ["grasp red cat", "go left", "grow any plant"]
    with th.no_grad():
        expected = network.pairwise(th.as_tensor(states), network.embed(th.as_tensor(encode(goals)))).numpy() > 0.5
    np.testing.assert_array_equal(reward_predictions(network, encode, states, goals, batch_size=2), expected)


def test_imagination_scores():
    scores = imagination_scores(["t1", "t2", "nonsense"], ["t1", "t2", "t3", "t4"], ["a", "t1", "t2", "t3", "t4"])
    assert scores == {"coverage": 0.5, "precision": 2 / 3, "n_imagined": 3.0}
    cgh = imagination_scores(construction_grammar_heuristic(TRAIN_GOALS), TEST_GOALS, TRAIN_GOALS + TEST_GOALS)
    assert cgh == {"coverage": 56 / 64, "precision": 56 / 124, "n_imagined": 124.0}  # the paper's Table 3


def test_append_csv_row_widens_the_header(tmp_path):
    path = tmp_path / "sub" / "eval.csv"
    append_csv_row(path, {"a": 1.0, "b": 2.0})
    append_csv_row(path, {"a": 3.0, "b": 4.0})
    append_csv_row(path, {"a": 5.0, "c": 6.0})
    with path.open() as file:
        rows = list(csv.DictReader(file))
    assert list(rows[0]) == ["a", "b", "c"]
    assert [tuple(r.values()) for r in rows] == [("1.0", "2.0", ""), ("3.0", "4.0", ""), ("5.0", "", "6.0")]


def test_evaluation_rows_are_flat():
    evaluation = Evaluation({"a": 1.0}, {"train": 1.0}, behaviour={"water_share": 0.5}, imagination={"coverage": 0.1})
    assert evaluation.row() == {"sr_train": 1.0, "water_share": 0.5, "coverage": 0.1}


def test_evaluate_agent_with_the_expert():
    sets = {"train": ["grasp red cat", "go left"], "test": ["grasp any animal", "grow red rose"]}
    scenes = grow_plant_scenes(["grow red rose"], n_per_goal=2)
    evaluation = evaluate_agent(
        ExpertPolicy(), make_env, sets, n_episodes=2, adaptation_scenes=scenes, imagined_goals=["grow red rose"]
    )
    assert evaluation.sr == {"train": 1.0, "test": 1.0} and len(evaluation.success_rates) == 4
    assert evaluation.behaviour["water_share"] == 1.0
    assert evaluation.imagination == {"coverage": 0.5, "precision": 1.0, "n_imagined": 1.0}
    with pytest.raises(ValueError, match="ImaginePolicy"):
        evaluate_agent(ExpertPolicy(), make_env, sets, n_episodes=1, reward_sets=["train"])


# ---------------------------------------------------------------------------------------------------
# The callbacks in a tiny real training run
# ---------------------------------------------------------------------------------------------------
def test_callbacks_in_a_tiny_training_run(tmp_path):
    env = make_vec_env(PlaygroundEnv, n_envs=2, seed=0)
    model = ImagineDDPG("ImaginePolicy", env, buffer_size=2_000, batch_size=16, gradient_steps=1, seed=0)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    sets = goal_sets(TRAIN_GOALS[:3], [g for g in TEST_GOALS if g.startswith("grow red")][:2], TEST_FAMILIES)
    counter_callback = InteractionCountCallback(TRAIN_GOALS, TEST_GOALS, EXTRA_DESCRIPTIONS, window=4, log_freq=4)
    eval_callback = GoalEvalCallback(
        make_env,
        sets,
        eval_freq=4,
        n_episodes=1,
        csv_path=tmp_path / "eval.csv",
        interaction_counter=counter_callback.counter,
        adaptation_scenes=grow_plant_scenes(["grow red rose"]),
        reward_sets=["train", "test"],
        score_imagination=True,
    )
    reward_callback = LearnedRewardCallback(imagination="cgh", imagination_onset=0, first_reward_update=10**6)
    model.learn(8 * 50, callback=[reward_callback, counter_callback, eval_callback])  # 8 episodes

    assert counter_callback.counter.n_total == 8 and counter_callback.counter.n_episodes == 4
    with (tmp_path / "eval.csv").open() as file:
        rows = list(csv.DictReader(file))
    assert [float(r["episodes"]) for r in rows] == [4.0, 8.0]
    expected = ["episodes", "timesteps", "seconds", "cpu_seconds", *(f"sr_{name}" for name in sets)]
    expected += [f"reward_{m}_{s}" for s in ("train", "test") for m in ("f1", "precision", "recall")]
    expected += ["water_share", "food_share", "adaptation_sr", "coverage", "precision", "n_imagined"]
    expected += ["ic_train", "ic_test", "ic_extra", "ic_n_episodes"]
    assert list(rows[0]) == expected
    last = eval_callback.history[-1]
    assert last["ic_train"] == counter_callback.counter.counts()["train"] and last["ic_n_episodes"] == 4
    assert last["n_imagined"] == len(reward_callback.imagined_goals)
    assert 0 <= last["water_share"] <= 1 and 0 <= last["sr_train"] <= 1
    progress = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    assert {"eval/ic_test", "eval/ic_episodes", "eval/sr_test", "eval/reward_f1_train", "eval/coverage"} <= set(progress)


def test_goal_eval_callback_checks_its_sets():
    with pytest.raises(ValueError, match="needed"):
        GoalEvalCallback(make_env, {"train": ["go left"]}, eval_freq=1, reward_sets=["test"])
    with pytest.raises(ValueError, match="needed"):
        GoalEvalCallback(make_env, {"train": ["go left"]}, eval_freq=1, score_imagination=True)
