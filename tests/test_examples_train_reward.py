"""Smoke test of examples/train_reward.py: a tiny budget, run as a user would, in a subprocess."""

import json
import math
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "examples" / "train_reward.py"


def test_train_reward_runs_and_writes_figures(tmp_path: Path) -> None:
    output, weights = tmp_path / "out" / "reward.json", tmp_path / "out" / "reward.pt"
    tiny_budget = [
        "--total-episodes", "60",
        "--n-fits", "2",
        "--max-epochs", "2",
        "--n-batches-per-epoch", "3",
        "--batch-size", "64",
        "--eval-episodes", "20",
        "--n-test-episodes-per-goal", "1",
    ]  # fmt: skip
    command = [sys.executable, str(SCRIPT), *tiny_budget, "--torch-threads", "1", "--output-dir", str(tmp_path / "out")]
    completed = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert completed.returncode == 0, completed.stderr
    summary = json.loads(output.read_text())
    assert summary["memory_size"] == 60
    assert len(summary["fits"]) == 2
    assert set(summary["metrics"]) == {"train", "test (no flower)", "flower"}
    for metrics in summary["metrics"].values():
        assert set(metrics) == {"f1", "precision", "recall"}
        assert math.isnan(metrics["f1"]) or 0.0 <= metrics["f1"] <= 1.0
    assert weights.stat().st_size > 0
    assert "test (no flower)" in completed.stdout
