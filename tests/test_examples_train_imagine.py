import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch as th
from runs import SCRIPT, TIMEOUT, assert_same_model, eval_rows, policy_tensors, train, trained

from playground_env import PlaygroundEnv
from sb3_imagine import ImagineDDPG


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
    result = subprocess.run(command, capture_output=True, text=True, timeout=TIMEOUT)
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


RELEASE_MODEL = Path(__file__).parents[1] / "pretrained" / "imagine_2020_release.zip"


def test_init_model_starts_from_a_saved_agent_whose_actor_waits_for_the_critic(tmp_path):
    flags = ["--total-episodes", "8", "--n-envs", "2", "--batch-size", "32", "--gradient-steps", "2", "--eval-freq", "0"]
    flags += ["--final-eval-episodes", "1", "--checkpoint-freq", "0", "--first-reward-update", "100", "--no-progress-bar"]
    trained(tmp_path / "run", *flags, "--init-model", str(RELEASE_MODEL), "--critic-warmup-steps", "100")
    start, end = policy_tensors(RELEASE_MODEL), policy_tensors(tmp_path / "run" / "model.zip")
    # The actor and R are the saved agent's (R fits later than 8 episodes), the critic has learned.
    assert all(th.equal(value, end[name]) for name, value in start.items() if name.startswith(("actor.", "reward_network.")))
    assert not th.equal(start["critic.q_networks.0.head.0.weight"], end["critic.q_networks.0.head.0.weight"])
    final = json.loads((tmp_path / "run" / "final.json").read_text())
    assert final["episodes"] == 8 and final["n_known"] == 191
    assert json.loads((tmp_path / "run" / "args.json").read_text())["init_model"] == str(RELEASE_MODEL)


def test_train_imagine_go_family_with_oracle_and_reward_schedule(tmp_path):
    out = tmp_path / "go"
    command = [sys.executable, str(SCRIPT), "--total-episodes", "8", "--n-envs", "2", "--eval-freq", "0"]
    command += ["--final-eval-episodes", "1", "--checkpoint-freq", "0", "--no-progress-bar", "--batch-size", "32"]
    command += ["--gradient-steps", "2", "--reward-source", "oracle", "--goal-family", "go", "--imagination", "none"]
    command += ["--first-reward-update", "4", "--torch-threads", "1", "--output-dir", str(out)]
    # The reward-fit recipe reaches RewardTrainer (a misnamed field would fail the run).
    command += ["--reward-fit", "release:lr_drops=1,n_batches_per_epoch=4"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=TIMEOUT)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "reward update at 4 episodes" in result.stdout
    final = json.loads((out / "final.json").read_text())
    assert final["reward_f1"] is not None and final["n_imagined"] == 0
    assert set(final["sr"]) == {"train"} and all(goal.startswith("go ") for goal in final["sr_per_goal"])
    assert len(final["sr_per_goal"]) == 9


def test_a_reward_fit_recipe_that_does_not_read_is_refused_before_the_run_starts(tmp_path):
    refused = train(tmp_path / "run", "--reward-fit", "paper:patiance=5")
    assert refused.returncode != 0 and "Traceback" not in refused.stderr
    assert "--reward-fit: 'patiance=5' in 'paper:patiance=5' is not FIELD=VALUE" in refused.stderr
    assert not (tmp_path / "run").exists()


def test_a_second_run_into_the_same_folder_is_refused_unless_overwrite(tmp_path):
    out = tmp_path / "run"
    command = [sys.executable, str(SCRIPT), "--total-episodes", "4", "--n-envs", "2", "--eval-freq", "2"]
    command += ["--eval-episodes", "1", "--final-eval-episodes", "1", "--checkpoint-freq", "0", "--no-progress-bar"]
    command += ["--batch-size", "32", "--gradient-steps", "2", "--output-dir", str(out)]
    first = subprocess.run(command, capture_output=True, text=True, timeout=TIMEOUT)
    assert first.returncode == 0, first.stderr
    rows = (out / "eval.csv").read_text().splitlines()
    final = (out / "final.json").read_text()
    again = subprocess.run(command, capture_output=True, text=True, timeout=TIMEOUT)
    assert again.returncode != 0 and "already holds a run" in again.stderr and "--overwrite" in again.stderr
    assert (out / "final.json").read_text() == final  # nothing of the first run was touched
    replaced = subprocess.run([*command, "--overwrite"], capture_output=True, text=True, timeout=TIMEOUT)
    assert replaced.returncode == 0, replaced.stderr
    assert len((out / "eval.csv").read_text().splitlines()) == len(rows)  # not appended to the first run's


