import csv
import json
import multiprocessing
import os
import pickle
import random
import shutil
import signal
import socket
import subprocess
import sys
import time

import pytest
from runs import REMOVED_AT_TODAYS_VALUES, SCRIPT, TIMEOUT, assert_same_model, saved_with, train, trained, with_saved_data

from sb3_imagine import removed
from sb3_imagine.checkpoint import latest_checkpoint
from sb3_imagine.reward.trainer import RewardFitConfig
from sb3_imagine.run_folder import (
    LOCK_FILE,
    Owner,
    RunCSVOutputFormat,
    RunFileError,
    RunFolderError,
    RunLock,
    fields_on_command_line,
    lock_owner,
    make_logger,
    read_final,
    write_json,
)
from sb3_imagine.run_settings import FOLDED_INTO_REWARD_FIT

# A tiny run with a checkpoint every 4 episodes; seed 1, --device cpu and no progress bar, none of them the defaults.
TINY = ["--n-envs", "2", "--checkpoint-freq", "4", "--eval-freq", "0", "--final-eval-episodes", "1", "--batch-size", "32"]
TINY += ["--gradient-steps", "2", "--seed", "1", "--device", "cpu", "--no-progress-bar", "--torch-threads", "1"]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A run of 24 episodes trained straight through: checkpoints 4, 8, ..., 24 (20 and 24 complete)."""
    out = tmp_path_factory.mktemp("finished") / "run"
    trained(out, *TINY, "--total-episodes", "24")
    return out


def copy_of(run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(run, out)
    return out


def monitor_rows(out):
    """Each env's monitor rows, (return, length, time), as SB3's Monitor wrote them."""
    rows = {}
    for path in sorted((out / "monitor").glob("*.monitor.csv")):
        lines = path.read_text().splitlines()
        assert lines[0].startswith("#") and lines[1] == "r,l,t"
        rows[path.name] = [tuple(float(value) for value in line.split(",")) for line in lines[2:]]
    return rows


# ---------------------------------------------------------------------------------------------------
# The lock
# ---------------------------------------------------------------------------------------------------
def _crash_holding_the_lock(folder):
    RunLock(folder).acquire()
    os.kill(os.getpid(), signal.SIGKILL)


def test_a_live_lock_refuses_a_second_owner_and_a_crashed_ones_is_taken_over(tmp_path):
    folder = tmp_path / "run"
    with RunLock(folder):
        assert lock_owner(folder) == Owner(os.getpid(), socket.gethostname())
        with pytest.raises(RunFolderError, match=rf"in use by a run still going \(pid {os.getpid()} on "):
            RunLock(folder).acquire()
    assert lock_owner(folder) is None and not (folder / LOCK_FILE).exists()
    crashed = multiprocessing.get_context("fork").Process(target=_crash_holding_the_lock, args=(folder,))
    crashed.start()
    crashed.join()
    assert crashed.exitcode == -signal.SIGKILL and (folder / LOCK_FILE).exists()  # left behind, naming a dead pid
    assert lock_owner(folder) is None
    with pytest.warns(UserWarning, match=rf"took over .*run.lock from pid {crashed.pid} on .*no longer running"):
        lock = RunLock(folder)
        assert lock.acquire() == Owner(crashed.pid, socket.gethostname())
    lock.release()


def _try_to_own(folder, start, tried, owners):
    start.wait()
    try:
        RunLock(folder).acquire()
        owners.put(os.getpid())
    except RunFolderError:
        pass
    tried.wait()  # an owner holds the lock until every process has tried


@pytest.mark.parametrize("attempt", range(3))
def test_of_processes_starting_at_once_exactly_one_owns_the_folder(tmp_path, attempt):
    context = multiprocessing.get_context("fork")
    n_processes = 6
    start, tried, owners = context.Barrier(n_processes), context.Barrier(n_processes), context.Queue()
    processes = [
        context.Process(target=_try_to_own, args=(tmp_path / "run", start, tried, owners)) for _ in range(n_processes)
    ]
    for process in processes:
        process.start()
    for process in processes:
        process.join(timeout=60)
    won = []
    while not owners.empty():
        won.append(owners.get())
    assert len(won) == 1, f"{len(won)} processes own the folder"


def test_a_live_run_refuses_a_second_run_a_resume_and_an_overwrite(tmp_path):
    out = tmp_path / "run"
    live = subprocess.Popen(
        [sys.executable, str(SCRIPT), *TINY, "--total-episodes", "2000", "--output-dir", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + TIMEOUT
    while not (out / "checkpoints" / "latest").exists() and live.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert live.poll() is None, live.communicate()[1][-3000:]
    others = {
        name: subprocess.Popen(
            [sys.executable, str(SCRIPT), *flags, "--output-dir", str(out)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for name, flags in (("second", TINY), ("resume", ["--resume"]), ("overwrite", [*TINY, "--overwrite"]))
    }
    for name, other in others.items():
        _, stderr = other.communicate(timeout=TIMEOUT)
        assert other.returncode != 0, name
        assert f"{out} is in use by a run still going (pid {live.pid} on " in stderr, (name, stderr[-3000:])
    assert live.poll() is None and (out / "checkpoints").is_dir()  # the overwrite deleted nothing
    live.terminate()  # SIGTERM: a checkpoint, then a clean stop
    stdout, stderr = live.communicate(timeout=TIMEOUT)
    assert live.returncode == 0 and "stopped by SIGTERM" in stdout, stderr[-3000:]
    assert not (out / LOCK_FILE).exists()
    episodes = int((out / "checkpoints" / "latest").read_text().split("_")[1])
    assert sum(len(rows) for rows in monitor_rows(out).values()) == episodes  # one writer, no interleaved rows


@pytest.mark.parametrize("flags", [[], ["--overwrite"]], ids=["fresh", "overwrite"])
def test_an_output_dir_that_is_a_file_is_refused_with_what_to_do(tmp_path, flags):
    (tmp_path / "notes").write_text("mine")
    for out in (tmp_path / "notes", tmp_path / "notes" / "run"):
        refused = train(out, *TINY, *flags)
        assert refused.returncode != 0 and "Traceback" not in refused.stderr, refused.stderr[-3000:]
        assert f"{out} cannot be a run folder: {tmp_path / 'notes'} is a file; choose another --output-dir" in refused.stderr
    assert (tmp_path / "notes").read_text() == "mine"


def read_only(folder, command):
    """``command`` run with ``folder`` read-only: by its mode, or for root (whom modes do not stop) in a read-only
    bind mount of its own."""
    if os.geteuid() != 0:
        folder.chmod(0o555)
        return command
    mount = 'mount --bind "$0" "$0" && mount -o remount,bind,ro "$0" && exec "$@"'
    if shutil.which("unshare") is None or subprocess.run(["unshare", "-m", "sh", "-c", mount, str(folder), "true"]).returncode:
        pytest.skip("root cannot make a read-only folder here (no mount namespace)")
    return ["unshare", "-m", "sh", "-c", mount, str(folder), *command]


def test_a_read_only_output_dir_is_refused_with_what_to_do(tmp_path):
    folder = tmp_path / "shared"
    folder.mkdir()
    for out in (folder, folder / "run"):
        command = read_only(folder, [sys.executable, str(SCRIPT), *TINY, "--output-dir", str(out)])
        refused = subprocess.run(command, capture_output=True, text=True, timeout=TIMEOUT)
        assert refused.returncode != 0 and "Traceback" not in refused.stderr, refused.stderr[-3000:]
        assert f"{out} cannot be a run folder: " in refused.stderr and "choose an --output-dir that can be" in refused.stderr
    assert list(folder.iterdir()) == []


# ---------------------------------------------------------------------------------------------------
# Killed at any point
# ---------------------------------------------------------------------------------------------------
def run_until_killed(out, flags, when):
    """Start a run, SIGKILL it once ``when(checkpoints folder)`` holds; return what it had left in the folder."""
    process = subprocess.Popen(
        [sys.executable, str(SCRIPT), *flags, "--output-dir", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    deadline = time.monotonic() + TIMEOUT
    while not when(out / "checkpoints") and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.002)
    process.kill()
    _, stderr = process.communicate(timeout=TIMEOUT)
    assert process.returncode == -signal.SIGKILL, f"ended before the kill: {stderr[-3000:]}"


def mid_checkpoint(checkpoints):
    """A checkpoint folder being written (its temporary name) after the first one."""
    return checkpoints.is_dir() and (checkpoints / "latest").exists() and any(checkpoints.glob(".model_*.tmp"))


def after(n_episodes, seconds):
    """``seconds`` after the run's ``n_episodes``-th episode ended (a round of updates is then probably going on)."""
    reached: list[float] = []

    def when(checkpoints):
        if (
            not reached
            and sum(max(len(p.read_text().splitlines()) - 2, 0) for p in checkpoints.parent.glob("monitor/*")) >= n_episodes
        ):
            reached.append(time.monotonic())
        return bool(reached) and time.monotonic() > reached[0] + seconds

    return when


