import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from playground_env import PlaygroundEnv
from sb3_imagine import ImagineDDPG

SCRIPT = Path(__file__).parent.parent / "examples" / "train_imagine.py"


def test_train_imagine_runs_end_to_end(tmp_path):
    out = tmp_path / "run"
    command = [
        sys.executable,
        str(SCRIPT),
        "--total-episodes",
        "8",
        "--n-envs",
        "2",
        "--eval-freq",
        "4",
        "--eval-episodes",
        "1",
    ]
    command += ["--final-eval-episodes", "1", "--checkpoint-freq", "4", "--no-progress-bar", "--batch-size", "32"]
    command += ["--gradient-steps", "2", "--imagination-onset", "2", "--torch-threads", "1", "--output-dir", str(out)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "success rate on train" in result.stdout
    final = json.loads((out / "final.json").read_text())
    assert final["episodes"] == 8 and final["n_known"] > 0 and final["n_imagined"] > 0
    assert set(final["sr"]) >= {"train", "test", "test_no_flower", "T1", "T2", "T3", "T4", "T5"}
    assert len(final["sr_per_goal"]) == 255
    eval_rows = (out / "eval.csv").read_text().splitlines()
    assert eval_rows[0].startswith("episodes,") and len(eval_rows) == 3
    assert (out / "checkpoints" / "model_8_episodes" / "model.zip").exists() and (out / "progress.csv").exists()
    assert (out / "checkpoints" / "latest").read_text() == "model_8_episodes\n"
    model = ImagineDDPG.load(out / "model.zip", env=PlaygroundEnv())
    obs, _ = PlaygroundEnv().reset(seed=0)
    assert np.all(np.abs(model.predict(obs, deterministic=True)[0]) <= 1)


def test_train_imagine_go_family_with_oracle_and_reward_schedule(tmp_path):
    out = tmp_path / "go"
    command = [sys.executable, str(SCRIPT), "--total-episodes", "8", "--n-envs", "2", "--eval-freq", "0"]
    command += ["--final-eval-episodes", "1", "--checkpoint-freq", "0", "--no-progress-bar", "--batch-size", "32"]
    command += ["--gradient-steps", "2", "--reward-source", "oracle", "--goal-family", "go", "--imagination", "none"]
    command += ["--first-reward-update", "4", "--torch-threads", "1", "--output-dir", str(out)]
    # The reward-fit settings reach RewardTrainer (a misnamed keyword would fail the fit).
    command += ["--reward-learning-rate", "3e-3", "--reward-weight-decay", "0.5", "--reward-lr-drops", "1"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "reward update at 4 episodes" in result.stdout
    final = json.loads((out / "final.json").read_text())
    assert final["reward_f1"] is not None and final["n_imagined"] == 0
    assert set(final["sr"]) == {"train"} and all(goal.startswith("go ") for goal in final["sr_per_goal"])
    assert len(final["sr_per_goal"]) == 9


def test_a_second_run_into_the_same_folder_is_refused_unless_overwrite(tmp_path):
    out = tmp_path / "run"
    command = [sys.executable, str(SCRIPT), "--total-episodes", "4", "--n-envs", "2", "--eval-freq", "2"]
    command += ["--eval-episodes", "1", "--final-eval-episodes", "1", "--checkpoint-freq", "0", "--no-progress-bar"]
    command += ["--batch-size", "32", "--gradient-steps", "2", "--output-dir", str(out)]
    first = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr
    rows = (out / "eval.csv").read_text().splitlines()
    final = (out / "final.json").read_text()
    again = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert again.returncode != 0 and "already holds a run" in again.stderr and "--overwrite" in again.stderr
    assert (out / "final.json").read_text() == final  # nothing of the first run was touched
    replaced = subprocess.run([*command, "--overwrite"], capture_output=True, text=True, timeout=300)
    assert replaced.returncode == 0, replaced.stderr
    assert len((out / "eval.csv").read_text().splitlines()) == len(rows)  # not appended to the first run's
