import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import tyro

from sb3_imagine import run_settings
from sb3_imagine.checkpoint import CHECKPOINT_FILES
from sb3_imagine.run_folder import RunLock, flat_settings

SCRIPTS = Path(__file__).parent.parent / "scripts"

FAKE_TRAINER = """
import os, sys, pathlib
args = sys.argv[1:]
out = pathlib.Path(args[args.index("--output-dir") + 1])
with open(os.environ["FAKE_CALLS"], "a") as calls:
    calls.write(" ".join(args) + "\\n")
print("training in", out)
if os.environ.get("FAKE_FAIL"):
    sys.exit(3)
if os.environ.get("FAKE_SLEEP"):
    from sb3_imagine.run_folder import RunLock

    RunLock(out).acquire()  # as train_imagine.py does, for its life
    (out / "monitor").mkdir()
    (out / "monitor" / "0.monitor.csv").write_text("#{}\\nr,l,t\\n" + "-50,50,0.1\\n" * 30)
    (out / "eval.csv").write_text("episodes,sr_train,sr_test\\n30,0.25,0.125\\n")
    import time
    time.sleep(float(os.environ["FAKE_SLEEP"]))
(out / "final.json").write_text('{"sr": {"test": 0.5}}')
"""


@pytest.fixture(scope="module")
def runner(import_script):
    return import_script("run_experiments")


@pytest.fixture
def fake(tmp_path, monkeypatch):
    script = tmp_path / "fake_train.py"
    script.write_text(FAKE_TRAINER)
    calls = tmp_path / "calls.txt"
    calls.touch()
    monkeypatch.setenv("FAKE_CALLS", str(calls))
    return script, calls


def flags_of(runner, experiment, condition, total=1002, scale=True):
    return runner.EXPERIMENTS[experiment].conditions[condition].flags(total, scale)


def test_conditions_give_the_papers_flags(runner):
    assert flags_of(runner, "onset", "early") == [
        "--imagination",
        "cgh",
        "--architecture",
        "modular",
        "--imagination-onset",
        "60",
    ]
    assert flags_of(runner, "onset", "half_way")[-1] == "480"  # 48,000 of 100,200 episodes, scaled to 1,002
    assert flags_of(runner, "onset", "half_way", scale=False)[-1] == "48000"
    assert flags_of(runner, "onset", "early", total=100_200)[-1] == "6000"
    assert flags_of(runner, "onset", "never") == ["--imagination", "none", "--architecture", "modular"]
    assert flags_of(runner, "architecture", "fa_imagination")[:4] == ["--imagination", "cgh", "--architecture", "flat"]
    assert flags_of(runner, "architecture", "fa_no_imagination") == ["--imagination", "none", "--architecture", "flat"]
    for mechanism in ("cgh", "low_coverage", "low_precision", "oracle", "random"):
        assert flags_of(runner, "mechanisms", mechanism)[:2] == ["--imagination", mechanism]
    assert flags_of(runner, "relaxations", "presence_10")[-2:] == ["--sp-presence", "0.1"]
    assert flags_of(runner, "relaxations", "first_10_percent")[-2:] == ["--feedback-episodes", "100"]
    assert flags_of(runner, "relaxations", "one_pos_one_neg")[-2:] == ["--sp-mode", "one_pos_one_neg"]
    assert flags_of(runner, "relaxations", "one_pos_one_neg_presence_50")[-4:] == [
        "--sp-presence",
        "0.5",
        "--sp-mode",
        "one_pos_one_neg",
    ]
    assert runner.EXPERIMENTS["mechanisms"].pairs()[0] == ("cgh", "no_imagination")
    assert ("fa_imagination", "fa_no_imagination") in runner.EXPERIMENTS["architecture"].pairs()


