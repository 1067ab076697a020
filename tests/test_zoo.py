"""IMAGINE in the RL Baselines3 Zoo: the shipped hyperparameters, and train then enjoy with a tiny budget."""

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from sb3_imagine.zoo import ALGO, HYPERPARAMS, zoo_arguments

# The keys whose string values rl_zoo3 passes to eval (ExperimentManager._preprocess_hyperparams and
# _preprocess_normalization): the shipped file must give none of them as a string.
EVALUATED_KEYS = ("policy_kwargs", "replay_buffer_class", "replay_buffer_kwargs", "monitor_kwargs", "normalize")


def test_the_shipped_hyperparameters_need_no_eval():
    hyperparams = yaml.safe_load(HYPERPARAMS.read_text())["Playground-v1"]
    assert not [key for key in EVALUATED_KEYS if isinstance(hyperparams.get(key), str)]
    assert hyperparams["policy"] == "ImaginePolicy" and hyperparams["n_timesteps"] == 100_200 * 50
    # LearnedRewardCallback with its own defaults: the file repeats none of them.
    assert hyperparams["callback"] == ["sb3_imagine.LearnedRewardCallback"]


@pytest.mark.parametrize(
    "command, arguments, added",
    [
        ("train", ["--algo", ALGO, "--env", "Playground-v1"], True),
        ("train", [f"--algo={ALGO}"], True),
        ("train", ["--algo", ALGO, "--conf-file", "mine.yml"], False),
        ("train", ["--algo", "ppo", "--env", "CartPole-v1"], False),
        ("enjoy", ["--algo", ALGO], False),
    ],
    ids=["train", "equals-form", "own-conf", "other-algo", "enjoy"],
)
def test_the_shipped_hyperparameters_are_the_default_only_for_imagine_training(command, arguments, added):
    assert zoo_arguments(command, arguments) == arguments + (["--conf-file", str(HYPERPARAMS)] if added else [])


def test_usage_without_a_command():
    result = subprocess.run([sys.executable, "-m", "sb3_imagine.zoo"], capture_output=True, text=True, timeout=60)
    assert result.returncode != 0 and "usage: python -m sb3_imagine.zoo {train,enjoy}" in result.stderr


@pytest.mark.parametrize("flag", ["--help", "-h"])
def test_help_prints_the_usage_and_succeeds(flag):
    result = subprocess.run([sys.executable, "-m", "sb3_imagine.zoo", flag], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and "usage: python -m sb3_imagine.zoo {train,enjoy}" in result.stdout


def test_the_installed_command_names_itself_in_its_usage():
    command = Path(sys.executable).parent / "imagine-zoo"
    if not command.exists():
        pytest.skip("imagine-zoo is not installed beside this interpreter")
    result = subprocess.run([str(command), "--help"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and result.stdout.startswith("usage: imagine-zoo {train,enjoy}"), result.stdout
    assert "python -m" not in result.stdout and "imagine-zoo train --help" in result.stdout


def test_zoo_trains_then_enjoys_imagine(tmp_path: Path):
    pytest.importorskip("rl_zoo3")
    zoo = [sys.executable, "-m", "sb3_imagine.zoo"]
    common = ["--algo", ALGO, "--env", "Playground-v1", "--gym-packages", "playground_env", "-f", str(tmp_path / "logs")]
    tiny = ["-n", "600", "--eval-freq", "-1", "--seed", "0", "--num-threads", "1"]
    tiny += ["-params", "n_envs:2", "batch_size:32", "gradient_steps:2", "buffer_size:5000"]
    train = subprocess.run([*zoo, "train", *common, *tiny], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert train.returncode == 0, train.stderr[-3000:]
    run = tmp_path / "logs" / ALGO / "Playground-v1_1"
    assert (run / "Playground-v1.zip").exists() and (run / "0.monitor.csv").exists()
    assert "imagine/" in train.stdout and "n_known" in train.stdout  # LearnedRewardCallback ran
    # enjoy loads without an env and with buffer_size=1, as rl_zoo3 does for off-policy algorithms.
    enjoy = subprocess.run(
        [*zoo, "enjoy", *common, "--no-render", "-n", "100", "--num-threads", "1"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert enjoy.returncode == 0, enjoy.stderr[-3000:]
    assert enjoy.stdout.count("Episode Length 50") == 2 and "Success rate:" in enjoy.stdout
