import copy
import io
import os
import pickle
import random
import stat
import zipfile

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import StopTrainingOnMaxEpisodes
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

from playground_env import EXTRA_DESCRIPTIONS, TEST_GOALS, TRAIN_GOALS, PlaygroundEnv
from sb3_imagine import ImagineDDPG, LearnedRewardCallback
from sb3_imagine.behaviour import InteractionCountCallback
from sb3_imagine.callbacks import FeedbackScheduleCallback
from sb3_imagine.checkpoint import (
    CHECKPOINT_FILES,
    CorruptCheckpointError,
    EpisodeCheckpointCallback,
    _StateUnpickler,
    latest_checkpoint,
    load_checkpoint,
    load_checkpoint_model,
    read_checkpoint_state,
    save_atomically,
    save_checkpoint,
)
from sb3_imagine.evaluation import GoalEvalCallback
from sb3_imagine.goal_choice import SteppingStoneChooser
from sb3_imagine.reward.memory import RewardMemory
from sb3_imagine.reward.neural_or import NeuralOR
from sb3_imagine.reward.trainer import RewardFitConfig, RewardMetrics

SMALL = {"buffer_size": 20_000, "batch_size": 32, "gradient_steps": 3}
FAST_REWARD = RewardFitConfig(n_batches_per_epoch=5, max_epochs=2, batch_size=64)


def make_env(n_envs=2, vec_env_cls=DummyVecEnv):
    # The partner speaks in 80% of the episodes: its draws, too, must continue across a resume.
    return make_vec_env(
        "playground_env:Playground-v1", n_envs=n_envs, seed=7, vec_env_cls=vec_env_cls, env_kwargs={"sp_presence": 0.8}
    )


def make_callbacks(folder, save_freq=8, goal_chooser=None):
    """Every callback that holds training state; imagination "random" draws from a generator of its own."""
    reward = LearnedRewardCallback(
        imagination="random",
        imagination_onset=4,
        first_reward_update=6,
        reward_update_freq=8,
        reward_fit=FAST_REWARD,
        goal_chooser=goal_chooser,
    )
    interactions = InteractionCountCallback(TRAIN_GOALS, TEST_GOALS, EXTRA_DESCRIPTIONS, window=10)
    evaluation = GoalEvalCallback(
        PlaygroundEnv,
        {"train": ["go left", "grasp any animal"]},
        eval_freq=8,
        n_episodes=1,
        csv_path=folder / "eval.csv",
        interaction_counter=interactions.counter,
    )
    stateful = [reward, FeedbackScheduleCallback(20), interactions, evaluation]
    return [*stateful, EpisodeCheckpointCallback(save_freq, folder / "checkpoints", callbacks=stateful)]


def new_model(**kwargs):
    return ImagineDDPG("ImaginePolicy", make_env(**kwargs), seed=7, **SMALL)


def assert_same_run(model, callbacks, other, other_callbacks):
    for name, value in model.policy.state_dict().items():
        assert th.equal(value, other.policy.state_dict()[name]), name
    for optimizer, other_optimizer in (
        (model.actor.optimizer, other.actor.optimizer),
        (model.critic.optimizer, other.critic.optimizer),
        (callbacks[0].trainer.optimizer, other_callbacks[0].trainer.optimizer),
    ):
        for state, other_state in zip(optimizer.state.values(), other_optimizer.state.values(), strict=True):
            assert all(th.equal(state[key], other_state[key]) for key in state)
    assert (model.num_timesteps, model._n_updates, model._episode_num) == (
        other.num_timesteps,
        other._n_updates,
        other._episode_num,
    )
    assert model.imagine_state == other.imagine_state
    reward, other_reward = callbacks[0], other_callbacks[0]
    assert (reward.known_goals, reward.imagined_goals) == (other_reward.known_goals, other_reward.imagined_goals)
    np.testing.assert_array_equal(reward.memory.labels, other_reward.memory.labels)
    np.testing.assert_array_equal(reward.memory.states, other_reward.memory.states)
    assert callbacks[2].counter.counts() == other_callbacks[2].counter.counts()
    rows = [{k: v for k, v in row.items() if k not in ("seconds", "cpu_seconds")} for row in callbacks[3].history]
    assert rows == [
        {k: v for k, v in row.items() if k not in ("seconds", "cpu_seconds")} for row in other_callbacks[3].history
    ]
    # What comes next is the same too: the buffer's draws, and every env's state.
    batch, other_batch = next_batch(model), next_batch(other)
    assert th.equal(batch.observations["desired_goal"], other_batch.observations["desired_goal"])
    assert th.equal(batch.rewards, other_batch.rewards) and th.equal(batch.actions, other_batch.actions)
    assert env_states(model) == env_states(other)