@pytest.mark.parametrize("kills", [["checkpoint"], ["random", "checkpoint"]], ids="-then-".join)
def test_a_run_killed_at_any_point_resumes_to_the_end_a_straight_run_reaches(finished, tmp_path, kills):
    out = tmp_path / "run"
    draws = random.Random("-".join(kills))
    for index, kill in enumerate(kills):
        flags = [*TINY, "--total-episodes", "24"] if index == 0 else ["--resume"]
        # The random kill comes within the first 16 episodes, so that a checkpoint is still to come after it.
        when = mid_checkpoint if kill == "checkpoint" else after(draws.randint(5, 16), draws.uniform(0.0, 0.3))
        run_until_killed(out, flags, when)
        if kill == "checkpoint":
            assert list((out / "checkpoints").glob(".model_*.tmp")), "the kill came after the checkpoint was written"
    trained(out, "--resume")
    assert_same_model(finished / "model.zip", out / "model.zip")
    assert json.loads((out / "final.json").read_text())["sr"] == json.loads((finished / "final.json").read_text())["sr"]
    rows, straight_rows = monitor_rows(out), monitor_rows(finished)
    assert {name: len(r) for name, r in rows.items()} == {name: len(r) for name, r in straight_rows.items()}
    for name, env_rows in rows.items():
        assert [row[:2] for row in env_rows] == [row[:2] for row in straight_rows[name]], name  # same episodes
        times = [row[2] for row in env_rows]
        assert times == sorted(times), f"{name}: time goes backwards"
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == sorted(
        p.name for p in (finished / "checkpoints").iterdir()
    )
    assert not (out / LOCK_FILE).exists()