def test_every_command_is_accepted_by_train_imagine(runner, tmp_path):
    args = runner.Args(runs_dir=tmp_path, total_episodes=1002, max_parallel=1, torch_threads=2, n_envs=2, eval_freq=100)
    plan = runner.plan_runs(args)
    assert len(plan.runs) == 19 * 3  # every condition of the four experiments, three seeds
    for run in plan.runs:
        assert run.command[:2] == [sys.executable, str(runner.TRAIN_SCRIPT)]
        # One key per flag, as its args.json keeps them, whatever the grouping of --help.
        parsed = flat_settings(tyro.cli(run_settings.Args, args=run.command[2:]))
        condition = runner.EXPERIMENTS[run.experiment].conditions[run.condition]
        assert parsed["output_dir"] == str(tmp_path / run.experiment / run.condition / f"seed_{run.seed}")
        assert (parsed["seed"], parsed["total_episodes"], parsed["torch_threads"], parsed["progress_bar"]) == (
            run.seed,
            1002,
            2,
            False,
        )
        assert (parsed["n_envs"], parsed["eval_freq"]) == (2, 100)
        assert (parsed["imagination"], parsed["architecture"], parsed["sp_mode"]) == (
            condition.imagination,
            condition.architecture,
            condition.sp_mode,
        )
        assert parsed["sp_presence"] == condition.sp_presence
        assert parsed["feedback_episodes"] == (None if condition.feedback_fraction is None else 100)


def test_threads_share_the_cores(runner):
    cores = os.cpu_count() or 1
    assert runner.threads_per_run(runner.Args(max_parallel=1)) == 1  # safe beside a busy process
    assert runner.threads_per_run(runner.Args(max_parallel=1, torch_threads=0)) == cores
    assert runner.threads_per_run(runner.Args(max_parallel=cores * 4, torch_threads=0)) == 1
    assert runner.threads_per_run(runner.Args(max_parallel=1, torch_threads=3)) == 3


def test_identical_runs_are_trained_once_and_linked(runner, tmp_path):
    args = runner.Args(runs_dir=tmp_path, seeds=(0,), dry_run=True)
    plan = runner.plan_runs(args)
    linked = {(r.experiment, r.condition): r.link_to for r in plan.with_status("link")}
    assert linked[("mechanisms", "cgh")] == tmp_path / "onset" / "early" / "seed_0"
    assert linked[("relaxations", "full_no_imagination")] == tmp_path / "onset" / "never" / "seed_0"
    assert len(plan.with_status("run")) == 13 and len(linked) == 6
    unshared = runner.plan_runs(runner.Args(runs_dir=tmp_path, seeds=(0,), share_identical=False))
    assert len(unshared.with_status("run")) == 19


def test_condition_selection(runner, tmp_path):
    plan = runner.plan_runs(runner.Args(runs_dir=tmp_path, conditions=("cgh", "random"), seeds=(1, 2)))
    assert [(r.experiment, r.condition, r.seed) for r in plan.runs] == [
        ("mechanisms", "cgh", 1),
        ("mechanisms", "cgh", 2),
        ("mechanisms", "random", 1),
        ("mechanisms", "random", 2),
    ]
    with pytest.raises(ValueError, match=r"not in the experiments chosen \(onset\): cgh is in mechanisms"):
        runner.plan_runs(runner.Args(experiments=("onset",), conditions=("cgh",)))


def test_dry_run_lists_commands_and_touches_nothing(runner, tmp_path, capsys):
    runs_dir = tmp_path / "runs"
    plan = runner.main(
        runner.Args(runs_dir=runs_dir, experiments=("onset",), seeds=(0, 1), dry_run=True, train_args="--n-envs 3")
    )
    out = capsys.readouterr().out
    assert not runs_dir.exists() and len(plan.runs) == 6
    assert out.count("--output-dir") == 6 and "--n-envs 3" in out and "6 runs to train" in out


