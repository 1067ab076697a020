"""Subgoal chaining: what the agent reads off its episodes, and acting on a subgoal until it holds."""

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure

from playground_env import TRAIN_GOALS, PlaygroundEnv
from playground_env.expert import expert_action
from playground_env.grammar import VOCABULARY, encode_goal, holds
from playground_env.objects import EPISODE_LENGTH
from sb3_imagine import ImagineDDPG, ImagineReplayBuffer, LearnedRewardCallback
from sb3_imagine.language import Vocabulary
from sb3_imagine.subgoals import PreconditionCounts, SubgoalMap, learn_subgoals, precondition_counts, subgoals_from_episodes

VOCAB = Vocabulary(VOCABULARY)


def bits_of(rows):
    """(n_episodes, T + 1, n_goals) bool from nested lists of 0/1."""
    return th.as_tensor(np.array(rows, dtype=bool))


def test_counts_take_each_goal_s_first_event_and_what_held_one_step_before():
    # goals: A, B, C; 2 episodes of 4 steps (5 states)
    episode_0 = [[0, 0, 0], [0, 1, 0], [1, 1, 0], [0, 1, 1], [1, 1, 1]]  # A first at step 2 with B before; C at 3
    episode_1 = [[1, 0, 0], [0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 1, 0]]  # A true at the start: no event; B at 3
    counts = precondition_counts(bits_of([episode_0, episode_1]), th.tensor([4, 4]))
    np.testing.assert_array_equal(counts.events, [1, 2, 1])
    # A's one event (episode 0, step 2): A false, B true, C false at step 1
    np.testing.assert_array_equal(counts.before[0], [0, 1, 0])
    # B's events: episode 0 step 1 (nothing held at 0), episode 1 step 3 (A held at 2, but A held at the start too)
    np.testing.assert_array_equal(counts.before[1], [0, 0, 0])
    # C's event: episode 0 step 3, after A and B at step 2
    np.testing.assert_array_equal(counts.before[2], [1, 1, 0])
    np.testing.assert_array_equal(counts.states_true, [4, 6, 2])
    np.testing.assert_array_equal(counts.episodes_held, [2, 2, 1])


def test_confirmed_events_only_count_where_confirmed():
    episode = [[0, 0], [0, 1], [1, 1]]  # goal 0 first at step 2, goal 1 before it
    bits = bits_of([episode, episode])
    counts = precondition_counts(bits, th.tensor([2, 2]), confirmed=np.array([[True, True], [False, True]]))
    np.testing.assert_array_equal(counts.events, [1, 2])
    np.testing.assert_array_equal(counts.before[0], [0, 1])


def test_counts_ignore_states_past_an_episode_s_length():
    episode = [[0, 0], [0, 1], [1, 1], [1, 1]]
    counts = precondition_counts(bits_of([episode]), th.tensor([1]))  # only states 0 and 1 are the episode's
    np.testing.assert_array_equal(counts.events, [0, 1])
    np.testing.assert_array_equal(counts.states_true, [0, 1])


GOALS = ["grow any dog", "grow any cat", "grow any lamp", "grasp any supply", "grasp any water", "go left"]


def counts_for(before, events, states_true, episodes_held=None):
    held = np.ones(len(events), dtype=np.int64) if episodes_held is None else np.array(episodes_held)
    return PreconditionCounts(np.array(before), np.array(events), np.array(states_true), held)


def test_the_subgoal_is_the_most_shared_precondition_and_the_most_general_among_equals():
    n = len(GOALS)
    before = np.zeros((n, n), dtype=np.int64)
    before[0, 3] = before[0, 4] = 10  # grow dog: both supplies' grasps held before all 10 events
    before[1, 3], before[1, 4], before[1, 5] = 9, 4, 9  # grow cat: "grasp any supply" 9 of 10, "go left" 9 of 10
    before[5, 0] = 6  # go left: grow dog held before 6 of 10 events (below the share)
    events = np.array([10, 10, 0, 0, 0, 10])
    states_true = np.array([5, 5, 0, 400, 200, 300])
    subgoals = learn_subgoals(counts_for(before, events, states_true), GOALS, min_events=5, min_share=0.9)
    assert subgoals["grow any dog"] == "grasp any supply"  # the more general of two at 100%
    assert subgoals["grow any cat"] == "grasp any supply"  # 0.9 ties with go left, which is true in fewer states
    assert "go left" not in subgoals  # 0.6 < 0.9
    # a grow goal never reached takes what the reached grow goals take; other predicates without events take nothing
    assert subgoals["grow any lamp"] == "grasp any supply"
    assert "grasp any water" not in subgoals and "grasp any supply" not in subgoals