def _sigint_as_in_a_terminal():
    # A test run started in the background (`pytest &`) ignores SIGINT, and so would the training it starts.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_checkpoints_stops_cleanly_and_the_run_resumes_to_the_same_end(finished, tmp_path):
    out = tmp_path / "run"
    # Ctrl-C in a terminal: SIGINT to the whole process group, SubprocVecEnv workers included.
    process = subprocess.Popen(
        [sys.executable, str(SCRIPT), *TINY, "--total-episodes", "24", "--vec-env", "subproc", "--output-dir", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=_sigint_as_in_a_terminal,
    )
    deadline = time.monotonic() + TIMEOUT
    while not (out / "checkpoints" / "latest").exists() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    os.killpg(process.pid, signal.SIGINT)
    stdout, stderr = process.communicate(timeout=TIMEOUT)
    assert process.returncode == 0 and "Traceback" not in stderr, stderr[-3000:]
    assert "stopped by SIGINT after" in stdout and "--resume" in stdout and not (out / "final.json").exists()
    assert int((out / "checkpoints" / "latest").read_text().split("_")[1]) < 24
    trained(out, "--resume")
    assert_same_model(finished / "model.zip", out / "model.zip")


# ---------------------------------------------------------------------------------------------------
# Corrupt checkpoints
# ---------------------------------------------------------------------------------------------------
def truncate(path):
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def other_state(path):
    """A whole pickle of this format's number that is not a checkpoint's state."""
    with path.open("wb") as file:
        pickle.dump({"format": 1}, file)


def lose(path):
    path.unlink()


@pytest.mark.parametrize(
    "file, damage",
    [
        ("model.zip", truncate),
        ("replay_buffer.pkl", truncate),
        ("state.pkl", truncate),
        ("state.pkl", other_state),
        ("model.zip", lose),
    ],
    ids=["torn-model", "torn-buffer", "torn-state", "other-state", "lost-model"],
)
def test_a_checkpoint_that_does_not_load_is_named_and_an_older_one_resumes(finished, tmp_path, file, damage):
    out = copy_of(finished, tmp_path)
    damage(out / "checkpoints" / "model_24_episodes" / file)
    strict = train(out, "--resume", "--strict-resume")
    assert strict.returncode != 0 and "Traceback" not in strict.stderr
    assert (
        f"checkpoint model_24_episodes does not load: {out}/checkpoints/model_24_episodes/{file} does not load ("
        in strict.stderr
    )
    assert (out / "checkpoints" / "model_24_episodes").is_dir() and (out / "final.json").exists()  # left as it was
    resumed = trained(out, "--resume")
    assert f"model_24_episodes/{file} does not load" in resumed.stderr and "moved aside to model_24_episodes.unloadable-1" in (
        resumed.stderr
    )
    assert "resuming from" in resumed.stdout and "model_20_episodes (20 episodes" in resumed.stdout
    assert_same_model(finished / "model.zip", out / "model.zip")  # the 4 episodes after the older one trained again
    assert (out / "checkpoints" / "model_24_episodes.unloadable-1").is_dir()
    assert (out / "checkpoints" / "model_24_episodes.unloadable-1" / file).exists() == (damage is not lose)


def test_lost_settings_and_a_lost_latest_pointer_still_resume(finished, tmp_path):
    out = copy_of(finished, tmp_path)
    (out / "args.json").write_text('{"total_episodes": 24, "n_en')  # torn
    (out / "checkpoints" / "latest").unlink()
    resumed = trained(out, "--resume")
    assert f"{out}/args.json is torn or garbled" in resumed.stderr and "settings.json" in resumed.stderr
    assert "model_24_episodes (24 episodes" in resumed.stdout
    settings, original = json.loads((out / "args.json").read_text()), json.loads((finished / "args.json").read_text())
    assert settings == {**original, "resume": True, "output_dir": str(out)}
    assert_same_model(finished / "model.zip", out / "model.zip")


def test_a_garbled_latest_pointer_is_named_and_a_resume_points_it_at_its_checkpoint(finished, tmp_path):
    out = copy_of(finished, tmp_path)
    (out / "checkpoints" / "latest").write_bytes(b"\x80\x9f\xff\n")
    with pytest.raises(FileNotFoundError, match=r"checkpoints/latest is garbled \(not a checkpoint folder's name\)"):
        latest_checkpoint(out / "checkpoints")
    (out / "checkpoints" / "latest").write_text("../model_24_episodes\n")
    with pytest.raises(FileNotFoundError, match=r"names '../model_24_episodes', which is not a complete checkpoint of"):
        latest_checkpoint(out / "checkpoints")
    (out / "checkpoints" / "latest").write_bytes(b"\x80\x9f\xff\n")
    resumed = trained(out, "--resume")  # a finished run: nothing to train, so no checkpoint is written
    assert "trained 24 episodes" in resumed.stdout
    assert latest_checkpoint(out / "checkpoints") == out / "checkpoints" / "model_24_episodes"


def test_with_no_checkpoint_that_loads_the_message_names_each_and_deletes_nothing(finished, tmp_path):
    out = copy_of(finished, tmp_path)
    for episodes in (20, 24):
        truncate(out / "checkpoints" / f"model_{episodes}_episodes" / "state.pkl")
    (out / "checkpoints" / "latest").unlink()
    refused = train(out, "--resume")
    assert refused.returncode != 0 and "Traceback" not in refused.stderr
    assert "model_24_episodes/state.pkl does not load" in refused.stderr and "model_20_episodes/state.pkl" in refused.stderr
    assert "4 older ones keep model.zip only" in refused.stderr
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == [f"model_{n}_episodes" for n in (12, 16, 20, 24, 4, 8)]


# ---------------------------------------------------------------------------------------------------
# Resuming with flags
# ---------------------------------------------------------------------------------------------------
def test_fields_on_the_command_line_are_what_was_typed_whatever_the_value():
    names = ["seed", "n_envs", "progress_bar", "device"]
    argv = ["--seed", "0", "--n_envs=6", "--no-progress-bar", "--output-dir", "--device"]
    assert fields_on_command_line(argv, names) == {"seed", "n_envs", "progress_bar", "device"}
    assert fields_on_command_line(["--resume", "0", "seed"], names) == set()


def test_resume_compares_every_flag_typed_and_applies_allowed_ones_at_their_default(finished, tmp_path):
    out = copy_of(finished, tmp_path)
    refused = train(out, "--resume", "--seed", "0", "--batch-size", "1536", "--n-envs", "6")
    assert refused.returncode != 0
    assert "--n-envs 6 (the run's: 2), --seed 0 (the run's: 1), --batch-size 1536 (the run's: 32)" in refused.stderr
    same = train(out, "--resume", "--seed", "1", "--progress-bar", "--device", "auto")  # the run's seed: accepted
    assert same.returncode == 0, same.stderr[-3000:]
    settings = json.loads((out / "args.json").read_text())
    assert (settings["progress_bar"], settings["device"], settings["seed"]) == (True, "auto", 1)


def test_a_run_made_with_settings_that_left_the_package_resumes_at_their_values_of_today_only(finished, tmp_path):
    out = copy_of(finished, tmp_path)
    settings = json.loads((out / "args.json").read_text())
    (out / "args.json").write_text(json.dumps({**settings, "future_fraction": 0.25, "n_steps": 3}))
    refused = train(out, "--resume", "--total-episodes", "28")
    assert refused.returncode != 0 and "Traceback" not in refused.stderr
    assert (
        f"the run was made with --future-fraction 0.25, --n-steps 3, which left sb3_imagine: resume it with the package "
        f"at commit {removed.COMMIT}" in refused.stderr
    )
    # A run as an older package wrote it, at the values that are its behaviour now: its settings, its checkpoint's
    # settings and saved model, resumed from the older checkpoint, end where the run itself ended.
    (out / "args.json").write_text(json.dumps({**settings, **removed.SETTINGS}))
    shutil.rmtree(out / "checkpoints" / "model_24_episodes")
    older = out / "checkpoints" / "model_20_episodes"
    (older / "settings.json").write_text(json.dumps({**json.loads((older / "settings.json").read_text()), **removed.SETTINGS}))
    with_saved_data(older / "model.zip", tmp_path / "model.zip", saved_with(REMOVED_AT_TODAYS_VALUES))
    shutil.move(tmp_path / "model.zip", older / "model.zip")
    resumed = trained(out, "--resume")
    assert "model_20_episodes (20 episodes" in resumed.stdout and "Warning" not in resumed.stderr
    assert_same_model(finished / "model.zip", out / "model.zip")
    assert not set(json.loads((out / "args.json").read_text())) & set(removed.SETTINGS)


def test_a_run_saved_with_the_reward_fits_former_flags_resumes_with_the_recipe_they_make(finished, tmp_path):
    out = copy_of(finished, tmp_path)
    settings = {name: value for name, value in json.loads((out / "args.json").read_text()).items() if name != "reward_fit"}
    release = {"reward_learning_rate": 0.001, "reward_weight_decay": 0.0, "reward_lr_drops": 0, "reward_patience": 15}
    (out / "args.json").write_text(json.dumps({**settings, **release}))
    resumed = trained(out, "--resume")
    assert "trained 24 episodes" in resumed.stdout
    saved = json.loads((out / "args.json").read_text())
    assert not set(saved) & set(FOLDED_INTO_REWARD_FIT)
    assert saved["reward_fit"] == "agent:learning_rate=0.001,weight_decay=0.0,lr_drops=0"
    assert RewardFitConfig.of(saved["reward_fit"]) == RewardFitConfig.release()


# ---------------------------------------------------------------------------------------------------
# Torn files and a full disk
# ---------------------------------------------------------------------------------------------------
def test_a_full_disk_leaves_the_old_file_whole_and_nothing_else(tmp_path, monkeypatch):
    path = tmp_path / "final.json"
    write_json(path, {"sr": {"train": 0.5}})

    def full(descriptor):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError, match="No space left"):
        write_json(path, {"sr": {"train": 0.75}})
    assert read_final(tmp_path) == {"sr": {"train": 0.5}} and os.listdir(tmp_path) == ["final.json"]