def test_runs_resume_rerun_crashes_and_follow_links(runner, fake, tmp_path):
    script, calls = fake
    runs_dir = tmp_path / "runs"
    args = runner.Args(
        runs_dir=runs_dir, conditions=("early", "never", "cgh"), seeds=(0, 1), train_script=script, max_parallel=2
    )
    plan = runner.main(args)
    assert len(calls.read_text().splitlines()) == 4  # onset/early and onset/never, two seeds; mechanisms/cgh is a link
    assert all(run.done for run in plan.runs)
    link = runs_dir / "mechanisms" / "cgh" / "seed_1"
    assert link.is_symlink() and link.resolve() == (runs_dir / "onset" / "early" / "seed_1").resolve()
    assert json.loads((link / "final.json").read_text()) == {"sr": {"test": 0.5}}
    assert (runs_dir / "onset" / "never" / "seed_0" / "train.log").read_text().startswith("training in")

    again = runner.main(args)  # everything is done: nothing runs
    assert len(calls.read_text().splitlines()) == 4 and {r.status for r in again.runs} == {"done"}

    crashed = runs_dir / "onset" / "never" / "seed_0"
    (crashed / "final.json").unlink()  # as if the run had died before the end
    plan = runner.main(args)
    assert [r.status for r in plan.runs if r.status != "done"] == ["rerun"]
    assert len(calls.read_text().splitlines()) == 5 and (crashed / "final.json").exists()
    assert (crashed.parent / "seed_0.failed-1" / "train.log").exists()  # the failed attempt is kept aside


def test_failed_runs_are_reported_and_rerun(runner, fake, tmp_path, monkeypatch, capsys):
    script, _ = fake
    args = runner.Args(runs_dir=tmp_path / "runs", conditions=("never",), seeds=(0,), train_script=script)
    monkeypatch.setenv("FAKE_FAIL", "1")
    plan = runner.main(args)
    assert plan.runs[0].returncode == 3 and not plan.runs[0].done
    assert "1 runs failed" in capsys.readouterr().err
    monkeypatch.delenv("FAKE_FAIL")
    plan = runner.main(args)
    assert plan.runs[0].status == "rerun" and plan.runs[0].done


def test_a_run_claimed_by_a_live_process_is_left_alone(runner, tmp_path):
    run_dir = tmp_path / "runs" / "onset" / "never" / "seed_0"
    args = runner.Args(runs_dir=tmp_path / "runs", conditions=("never",), seeds=(0,))
    with RunLock(run_dir):  # what a live train_imagine.py holds
        assert runner.plan_runs(args).runs[0].status == "running"
    # A lock file that a killed run left (its pid gone) claims nothing.
    (run_dir / "run.lock").write_text('{"pid": 999999999, "host": "here"}')
    assert runner.plan_runs(args).runs[0].status == "rerun"


def test_a_finished_run_counts_as_done_only_with_the_settings_asked_for(runner, tmp_path):
    run_dir = tmp_path / "runs" / "onset" / "never" / "seed_0"
    run_dir.mkdir(parents=True)
    (run_dir / "final.json").write_text("{}")
    recorded = {"total_episodes": 7200, "seed": 0, "imagination": "none", "torch_threads": 1, "output_dir": "elsewhere"}
    (run_dir / "args.json").write_text(json.dumps(recorded))
    # Committed runs (thread count and folder differ, which does not change what was learnt) count as done.
    args = runner.Args(runs_dir=tmp_path / "runs", conditions=("never",), seeds=(0,), total_episodes=7200, torch_threads=2)
    assert runner.plan_runs(args).runs[0].status == "done"
    # Asking for another budget does not silently reuse it.
    with pytest.raises(SystemExit, match=r"total_episodes: 7200 != 14400"):
        runner.plan_runs(runner.Args(runs_dir=tmp_path / "runs", conditions=("never",), seeds=(0,), total_episodes=14400))
    # Numbers compare by value: --train-args may spell 0.05 as 5e-2 and 1.0 as 1.
    recorded.update(tau=0.05, sp_presence=1.0, batch_size=512)
    (run_dir / "args.json").write_text(json.dumps(recorded))
    flags = "--tau 5e-2 --sp-presence 1 --batch-size 512"
    asked = runner.Args(runs_dir=tmp_path / "runs", conditions=("never",), seeds=(0,), total_episodes=7200, train_args=flags)
    assert runner.plan_runs(asked).runs[0].status == "done"
    with pytest.raises(SystemExit, match=r"batch_size: 512 != 1536"):
        runner.plan_runs(runner.Args(**{**vars(asked), "train_args": flags.replace("512", "1536")}))