def next_batch(model):
    """The batch the model's buffer would draw next, drawn from a copy (the run itself is left as it is)."""
    buffer = copy.deepcopy(model.replay_buffer)
    buffer.attach_reward_network(model.policy.reward_network)
    return buffer.sample(64)


def env_states(model):
    """Each env's snapshot, attribute by attribute (whole pickles also differ in which equal objects are shared)."""
    return [
        {key: pickle.dumps(value) for key, value in pickle.loads(state).items()}
        for state in model.get_env().env_method("get_state")
    ]


def test_a_run_resumed_from_any_checkpoint_ends_bit_identical(tmp_path):
    callbacks = make_callbacks(tmp_path / "straight")
    straight = new_model()
    straight.learn(24 * 50, callback=callbacks)
    # A checkpoint taken mid-run (after 16 episodes), resumed by a new process (new envs, model and callbacks) in the
    # same folder, as after a crash: what was written after the checkpoint is written again, not twice.
    mid_run = tmp_path / "straight" / "checkpoints" / "model_16_episodes"
    from_mid = make_callbacks(tmp_path / "straight")
    resumed = load_checkpoint(mid_run, make_env(), from_mid)
    resumed.learn(24 * 50 - resumed.num_timesteps, callback=from_mid, reset_num_timesteps=False)
    assert_same_run(straight, callbacks, resumed, from_mid)
    assert [line.split(",")[0] for line in (tmp_path / "straight" / "eval.csv").read_text().splitlines()[1:]] == [
        "8.0",
        "16.0",
        "24.0",
    ]
    # A run that ended after 16 episodes, extended to 24.
    first = make_callbacks(tmp_path / "extended")
    new_model().learn(16 * 50, callback=first)
    assert (
        latest_checkpoint(tmp_path / "extended" / "checkpoints") == tmp_path / "extended" / "checkpoints" / "model_16_episodes"
    )
    again = make_callbacks(tmp_path / "extended")
    extended = load_checkpoint(latest_checkpoint(tmp_path / "extended" / "checkpoints"), make_env(), again)
    extended.learn(24 * 50 - extended.num_timesteps, callback=again, reset_num_timesteps=False)
    assert_same_run(straight, callbacks, extended, again)
    # Counters went on: no checkpoint was overwritten, eval.csv was continued, and each checkpoint knows its episodes.
    assert [episodes for episodes, _ in again[-1].checkpoints()] == [8, 16, 24]
    assert (tmp_path / "extended" / "eval.csv").read_text().count("\n") == 1 + 3
    with zipfile.ZipFile(tmp_path / "extended" / "checkpoints" / "model_8_episodes" / "model.zip") as archive:
        assert '"n_episodes": 8' in archive.read("data").decode()
    # The training clock went on too: the extended run's time counts its first 16 episodes (the evaluation
    # callback's clock, kept apart, says how long the whole run took up to its last evaluation).
    clock, first_clock = again[-1], first[-1]
    assert clock.train_seconds > first_clock.train_seconds and clock.train_cpu_seconds > first_clock.train_cpu_seconds
    assert clock.train_seconds >= again[3].history[-1]["seconds"] > first_clock.train_seconds
    # A checkpoint written before the clock was kept: the run's earlier time is unknown, not zero.
    old_state = {"n_episodes": 16, "saved_at_timesteps": 800}
    unknown = EpisodeCheckpointCallback(8, tmp_path / "old")
    unknown.load_state_dict(old_state)
    assert unknown.train_seconds is None and unknown.train_cpu_seconds is None