@pytest.mark.parametrize("text", ["", '{"sr": {"train": 0.', "[1, 2]"], ids=["empty", "torn", "not-an-object"])
def test_a_torn_result_file_is_named_not_taken_for_a_finished_run(tmp_path, text):
    (tmp_path / "final.json").write_text(text)
    with pytest.raises(RunFileError, match=rf"{tmp_path}/final.json is (torn|garbled)"):
        read_final(tmp_path)
    assert read_final(tmp_path / "elsewhere") is None


# os.fsync raises ENOSPC for final.json's temporary file: the disk fills up as the results are written.
FULL_DISK_AT_FINAL_JSON = """
import os, runpy, sys
fsync = os.fsync
def full_at_final_json(descriptor):
    if ".final.json." in os.readlink(f"/proc/self/fd/{descriptor}"):
        raise OSError(28, "No space left on device")
    fsync(descriptor)
os.fsync = full_at_final_json
sys.argv = sys.argv[1:]
runpy.run_path(sys.argv[0], run_name="__main__")
"""


@pytest.mark.skipif(not os.path.isdir("/proc/self/fd"), reason="finds the file being written through /proc")
def test_a_full_disk_at_the_results_fails_clearly_and_resume_writes_them(finished, tmp_path, import_script):
    out = copy_of(finished, tmp_path)
    command = [sys.executable, "-c", FULL_DISK_AT_FINAL_JSON, str(SCRIPT), "--resume", "--output-dir", str(out)]
    full = subprocess.run(command, capture_output=True, text=True, timeout=TIMEOUT)
    assert full.returncode != 0 and "Traceback" not in full.stderr
    assert "No space left on device" in full.stderr and f"--output-dir {out} --resume" in full.stderr
    assert not (out / "final.json").exists() and not list(out.glob(".final.json*"))
    runner = import_script("run_experiments")
    assert not runner.Run("onset", "never", 1, out, []).done
    trained(out, "--resume")
    assert read_final(out)["sr"] == read_final(finished)["sr"]