def test_a_predicate_s_subgoal_passes_on_only_where_half_its_reached_goals_agree():
    goals = ["go top", "go top left", "go left", "go bottom", "go right", "go center"]
    n = len(goals)
    before = np.zeros((n, n), dtype=np.int64)
    before[1, 0] = 10  # go top left: go top held before all its events
    events = np.array([10, 10, 10, 10, 0, 0])  # four go goals reached, one of them with a subgoal
    subgoals = learn_subgoals(counts_for(before, events, np.ones(n, dtype=np.int64)), goals, min_events=5)
    assert subgoals == {"go top left": "go top"}  # 1 of 4 is not half: go right and go center take nothing
    before[2, 0] = 10  # go left too: 2 of 4
    subgoals = learn_subgoals(counts_for(before, events, np.ones(n, dtype=np.int64)), goals, min_events=5)
    assert subgoals == {"go top left": "go top", "go left": "go top", "go right": "go top", "go center": "go top"}


def test_a_narrower_precondition_wins_where_it_leads_to_the_goal_far_more_often():
    goals = ["grow any cactus", "grow any dog", "grasp any supply", "grasp any water", "grasp any food"]
    n = len(goals)
    before = np.zeros((n, n), dtype=np.int64)
    before[0, 2] = before[0, 3] = 10  # the cactus grew 10 times, always from water (so from a supply too)
    before[1, 2], before[1, 3], before[1, 4] = 10, 9, 1  # the dog from water 9 times, from food once
    events = np.array([10, 10, 0, 0, 0])
    states_true = np.array([5, 5, 400, 200, 200])
    episodes_held = np.array([10, 10, 200, 100, 100])  # water held in half the episodes that held a supply
    subgoals = learn_subgoals(counts_for(before, events, states_true, episodes_held), goals, min_events=5)
    # cactus: water leads to it in 10 of 100 episodes, any supply in 10 of 200: twice, above SHARPER
    assert subgoals["grow any cactus"] == "grasp any water"
    # dog: from water 6 times of 10, from food 4 times: only "grasp any supply" held before 90% of its events
    before[1, 3], before[1, 4] = 6, 4
    subgoals = learn_subgoals(counts_for(before, events, states_true, episodes_held), goals, min_events=5)
    assert subgoals["grow any dog"] == "grasp any supply"
    # too few events to narrow it: 8 cactus events, all from water, keep the general precondition
    before[0, 2] = before[0, 3] = events[0] = 8
    subgoals = learn_subgoals(counts_for(before, events, states_true, episodes_held), goals, min_events=5)
    assert subgoals["grow any cactus"] == "grasp any supply"


def test_a_goal_true_from_the_start_is_no_precondition():
    # goals: A, B, C; B holds from the start (as a goal R says holds everywhere), C is reached on the way to A
    episode = [[0, 1, 0], [0, 1, 1], [1, 1, 1]]
    counts = precondition_counts(bits_of([episode, episode]), th.tensor([2, 2]))
    np.testing.assert_array_equal(counts.before[0], [0, 0, 2])
    assert learn_subgoals(counts, ["grow any dog", "go left", "grasp any supply"], min_events=2) == {
        "grow any dog": "grasp any supply"
    }


def test_imagined_goals_are_no_subgoals():
    n = len(GOALS)
    before = np.zeros((n, n), dtype=np.int64)
    before[0, 4] = 10  # grasp any water reached before each of grow dog's 10 events
    counts = counts_for(before, np.array([10, 0, 0, 0, 0, 0]), np.ones(n, dtype=np.int64))
    assert learn_subgoals(counts, GOALS)["grow any dog"] == "grasp any water"
    assert learn_subgoals(counts, GOALS, n_subgoal_candidates=4) == {}  # the goals after the first 4 are imagined


def test_a_goal_with_too_few_events_has_no_subgoal_of_its_own():
    n = len(GOALS)
    before = np.zeros((n, n), dtype=np.int64)
    before[0, 3] = 4
    events = np.array([4, 0, 0, 0, 0, 0])
    subgoals = learn_subgoals(counts_for(before, events, np.ones(n, dtype=np.int64)), GOALS, min_events=5)
    assert subgoals == {}


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"min_events": 0}, "min_events"), ({"min_share": 0.0}, "min_share"), ({"min_share": 1.5}, "min_share")],
)
def test_bad_settings_are_refused(kwargs, message):
    n = len(GOALS)
    counts = counts_for(np.zeros((n, n)), np.zeros(n), np.zeros(n))
    with pytest.raises(ValueError, match=message):
        learn_subgoals(counts, GOALS, **kwargs)


