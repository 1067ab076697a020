"""scripts/batch_composition.py: which goals fill a checkpoint's batches, and which get the positives."""

import pytest
from stable_baselines3.common.env_util import make_vec_env

from sb3_imagine import ImagineDDPG, LearnedRewardCallback
from sb3_imagine.checkpoint import EpisodeCheckpointCallback
from sb3_imagine.goals import GoalRepertoire
from sb3_imagine.reward.trainer import RewardFitConfig


@pytest.fixture(scope="module")
def batch_composition(import_script):
    return import_script("batch_composition")


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """A real checkpoint of a short run with imagined goals."""
    folder = tmp_path_factory.mktemp("run") / "checkpoints"
    env = make_vec_env("playground_env:Playground-v1", n_envs=2, seed=3)
    # The oracle's hindsight rewards: a 16-episode R would reward next to nothing.
    oracle = {"reward_source": "oracle"}
    model = ImagineDDPG(
        "ImaginePolicy", env, buffer_size=20_000, batch_size=32, gradient_steps=2, seed=3, replay_buffer_kwargs=oracle
    )
    reward = LearnedRewardCallback(
        imagination="cgh",
        imagination_onset=2,
        first_reward_update=8,
        reward_update_freq=8,
        reward_fit=RewardFitConfig(n_batches_per_epoch=5, max_epochs=2, batch_size=64),
    )
    model.learn(16 * 50, callback=[reward, EpisodeCheckpointCallback(16, folder, callbacks=[reward])])
    return folder / "model_16_episodes"


def test_shares_add_up_and_the_positives_are_the_batches_own(batch_composition, checkpoint):
    model = batch_composition.load(checkpoint)
    model.replay_buffer.relabelling.positive_fraction = (
        0.2  # a fifth of each batch positive where possible: told apart from 0.8
    )
    shares, positives = batch_composition.composition(model, n_batches=5, batch_size=128)
    assert sum(shares.values()) == pytest.approx(1.0)
    assert all(0.0 <= positives[group] <= shares[group] for group in shares)
    assert sum(positives.values()) == pytest.approx(0.2, abs=0.03)
    assert GoalRepertoire.of(model).imagined_goals and {origin for _, origin in shares} == {"known", "imagined"}
    assert {predicate for predicate, _ in shares} <= {"go", "grasp", "grow"} | {
        sentence.split()[0] for sentence in GoalRepertoire.of(model).imagined_goals
    }
    text = batch_composition.main(batch_composition.Args(checkpoint, batches=2, batch_size=64))
    assert "2 batches of 64" in text and text.rstrip().endswith("| 1.00 |")


def test_a_folder_without_the_replay_buffer_is_refused(batch_composition, tmp_path):
    (tmp_path / "model.zip").write_bytes(b"")
    with pytest.raises(SystemExit, match=r"lacks replay_buffer\.pkl, state\.pkl"):
        batch_composition.main(batch_composition.Args(tmp_path))
    with pytest.raises(SystemExit, match="must be positive"):
        batch_composition.main(batch_composition.Args(tmp_path, batches=0))