# ---------------------------------------------------------------------------------------------------
# progress.csv
# ---------------------------------------------------------------------------------------------------
def test_the_csv_log_continues_from_the_checkpoint_without_a_torn_row(tmp_path):
    log = tmp_path / "progress.csv"
    # A row past the checkpoint, then one a kill cut short: "0.2,3" of "0.2,400" (the timestep column last, as it can be).
    log.write_text("train/loss,time/total_timesteps\n0.5,100\n0.4,200\n0.3,300\n0.2,3")
    output = RunCSVOutputFormat(log, max_timesteps=300)
    assert log.read_text() == "train/loss,time/total_timesteps\n0.5,100\n0.4,200\n0.3,300\n"
    output.close()
    output = RunCSVOutputFormat(log, max_timesteps=200)
    output.write({"time/total_timesteps": 300, "train/loss": 0.25, "imagine/n_known": 7}, {})  # a new column
    output.close()
    with log.open() as file:
        rows = list(csv.reader(file))
    assert rows == [
        ["train/loss", "time/total_timesteps", "imagine/n_known"],
        ["0.5", "100", ""],
        ["0.4", "200", ""],
        ["0.25", "300", "7"],
    ]


def test_a_new_column_rewrites_the_log_whole_or_not_at_all(tmp_path, monkeypatch):
    log = tmp_path / "progress.csv"
    output = RunCSVOutputFormat(log)
    output.write({"time/total_timesteps": 100, "train/loss": 0.5}, {})
    before = log.read_text()

    def full(descriptor):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError, match="No space left"):
        output.write({"time/total_timesteps": 200, "train/loss": 0.4, "eval/sr_train": 0.1}, {})
    assert log.read_text() == before