def test_counts_for_other_goals_than_the_sentences_are_refused():
    n = len(GOALS)
    with pytest.raises(ValueError, match="6 goals"):
        learn_subgoals(counts_for(np.zeros((n, n)), np.zeros(n), np.zeros(n)), GOALS[:3])


def expert_episodes_in_a_buffer(goals, n_per_goal, partner_speaks=True):
    """The scripted expert's episodes (real Playground scenes and physics) in an oracle-scored replay buffer."""
    vec_env = make_vec_env(PlaygroundEnv, n_envs=1)
    env = PlaygroundEnv()
    buffer = ImagineReplayBuffer(
        100_000, env.observation_space, env.action_space, env=vec_env, device="cpu", reward_source="oracle", seed=0
    )
    heard = []
    for i, goal in enumerate(goal for goal in goals for _ in range(n_per_goal)):
        obs, _ = env.reset(seed=100 + i, options={"goal": goal})
        for t in range(EPISODE_LENGTH):
            action = expert_action(obs["observation"], goal)
            next_obs, _, _, _, info = env.step(action)
            if not partner_speaks:
                info = {**info, "descriptions": []}
            batch = {key: value[None] for key, value in obs.items()}
            next_batch = {key: value[None] for key, value in next_obs.items()}
            buffer.add(batch, next_batch, action[None], np.array([-1.0]), np.array([t == EPISODE_LENGTH - 1]), [info])
            obs = next_obs
        heard.append(list(info["descriptions"]))
    buffer.test_descriptions = heard  # what the partner said at the end of each episode, in order
    return buffer


def test_the_expert_s_grow_episodes_teach_grasp_a_supply_first():
    grow = ["grow any animal", "grow any dog", "grow any cat"]
    candidates = [*grow, "grasp any supply", "grasp any water", "grasp any food", "grasp any animal", "go center"]
    buffer = expert_episodes_in_a_buffer(grow, n_per_goal=4)
    buffer.set_goals(VOCAB.encode_batch(candidates[:6]), VOCAB.encode_batch(candidates[6:]))
    assert VOCAB.decode_batch(buffer.candidate_ids) == candidates
    batches = ((bits, lengths, None) for _, bits, lengths in buffer.candidate_bits(chunk_episodes=5))
    subgoals = subgoals_from_episodes(batches, candidates, min_events=3)
    assert {goal: subgoals.get(goal) for goal in grow} == dict.fromkeys(grow, "grasp any supply")
    assert set(subgoals) == set(grow)  # nothing comes before a grasp or a go in these episodes


def test_the_buffer_says_what_the_partner_said_of_each_stored_episode():
    buffer = expert_episodes_in_a_buffer(["grow any dog", "go left"], n_per_goal=2)
    sentences = ["grow any dog", "go left", "grasp any supply", "grow any cat"]
    said = buffer.described(sentences)
    assert said[:4].tolist() == [[s in heard for s in sentences] for heard in buffer.test_descriptions]
    assert said[:2, 0].all() and said[2:4, 1].all()  # the expert reached its goals, and the partner said so
    assert not said[4:].any()  # slots never written


def test_redirect_gives_the_subgoal_until_it_or_the_goal_holds_and_leaves_other_goals():
    subgoals = SubgoalMap.from_sentences({"grow any dog": "grasp any supply"}, VOCAB.encode_batch)
    goals = VOCAB.encode_batch(["grow any dog", "grow any dog", "grow any dog", "go left"])
    states = np.arange(4 * 4, dtype=np.float32).reshape(4, 4)
    stone, goal = VOCAB.encode_batch(["grasp any supply", "grow any dog"])
    seen = []

    def holds(states, goal_ids):
        # the stone holds in the second state, the goal in the third
        seen.append((states.copy(), goal_ids.copy()))
        is_stone, is_goal = (goal_ids == stone).all(axis=1), (goal_ids == goal).all(axis=1)
        return (is_stone & (states[:, 0] == 4)) | (is_goal & (states[:, 0] == 8))

    observation = {"observation": states, "desired_goal": goals.copy()}
    redirected = subgoals.redirect(observation, holds)
    expected = VOCAB.encode_batch(["grasp any supply", "grow any dog", "grow any dog", "go left"])
    np.testing.assert_array_equal(redirected["desired_goal"], expected)
    np.testing.assert_array_equal(observation["desired_goal"], goals)  # the input is left as it was
    ((judged_states, judged_goals),) = seen  # judged once, on the three mapped rows only, against stone and goal
    np.testing.assert_array_equal(judged_states, np.concatenate([states[:3], states[:3]]))
    np.testing.assert_array_equal(judged_goals, VOCAB.encode_batch(["grasp any supply"] * 3 + ["grow any dog"] * 3))