def test_a_stopped_run_with_a_checkpoint_is_resumed_in_its_folder(runner, fake, tmp_path):
    script, calls = fake
    run_dir = tmp_path / "runs" / "onset" / "never" / "seed_0"
    (run_dir / "checkpoints" / "model_24_episodes").mkdir(parents=True)
    for name in CHECKPOINT_FILES:  # a checkpoint's files (train_imagine.py --resume reads them; the fake does not)
        (run_dir / "checkpoints" / "model_24_episodes" / name).touch()
    (run_dir / "train.log").write_text("the run before the stop\n")
    args = runner.Args(runs_dir=tmp_path / "runs", conditions=("never", "early"), seeds=(0,), train_script=script)
    plan = runner.plan_runs(args)
    never, early = (next(r for r in plan.runs if r.condition == name) for name in ("never", "early"))
    assert never.status == "resume" and never.command[-1] == "--resume"
    assert early.status == "run" and "--resume" not in early.command
    runner.main(args)
    assert never.run_dir.is_dir() and not list(never.run_dir.parent.glob("seed_0.failed-*"))  # not moved aside
    assert (run_dir / "train.log").read_text().startswith("the run before the stop\ntraining in")
    assert (run_dir / "final.json").exists()
    lines = calls.read_text().splitlines()
    assert sum(line.endswith("--resume") for line in lines) == 1


def test_a_torn_final_json_is_named_and_its_run_resumed_not_counted_as_done(runner, fake, tmp_path, capsys):
    script, calls = fake
    run_dir = tmp_path / "runs" / "onset" / "never" / "seed_0"
    (run_dir / "checkpoints" / "model_24_episodes").mkdir(parents=True)
    for name in CHECKPOINT_FILES:
        (run_dir / "checkpoints" / "model_24_episodes" / name).touch()
    (run_dir / "final.json").write_text("")  # the disk filled up as it was written
    args = runner.Args(runs_dir=tmp_path / "runs", conditions=("never",), seeds=(0,), train_script=script)
    plan = runner.main(args)
    assert plan.runs[0].status == "resume"
    assert f"{run_dir}/final.json is torn or garbled (empty): the run is not counted as done" in capsys.readouterr().err
    assert calls.read_text().strip().endswith("--resume") and plan.runs[0].done  # the resumed run wrote it again