def test_a_row_dumped_without_its_timesteps_is_placed_at_its_step_and_kept_up_to_the_checkpoint(tmp_path):
    logger = make_logger(tmp_path)
    logger.record("eval/sr_train", 0.25)
    logger.dump(1000)  # an evaluation's row: no time/total_timesteps recorded
    logger.record("time/total_timesteps", 1500)
    logger.record("train/critic_loss", 0.5)
    logger.dump(1500)  # SB3's own row
    logger.record("eval/sr_train", 0.5)
    logger.dump(2000)  # an evaluation after the checkpoint at 1500
    logger.close()
    make_logger(tmp_path, continue_from=1500).close()
    with (tmp_path / "progress.csv").open() as file:
        rows = [(row["time/total_timesteps"], row["eval/sr_train"]) for row in csv.DictReader(file)]
    assert rows == [("1000", "0.25"), ("1500", "")]


# Evaluations every 20 episodes, checkpoints every 32; SB3's logger writes its own row every 120 episodes.
PROGRESS = ["--n-envs", "2", "--eval-freq", "20", "--eval-episodes", "1", "--final-eval-episodes", "1"]
PROGRESS += ["--checkpoint-freq", "32", "--batch-size", "32", "--gradient-steps", "2", "--imagination-onset", "4"]
PROGRESS += ["--first-reward-update", "16", "--reward-fit", "agent:n_batches_per_epoch=4,max_epochs=2"]
PROGRESS += ["--no-progress-bar", "--torch-threads", "1"]