def test_a_run_through_stepping_stones_resumed_mid_run_ends_bit_identical(tmp_path, import_script):
    # The stones' trials and Thompson draws, and each env's stone, live in the goal chooser: the checkpoint keeps them.
    callbacks = make_callbacks(tmp_path / "straight", goal_chooser=SteppingStoneChooser(seed=7))
    straight = new_model()
    straight.learn(24 * 50, callback=callbacks)
    stones = callbacks[0].goal_chooser.stones
    assert stones.trials.sum() > 0
    from_mid = make_callbacks(tmp_path / "straight", goal_chooser=SteppingStoneChooser(seed=7))
    resumed = load_checkpoint(tmp_path / "straight" / "checkpoints" / "model_16_episodes", make_env(), from_mid)
    resumed.learn(24 * 50 - resumed.num_timesteps, callback=from_mid, reset_num_timesteps=False)
    assert_same_run(straight, callbacks, resumed, from_mid)
    again = from_mid[0].goal_chooser
    np.testing.assert_array_equal(again.stones.trials, stones.trials)
    assert again.stones.state_dict() == stones.state_dict() and again.stones.table() == stones.table()
    np.testing.assert_array_equal(again.episode_stones, callbacks[0].goal_chooser.episode_stones)
    assert resumed.subgoals == straight.subgoals
    # What compose_skills.py --checkpoint prints is the chooser's table as the checkpoint keeps it.
    read = import_script("compose_skills").checkpoint_stones(tmp_path / "straight" / "checkpoints" / "model_24_episodes")
    assert read.state_dict() == stones.state_dict()


def test_load_puts_back_the_global_generators_and_the_decision_cache(tmp_path):
    """Two things the run above cannot tell apart: training draws nothing from the global generators, and the bits
    rescored after a load are the same but for float rounding at exactly 0.5."""
    model = new_model()
    model.learn(8 * 50, callback=make_callbacks(tmp_path))
    random.random(), np.random.rand(), th.rand(1)  # noqa: NPY002 (away from the seeded states that the load sets first)
    save_checkpoint(model, tmp_path / "now")
    draws = random.random(), np.random.rand(), th.rand(3)  # noqa: NPY002
    loaded = load_checkpoint(tmp_path / "now", make_env())
    again = random.random(), np.random.rand(), th.rand(3)  # noqa: NPY002
    assert draws[:2] == again[:2] and th.equal(draws[2], again[2])
    buffer, loaded_buffer = model.replay_buffer, loaded.replay_buffer
    scored = buffer.decisions.scored_version == model.policy.reward_network.version
    assert scored.sum() == min(buffer.n_allocated, buffer.n_slots)  # every stored episode was scored
    # The loaded buffer holds the same bits, valid for the loaded network (whose version the load bumped).
    np.testing.assert_array_equal(loaded_buffer.decisions.scored_version[scored], loaded.policy.reward_network.version)
    assert th.equal(loaded_buffer.decisions.bits[scored], buffer.decisions.bits[scored])


def test_the_model_alone_loads_with_its_memory_for_inspection(tmp_path):
    """load_checkpoint_model: the policy, the stored episodes and R's verdicts on them, with any envs and no callbacks."""
    model = new_model()
    model.learn(8 * 50, callback=make_callbacks(tmp_path))
    save_checkpoint(model, tmp_path / "now")
    loaded = load_checkpoint_model(tmp_path / "now", PlaygroundEnv(), device="cpu")  # one env; the run had two
    for name, value in model.policy.state_dict().items():
        assert th.equal(value, loaded.policy.state_dict()[name]), name
    buffer, loaded_buffer = model.replay_buffer, loaded.replay_buffer
    assert loaded_buffer.n_allocated == buffer.n_allocated > 0
    scored = buffer.decisions.scored_version == model.policy.reward_network.version
    assert scored.any()
    np.testing.assert_array_equal(loaded_buffer.decisions.scored_version[scored], loaded.policy.reward_network.version)
    assert th.equal(loaded_buffer.decisions.bits[scored], buffer.decisions.bits[scored])
    assert loaded_buffer.sample(64).rewards.shape == (64, 1)  # R is attached: it samples as training does