def test_the_ray_backend_without_ray_says_how_to_install_it(runner, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # makes `import ray` fail even where Ray is installed
    with pytest.raises(SystemExit, match=r"pip install \"sb3-imagine\[ray\]\""):
        runner.main(runner.Args(runs_dir=tmp_path / "runs", backend="ray", conditions=("never",), seeds=(0,)))
    assert not (tmp_path / "runs").exists()


def test_a_real_tiny_run_and_its_resume(runner, tmp_path):
    args = runner.Args(
        runs_dir=tmp_path / "runs",
        conditions=("early",),
        experiments=("onset",),
        seeds=(0,),
        total_episodes=4,
        n_envs=2,
        eval_freq=0,
        checkpoint_freq=0,
        final_eval_episodes=1,
        torch_threads=1,
    )
    plan = runner.main(args)
    run_dir = tmp_path / "runs" / "onset" / "early" / "seed_0"
    assert plan.runs[0].returncode == 0, (run_dir / "train.log").read_text()[-3000:]
    final = json.loads((run_dir / "final.json").read_text())
    assert final["episodes"] == 4 and set(final["ic"]) == {"train", "test", "extra"}
    assert json.loads((run_dir / "args.json").read_text())["imagination_onset"] == 0  # 6,000 x 4 / 100,200, rounded
    assert runner.main(args).runs[0].status == "done"


def test_the_command_line(tmp_path):
    command = [sys.executable, str(SCRIPTS / "run_experiments.py"), "--dry-run", "--experiments", "onset", "relaxations"]
    command += ["--seeds", "0", "1", "--total-episodes", "1002", "--runs-dir", str(tmp_path), "--max-parallel", "2"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 0, result.stderr
    # 9 conditions x 2 seeds; relaxations' full_(no_)imagination are onset's early and never
    assert "--feedback-episodes 100" in result.stdout and "14 runs to train, 0 done, 4 links" in result.stdout
    assert not any(tmp_path.iterdir())


def test_status_line_reads_episodes_and_success_rates_of_running_runs(runner, tmp_path):
    plan = runner.plan_runs(runner.Args(runs_dir=tmp_path, experiments=("onset",), conditions=("early", "never"), seeds=(0,)))
    early, never = plan.runs
    (early.run_dir / "monitor").mkdir(parents=True)
    lock = RunLock(early.run_dir)
    lock.acquire()
    for rank, n_episodes in ((0, 30), (1, 20)):
        rows = "#{}\nr,l,t\n" + "-50,50,0.1\n" * n_episodes
        (early.run_dir / "monitor" / f"{rank}.monitor.csv").write_text(rows)
    (early.run_dir / "eval.csv").write_text("episodes,sr_train,sr_test\n40,0.1,0.0\n48,0.5,0.25\n")
    assert runner.run_progress(early.run_dir) == (50, {"sr_train": 0.5, "sr_test": 0.25})
    line = runner.status_line(plan.runs, total_episodes=100, elapsed=600.0)
    # 50 of 200 episodes in 10 minutes: 30 minutes left.
    assert "0/2 runs finished; running: onset/early/seed_0 episode 50/100, SR train 0.50, SR test 0.25" in line
    assert line.endswith("about 30 min left") and "never" not in line
    never.returncode = 0
    assert "1/2 runs finished" in runner.status_line(plan.runs, total_episodes=100, elapsed=600.0)
    lock.release()
    assert "running" not in runner.status_line(plan.runs, total_episodes=100, elapsed=600.0)


def test_the_runner_prints_status_lines_while_runs_train(runner, fake, tmp_path, monkeypatch, capsys):
    script, _ = fake
    monkeypatch.setenv("FAKE_SLEEP", "1.5")
    args = runner.Args(runs_dir=tmp_path / "runs", conditions=("never",), seeds=(0,), train_script=script)
    args.status_freq, args.total_episodes = 0.4, 60
    runner.main(args)
    lines = [line for line in capsys.readouterr().out.splitlines() if "runs finished" in line]
    # The first line may come before the run wrote anything (a loaded machine); a later one shows its progress.
    assert any("onset/never/seed_0 episode 30/60, SR train 0.25, SR test 0.12" in line for line in lines), lines
    assert all("left" in line for line in lines)


def test_command_line_errors_are_messages_not_tracebacks(tmp_path):
    base = [sys.executable, str(SCRIPTS / "run_experiments.py"), "--dry-run", "--runs-dir", str(tmp_path)]
    unknown = subprocess.run([*base, "--conditions", "cgi"], capture_output=True, text=True, timeout=60, check=False)
    assert unknown.returncode == 2 and "Traceback" not in unknown.stderr and "no_imagination" in unknown.stderr
    elsewhere = [*base, "--experiments", "onset", "--conditions", "cgh"]
    result = subprocess.run(elsewhere, capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 1 and "Traceback" not in result.stderr and "cgh is in mechanisms" in result.stderr