def progress_rows(out):
    """(env steps, IC episodes) of each evaluation's row of progress.csv, and the env steps of every row."""
    path = out / "progress.csv"
    rows = list(csv.DictReader(path.read_text().splitlines())) if path.exists() else []
    evaluations = [
        (row.get("time/total_timesteps"), row["eval/ic_n_episodes"]) for row in rows if row.get("eval/ic_n_episodes")
    ]
    return evaluations, [row.get("time/total_timesteps") for row in rows]


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    """A run of 128 episodes, past SB3's first row of progress.csv."""
    out = tmp_path_factory.mktemp("logged") / "run"
    trained(out, *PROGRESS, "--total-episodes", "128")
    return out


def test_progress_csv_keeps_every_evaluation_of_a_run_resumed_to_a_larger_budget(logged, tmp_path):
    out = copy_of(logged, tmp_path)
    trained(out, "--resume", "--total-episodes", "136")
    evaluations, steps = progress_rows(out)
    assert evaluations == progress_rows(logged)[0]
    assert [float(n) for _, n in evaluations] == [20, 40, 60, 80, 100, 120]
    assert steps == sorted(steps, key=float)


def test_progress_csv_after_a_kill_between_an_evaluation_and_a_checkpoint_holds_each_evaluation_once(logged, tmp_path):
    out = tmp_path / "run"
    # Killed after the evaluation at 40 episodes, before the checkpoint at 64: the run resumes from 32.
    run_until_killed(out, [*PROGRESS, "--total-episodes", "64"], lambda _: len(progress_rows(out)[0]) >= 2)
    assert (out / "checkpoints" / "latest").read_text() == "model_32_episodes\n"
    trained(out, "--resume")
    evaluations, steps = progress_rows(out)
    assert [float(n) for _, n in evaluations] == [20, 40, 60]
    assert evaluations == progress_rows(logged)[0][:3]  # as a run never stopped logs them
    assert steps == sorted(steps, key=float)