def test_checkpoint_files_modes_and_pruning(tmp_path):
    callbacks = make_callbacks(tmp_path, save_freq=4)
    new_model().learn(12 * 50, callback=callbacks)
    folder = tmp_path / "checkpoints"
    assert sorted(p.name for p in folder.iterdir()) == [
        "latest",
        "model_12_episodes",
        "model_4_episodes",
        "model_8_episodes",
    ]
    assert (folder / "latest").read_text() == "model_12_episodes\n"
    # The two newest can be resumed from; older ones keep the model only.
    assert sorted(p.name for p in (folder / "model_4_episodes").iterdir()) == ["model.zip"]
    for name in ("model_8_episodes", "model_12_episodes"):
        assert sorted(p.name for p in (folder / name).iterdir()) == sorted(CHECKPOINT_FILES)
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE((folder / "model_12_episodes").stat().st_mode) == 0o777 & ~umask
    for path in [folder / "latest", *(folder / "model_12_episodes").iterdir()]:
        assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask, path


def test_stale_temporary_files_are_removed_and_saves_are_synced_before_the_rename(tmp_path, monkeypatch):
    model = new_model()
    # What a save killed half-way leaves: a temporary model file, a temporary checkpoint folder.
    (tmp_path / ".model.k3j2_x.zip").write_bytes(b"torn")
    (tmp_path / "checkpoints" / ".model_8_episodes.abc.tmp").mkdir(parents=True)
    (tmp_path / "checkpoints" / ".model_8_episodes.abc.tmp" / "model.zip").write_bytes(b"torn")
    (tmp_path / "checkpoints" / ".model_latest.q1w2e3.zip").write_bytes(b"torn")  # an earlier version's temporary
    events = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(os, "fsync", lambda fd: (events.append("fsync"), real_fsync(fd))[1])
    monkeypatch.setattr(os, "replace", lambda a, b: (events.append("rename"), real_replace(a, b))[1])
    path = save_atomically(model, tmp_path / "model")
    assert path == tmp_path / "model.zip" and sorted(p.name for p in tmp_path.iterdir()) == ["checkpoints", "model.zip"]
    assert events[: events.index("rename")].count("fsync") >= 1 and events[-1] == "fsync"  # the file, then the folder
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask  # as model.save gives, not a temporary file's 0o600
    # A checkpoint callback clears its folder of the torn checkpoint when training starts.
    model.learn(4 * 50, callback=make_callbacks(tmp_path, save_freq=None))
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == ["latest", "model_4_episodes"]


def test_a_failed_save_leaves_nothing_behind(tmp_path, monkeypatch):
    model = new_model()

    def crash(path, *args, **kwargs):
        open(path, "wb").write(b"half a zip")  # noqa: SIM115
        raise OSError("disk full")

    monkeypatch.setattr(model, "save", crash)
    with pytest.raises(OSError, match="disk full"):
        save_atomically(model, tmp_path / "model")
    assert list(tmp_path.iterdir()) == []


def test_misuse_is_refused_clearly(tmp_path, monkeypatch):
    model = new_model()
    with pytest.raises(ValueError, match=r"train_freq .* must be a multiple of the episode length"):
        ImagineDDPG("ImaginePolicy", make_env(), train_freq=30, **SMALL).learn(
            60, callback=EpisodeCheckpointCallback(None, tmp_path / "c")
        )
    with pytest.raises(ValueError, match="positive number of episodes or None"):
        EpisodeCheckpointCallback(0, tmp_path)
    callbacks = make_callbacks(tmp_path)
    model.learn(4 * 50, callback=callbacks)
    checkpoint = latest_checkpoint(tmp_path / "checkpoints")
    with pytest.raises(ValueError, match=r"holds the states of callbacks \['LearnedRewardCallback', .*pass the same"):
        load_checkpoint(checkpoint, make_env(), callbacks[:1])
    with pytest.raises(ValueError, match="taken with 2 envs, got 3"):
        load_checkpoint(checkpoint, make_env(n_envs=3), make_callbacks(tmp_path / "other"))
    with pytest.raises(ValueError, match="imagination='random' but this callback has 'cgh'"):
        load_checkpoint(checkpoint, make_env(), [LearnedRewardCallback(), *make_callbacks(tmp_path / "other")[1:]])
    with pytest.raises(ValueError, match=r"callbacks \['StopTrainingOnMaxEpisodes'\] have no state_dict"):
        save_checkpoint(model, tmp_path / "x", [StopTrainingOnMaxEpisodes(10)])
    sb3_load = BaseAlgorithm.load.__func__

    def load_then_prune(cls, *args, **kwargs):
        model = sb3_load(cls, *args, **kwargs)
        (checkpoint / "replay_buffer.pkl").unlink()  # the file gone between the check and its read
        return model

    monkeypatch.setattr(BaseAlgorithm, "load", classmethod(load_then_prune))
    with pytest.raises(FileNotFoundError) as missing:
        load_checkpoint(checkpoint, make_env(), make_callbacks(tmp_path / "other"))
    assert str(checkpoint / "replay_buffer.pkl") in str(missing.value) and ".pkl.pkl" not in str(missing.value)
    with pytest.raises(FileNotFoundError, match="not a complete checkpoint"):
        latest_checkpoint(tmp_path / "checkpoints")


