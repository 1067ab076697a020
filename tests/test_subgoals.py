"""What the agent's episodes show to come before each goal, and acting on a subgoal until it holds."""

import numpy as np
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from playground_env import PlaygroundEnv
from playground_env.expert import expert_action
from playground_env.grammar import VOCABULARY, encode_goal, holds
from playground_env.objects import EPISODE_LENGTH
from sb3_imagine import ImagineDDPG, ImagineReplayBuffer
from sb3_imagine.language import Vocabulary
from sb3_imagine.subgoals import SubgoalMap, precondition_counts, replay_counts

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
    np.testing.assert_array_equal(counts.episodes_held, [0, 1])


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


def test_the_expert_s_grow_episodes_show_grasp_a_supply_before_each_grow():
    grow = ["grow any animal", "grow any dog", "grow any cat"]
    candidates = [*grow, "grasp any supply", "grasp any water", "grasp any food", "grasp any animal", "go center"]
    buffer = expert_episodes_in_a_buffer(grow, n_per_goal=4)
    buffer.set_goals(VOCAB.encode_batch(candidates[:6]), VOCAB.encode_batch(candidates[6:]))
    assert VOCAB.decode_batch(buffer.candidate_ids) == candidates
    goals, counts = replay_counts(buffer, VOCAB.decode)
    assert goals == candidates and counts.n_episodes == 12
    supply = candidates.index("grasp any supply")
    for goal in grow:  # every grow event, confirmed by the partner, had the supply grasped one step before
        g = candidates.index(goal)
        assert counts.events[g] >= 4 and counts.before[g, supply] == counts.events[g]
    assert counts.events[supply] == 12 and counts.before[supply].sum() == 0  # nothing comes before the grasp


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


def test_the_oracle_agrees_the_expert_holds_a_supply_before_each_grow():
    """The premise of the map the expert's episodes give: in them, a grown animal was reached holding a supply."""
    buffer = expert_episodes_in_a_buffer(["grow any animal"], n_per_goal=3)
    for slot in range(3):
        states = buffer.episode_states(slot)
        grown = holds(states, ["grow any animal"] * len(states))
        first = int(np.argmax(grown))
        assert grown.any() and first > 0 and holds(states[first - 1 : first], ["grasp any supply"])[0]
