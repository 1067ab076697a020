"""scripts/demo_report.py: the learning curve and the GIF of a run's agent beside the shipped one, and their table."""

import shutil
import subprocess
import sys
from pathlib import Path

from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "demo_report.py"
SHIPPED_RUN = ROOT / "results" / "runs" / "onset" / "early" / "seed_1"  # the run that trained the shipped agent


def report(*arguments: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *arguments], capture_output=True, text=True, timeout=300)


def shipped_run_folder(folder: Path, with_eval_csv: bool = True) -> Path:
    """A run folder as train_imagine.py leaves it: the shipped agent's own run, its model and its files."""
    folder.mkdir()
    shutil.copy(ROOT / "pretrained" / "imagine.zip", folder / "model.zip")
    shutil.copy(SHIPPED_RUN / "final.json", folder / "final.json")
    if with_eval_csv:
        shutil.copy(SHIPPED_RUN / "eval.csv", folder / "eval.csv")
    return folder


def test_report_plots_the_curve_gifs_both_agents_on_the_same_scenes_and_prints_the_table(tmp_path):
    run = shipped_run_folder(tmp_path / "run")
    result = report("--run-dir", str(run), "--goals", "go left", "grasp red tree", "--fps", "5")
    assert result.returncode == 0, result.stderr
    with Image.open(run / "learning_curve.png") as curve:
        assert curve.format == "PNG" and curve.width > 300
    with Image.open(run / "beside_shipped.gif") as gif:
        # Two agents side by side; per goal the reset, 50 steps and the last frame held a second, at 200 ms a frame.
        width = gif.width
        durations = []
        for index in range(gif.n_frames):
            gif.seek(index)
            durations.append(gif.info["duration"])
        # The same agent on the same scene: both halves of the last frame are the same picture.
        gif.seek(gif.n_frames - 1)
        last = gif.convert("RGB")
    assert sum(durations) == 2 * (51 + 5) * 200
    left, right = last.crop((0, 30, width // 2, last.height)), last.crop((width // 2, 30, width, last.height))
    assert left.tobytes() == right.tobytes()
    lines = result.stdout.splitlines()
    assert lines[0].split() == ["this", "run", "(7,200", "episodes)", "shipped", "(7,200", "episodes)"]
    assert lines[1].split() == ["SR", "train", "goals", "0.72", "0.72"]  # final.json's, for both
    assert any(line.split()[:3] == ["SR", "grasp", "(train)"] for line in lines)
    assert any(line.startswith("R's F1 (test)") for line in lines)
    gif_line = next(line for line in lines if line.startswith("GIF successes"))
    assert gif_line.count(" of 2") == 2
    assert f"learning curve: {run / 'learning_curve.png'}" in result.stdout and str(run / "beside_shipped.gif") in lines[-1]


def test_report_without_periodic_evaluations_plots_the_final_one(tmp_path):
    run = shipped_run_folder(tmp_path / "run", with_eval_csv=False)
    result = report("--run-dir", str(run), "--goals", "go left", "--fps", "1")
    assert result.returncode == 0, result.stderr
    assert (run / "learning_curve.png").is_file() and (run / "beside_shipped.gif").is_file()


def test_report_refuses_an_unfinished_run_and_unknown_words(tmp_path):
    run = shipped_run_folder(tmp_path / "run")
    (run / "final.json").unlink()
    result = report("--run-dir", str(run))
    assert result.returncode != 0 and f"missing {run / 'final.json'}" in result.stderr and "Traceback" not in result.stderr
    run = shipped_run_folder(tmp_path / "other")
    result = report("--run-dir", str(run), "--goals", "grasp red unicorn")
    assert result.returncode != 0 and "unknown word 'unicorn'" in result.stderr
    assert not (run / "learning_curve.png").exists()


def test_report_sets_the_run_beside_the_release_s_agent_with_its_figures(tmp_path):
    run = shipped_run_folder(tmp_path / "run", with_eval_csv=False)
    release = ROOT / "pretrained" / "imagine_2020_release.zip"
    result = report("--run-dir", str(run), "--shipped-model", str(release), "--goals", "grow red tree", "--fps", "1")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0].split() == ["this", "run", "(7,200", "episodes)", "shipped", "(96,000", "episodes)"]
    assert lines[1].split() == ["SR", "train", "goals", "0.72", "0.99"]  # imagine_2020_release.final.json's