@pytest.mark.parametrize(
    ("value", "module", "old_module"),
    [
        (RewardMetrics(0.9, 0.8, 0.7, 3, 4, 5, 1.5), "sb3_imagine.reward.trainer", "sb3_imagine.reward"),
        (RewardMetrics(0.9, 0.8, 0.7, 3, 4, 5, 1.5), "sb3_imagine.reward.trainer", "sb3_imagine.reward_trainer"),
        (RewardFitConfig(patience=5), "sb3_imagine.reward.trainer", "sb3_imagine.reward_trainer"),
        (RewardMemory(10), "sb3_imagine.reward.memory", "sb3_imagine.reward_memory"),
        (NeuralOR(), "sb3_imagine.reward.neural_or", "sb3_imagine.neural_or"),
    ],
    ids=["metrics-in-reward", "metrics-in-reward_trainer", "fit-in-reward_trainer", "memory-in-reward_memory", "or"],
)
def test_a_state_file_naming_a_class_by_its_old_module_still_loads(value, module, old_module):
    # Those modules are gone: the unpickler finds their classes where they are now.
    old = pickle.dumps(value, protocol=0).replace(module.encode() + b"\n", old_module.encode() + b"\n")
    assert old_module.encode() + b"\n" in old and module.encode() + b"\n" not in old
    loaded = _StateUnpickler(io.BytesIO(old)).load()
    assert type(loaded) is type(value)
    if isinstance(value, RewardMemory):
        assert loaded.capacity == value.capacity
    elif isinstance(value, NeuralOR):
        assert loaded.state_dict().keys() == value.state_dict().keys()
    else:
        assert loaded == value


WHOLE_STATE = {"format": 1, "algorithm": ImagineDDPG, "callbacks": [], "random": {}, "envs": [], "decision_cache": None}


@pytest.mark.parametrize(
    "state, problem",
    [
        ({"format": 1}, "a dict without 'algorithm', 'callbacks', 'random', 'envs', 'decision_cache'"),
        ({"callbacks": []}, "a dict without 'format'"),
        ({**WHOLE_STATE, "algorithm": "ImagineDDPG"}, "its 'algorithm' is 'ImagineDDPG', not an SB3 algorithm class"),
        ({**WHOLE_STATE, "callbacks": [("LearnedRewardCallback",)]}, "its 'callbacks' are not (class name, state) pairs"),
        ({**WHOLE_STATE, "envs": None}, "its 'envs' are not a list of env snapshots"),
        ({**WHOLE_STATE, "random": []}, "its 'random' is not a dict of generator states"),
    ],
    ids=["format-only", "no-format", "algorithm", "callbacks", "envs", "random"],
)
def test_a_state_file_that_is_not_a_checkpoints_state_is_named_as_corrupt(tmp_path, state, problem):
    for name in CHECKPOINT_FILES:
        (tmp_path / name).write_bytes(b"")
    (tmp_path / "state.pkl").write_bytes(pickle.dumps(state))
    with pytest.raises(CorruptCheckpointError) as corrupt:
        read_checkpoint_state(tmp_path)
    assert corrupt.value.file == tmp_path / "state.pkl" and corrupt.value.reason == problem
    (tmp_path / "state.pkl").write_bytes(pickle.dumps({**WHOLE_STATE, "format": 2}))  # another version's: not corrupt
    with pytest.raises(ValueError, match="written in checkpoint format 2; this version reads 1"):
        read_checkpoint_state(tmp_path)
    (tmp_path / "state.pkl").write_bytes(pickle.dumps(WHOLE_STATE))
    assert read_checkpoint_state(tmp_path) == WHOLE_STATE