def test_a_map_round_trips_through_plain_lists():
    subgoals = SubgoalMap.from_sentences(
        {"grow any dog": "grasp any supply", "grow any cat": "grasp any food"}, VOCAB.encode_batch
    )
    again = SubgoalMap.from_json(subgoals.to_json())
    assert again.as_dict() == subgoals.as_dict()
    np.testing.assert_array_equal(again.goal_ids, subgoals.goal_ids)
    np.testing.assert_array_equal(again.subgoal_ids, subgoals.subgoal_ids)


def test_the_model_acts_on_the_subgoal_and_keeps_its_map_through_save_and_load(tmp_path):
    env = make_vec_env(PlaygroundEnv, n_envs=2)
    model = ImagineDDPG("ImaginePolicy", env, buffer_size=10_000, batch_size=32, seed=0, device="cpu")
    # R untrained: make "grasp any supply" never hold by its verdict, so the subgoal stays pending
    obs = env.reset()
    obs["desired_goal"] = np.stack([encode_goal("grow any dog"), encode_goal("go left")])
    plain, _ = model.predict(obs, deterministic=True)
    as_subgoal = {**obs, "desired_goal": np.stack([encode_goal("grasp any supply"), encode_goal("go left")])}
    expected, _ = model.predict(as_subgoal, deterministic=True)
    assert not np.allclose(plain[0], expected[0])

    model.set_subgoals(SubgoalMap.from_sentences({"grow any dog": "grasp any supply"}, VOCAB.encode_batch))
    pending = ~model.policy.reward_holds(obs["observation"][:1], encode_goal("grasp any supply")[None])
    chained, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(chained, expected if pending[0] else plain, rtol=1e-6)

    model.save(tmp_path / "model")
    loaded = ImagineDDPG.load(tmp_path / "model.zip", device="cpu")
    assert loaded.policy.subgoals.as_dict() == {"grow any dog": "grasp any supply"}
    np.testing.assert_allclose(loaded.predict(obs, deterministic=True)[0], chained, rtol=1e-6)
    loaded.set_subgoals(None)
    assert loaded.policy.subgoals is None and loaded.subgoals is None
    np.testing.assert_allclose(loaded.predict(obs, deterministic=True)[0], plain, rtol=1e-6)


@pytest.mark.parametrize("partner_speaks", [True, False])
def test_the_callback_learns_the_map_from_the_episodes_the_partner_described(partner_speaks):
    grow = ["grow any animal", "grow any dog", "grow any cat"]
    buffer = expert_episodes_in_a_buffer(grow, n_per_goal=4, partner_speaks=partner_speaks)
    env = make_vec_env(PlaygroundEnv, n_envs=1)
    model = ImagineDDPG("ImaginePolicy", env, buffer_size=100_000, batch_size=32, seed=0, device="cpu")
    model.replay_buffer = buffer
    model.set_logger(configure(None, []))
    callback = LearnedRewardCallback(imagination=None, subgoal_chaining=True, allowed_goals=list(TRAIN_GOALS))
    callback.init_callback(model)
    callback.repertoire.hear([*grow, "grasp any supply", "grasp any water", "grasp any food", "go center"])
    callback._publish_goals()
    callback._learn_subgoals()
    # the oracle scores this buffer, so the verdicts are the expert's episodes' (R is not fitted here)
    if partner_speaks:
        learned = model.policy.subgoals.as_dict()
        assert {goal: learned.get(goal) for goal in grow} == dict.fromkeys(grow, "grasp any supply")
    else:  # the same episodes, never described: nothing confirms the grows, nothing is learned
        assert model.policy.subgoals is None and model.subgoals is None


def test_subgoal_chaining_needs_imagine_ddpg():
    from stable_baselines3 import DDPG

    env = make_vec_env(PlaygroundEnv, n_envs=1)
    model = DDPG("ImaginePolicy", env, replay_buffer_class=ImagineReplayBuffer, buffer_size=10_000, device="cpu")
    callback = LearnedRewardCallback(imagination=None, subgoal_chaining=True)
    with pytest.raises(ValueError, match="set_subgoals"):
        callback.init_callback(model)


def test_the_oracle_agrees_the_expert_holds_a_supply_before_each_grow():
    """The premise of the map the expert's episodes give: in them, a grown animal was reached holding a supply."""
    buffer = expert_episodes_in_a_buffer(["grow any animal"], n_per_goal=3)
    for slot in range(3):
        states = buffer.episode_states(slot)
        grown = holds(states, ["grow any animal"] * len(states))
        first = int(np.argmax(grown))
        assert grown.any() and first > 0 and holds(states[first - 1 : first], ["grasp any supply"])[0]