def test_tensorboard_gets_every_logged_value_and_monitor_every_episode(tmp_path):
    out, board = tmp_path / "run", tmp_path / "tb"
    # 120 episodes: the SB3 logger writes every 120 episodes (log_interval), and each evaluation at once.
    command = [sys.executable, str(SCRIPT), "--total-episodes", "120", "--n-envs", "2", "--eval-freq", "40"]
    command += ["--eval-episodes", "1", "--final-eval-episodes", "1", "--checkpoint-freq", "0", "--no-progress-bar"]
    command += ["--batch-size", "32", "--gradient-steps", "2", "--imagination-onset", "2", "--torch-threads", "1"]
    command += ["--output-dir", str(out), "--tensorboard-log", str(board)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=TIMEOUT)
    assert result.returncode == 0, result.stderr[-3000:]
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(board / "ImagineDDPG_1"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    with (out / "progress.csv").open() as progress:
        logged = set(next(csv.reader(progress)))
    ours = {key for key in logged if key.split("/")[0] in ("imagine", "train", "eval")}
    assert {"imagine/n_known", "train/critic_loss", "train/n_updates", "eval/sr_train", "eval/ic_test"} <= ours
    assert ours <= tags
    # The periodic success rates are a curve: one point per evaluation (episodes 40, 80 and 120).
    assert [event.step for event in events.Scalars("eval/sr_train")] == [40 * 50, 80 * 50, 120 * 50]
    # SB3's Monitor: one file per env, one row per episode.
    rows = []
    for path in sorted((out / "monitor").glob("*.monitor.csv")):
        lines = path.read_text().splitlines()
        assert lines[0].startswith("#") and lines[1] == "r,l,t"
        rows += lines[2:]
    assert len(rows) == 120 and all(row.split(",")[1] == "50" for row in rows)


# Small settings with evaluations, checkpoints and imagination inside the 48 episodes; one torch thread.
RESUME_SETTINGS = ["--n-envs", "2", "--eval-freq", "16", "--eval-episodes", "1", "--final-eval-episodes", "1"]
RESUME_SETTINGS += ["--checkpoint-freq", "8", "--no-progress-bar", "--batch-size", "32", "--gradient-steps", "2"]
RESUME_SETTINGS += ["--imagination-onset", "4", "--torch-threads", "1"]


@pytest.fixture(scope="module")
def straight_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("straight") / "run"
    trained(out, *RESUME_SETTINGS, "--total-episodes", "48")
    return out


def test_a_finished_run_resumed_to_a_larger_budget_ends_bit_identical(straight_run, tmp_path):
    out = tmp_path / "run"
    trained(out, *RESUME_SETTINGS, "--total-episodes", "24")
    first_final = json.loads((out / "final.json").read_text())
    resumed = trained(out, "--resume", "--total-episodes", "48")
    assert "resuming from" in resumed.stdout and "model_24_episodes (24 episodes, 1200 steps)" in resumed.stdout
    assert_same_model(straight_run / "model.zip", out / "model.zip")
    assert eval_rows(out) == eval_rows(straight_run)  # continued, not rewritten nor appended twice
    final, straight = json.loads((out / "final.json").read_text()), json.loads((straight_run / "final.json").read_text())
    assert final["episodes"] == 48 and final["resumed_from"] == "model_24_episodes" and final["sr"] == straight["sr"]
    # Its time is the whole run's, both stretches: at least what the first one took and what the evaluations saw.
    last_eval = list(csv.DictReader((out / "eval.csv").open()))[-1]
    assert final["train_seconds"] >= float(last_eval["seconds"]) > first_final["train_seconds"]
    assert final["train_cpu_seconds"] > first_final["train_cpu_seconds"]
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == sorted(
        p.name for p in (straight_run / "checkpoints").iterdir()
    )
    assert json.loads((out / "args.json").read_text())["total_episodes"] == 48


def test_sigterm_checkpoints_and_the_resumed_run_ends_bit_identical(straight_run, tmp_path):
    out = tmp_path / "run"
    # SubprocVecEnv workers, and the signal sent to the whole process group, as a scheduler does. No periodic
    # checkpoints (they do not change training), so the only checkpoint before the end can be the SIGTERM's.
    command = [sys.executable, str(SCRIPT), *RESUME_SETTINGS, "--total-episodes", "48", "--vec-env", "subproc"]
    command += ["--checkpoint-freq", "0"]
    process = subprocess.Popen(
        [*command, "--output-dir", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    deadline = time.monotonic() + TIMEOUT
    while not (out / "eval.csv").exists() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)  # the first evaluation, at 16 episodes
    os.killpg(process.pid, signal.SIGTERM)
    stdout, stderr = process.communicate(timeout=TIMEOUT)
    assert process.returncode == 0, stderr[-3000:]
    assert "stopped by SIGTERM after" in stdout and "--resume" in stdout
    assert not (out / "final.json").exists() and not (out / "model.zip").exists()
    stopped_at = (out / "checkpoints" / "latest").read_text().strip()
    assert 16 <= int(stopped_at.split("_")[1]) < 48  # the checkpoint written at the SIGTERM
    trained(out, "--resume")
    assert_same_model(straight_run / "model.zip", out / "model.zip")  # subprocess envs vs the straight run's dummy ones
    assert eval_rows(out) == eval_rows(straight_run)


def test_resume_refuses_what_would_not_continue_the_same_run(tmp_path):
    out = tmp_path / "run"
    assert "holds no run to resume" in train(out, "--resume").stderr
    small = ["--total-episodes", "8", "--n-envs", "2", "--eval-freq", "0", "--final-eval-episodes", "1"]
    small += ["--checkpoint-freq", "0", "--no-progress-bar", "--batch-size", "32", "--gradient-steps", "2"]
    assert train(out, *small).returncode == 0
    refused = train(out, "--resume", "--seed", "3", "--batch-size", "64")
    assert refused.returncode != 0 and "--seed 3 (the run's: 0), --batch-size 64 (the run's: 32)" in refused.stderr
    assert "pass one of them" in train(out, "--resume", "--overwrite").stderr
    assert (
        "model_8_episodes is at 8 episodes, past --total-episodes 4" in train(out, "--resume", "--total-episodes", "4").stderr
    )
    again = train(out, *small)
    assert "already holds a run" in again.stderr and "--resume" in again.stderr
    nothing_left = train(out, "--resume")  # a finished run resumed with its own budget: evaluated again, same model
    assert nothing_left.returncode == 0 and "trained 8 episodes" in nothing_left.stdout


# A seeded short run with every default but its budget: one reward fit, imagination, a few rounds of updates. Its
# settings (args.json) and the sums of its policy's tensors (actor, critic, their targets, R and its encoder) are
# committed in tests/data/fingerprint.json, so that a changed default or a change in training shows here. The sums are
# exact for one kind of CPU (one thread, fp32): a CPU whose fp32 kernels differ (torch's CPU capability, e.g. AVX2 or
# AVX512) rounds differently, by up to 5e-5 relative after this run, so the sums are kept per capability. On a kind
# with no record they are compared at rtol 1e-3 with every record, which a changed setting (e.g. tau) still fails;
# after checking that main's code passes there, WRITE_FINGERPRINT=1 adds that kind's exact record.
FINGERPRINT = Path(__file__).parent / "data" / "fingerprint.json"
FINGERPRINT_FLAGS = ["--total-episodes", "24", "--n-envs", "2", "--batch-size", "32", "--gradient-steps", "2"]
FINGERPRINT_FLAGS += ["--imagination-onset", "2", "--first-reward-update", "16", "--reward-fit", "agent:n_batches_per_epoch=4"]
FINGERPRINT_FLAGS += ["--eval-freq", "0", "--checkpoint-freq", "0", "--final-eval-episodes", "1"]
FINGERPRINT_FLAGS += ["--mixed-precision", "fp32", "--torch-threads", "1", "--no-progress-bar"]


def fingerprint(out):
    settings = json.loads((out / "args.json").read_text())
    del settings["output_dir"]
    tensors = policy_tensors(out / "model.zip")
    return settings, {name: [v.double().sum().item(), v.double().abs().sum().item()] for name, v in tensors.items()}


def test_a_seeded_short_run_ends_with_the_committed_settings_and_policy_tensors(tmp_path):
    trained(tmp_path / "run", *FINGERPRINT_FLAGS)
    settings, found = fingerprint(tmp_path / "run")
    capability = th.backends.cpu.get_cpu_capability()
    if os.environ.get("WRITE_FINGERPRINT"):
        records = json.loads(FINGERPRINT.read_text())["tensors"] if FINGERPRINT.exists() else {}
        FINGERPRINT.write_text(json.dumps({"settings": settings, "tensors": {**records, capability: found}}, indent=1) + "\n")
    expected = json.loads(FINGERPRINT.read_text())
    assert settings == expected["settings"]
    records, rtol = expected["tensors"], 1e-3
    if capability in records:
        records, rtol = {capability: records[capability]}, 1e-12
    for kind, record in records.items():
        assert found.keys() == record.keys()
        differing = [name for name in found if not np.allclose(found[name], record[name], rtol=rtol, atol=0)]
        assert not differing, (
            f"{len(differing)} of {len(found)} tensors differ from {FINGERPRINT.name}'s {kind}: {differing[:5]}"
        )
