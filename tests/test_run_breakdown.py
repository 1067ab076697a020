"""benchmarks/run_breakdown.py on a tiny run: its segments cover the run and add up to its whole-run table."""

import csv
import subprocess
import sys
from pathlib import Path

import pytest
from runs import TIMEOUT

SCRIPT = Path(__file__).parents[1] / "benchmarks" / "run_breakdown.py"
# 60 episodes in rounds of 4 (2 envs x 2 episodes), a one-epoch reward fit at 24 (then R's rescoring) and evaluations
# of the go goals only, at 24 and 48: every piece runs, in a few seconds.
FLAGS = ["--total-episodes", "60", "--n-envs", "2", "--batch-size", "32", "--gradient-steps", "2", "--goal-family", "go"]
FLAGS += ["--eval-freq", "24", "--eval-episodes", "1", "--final-eval-episodes", "1", "--first-reward-update", "24"]
FLAGS += ["--reward-update-freq", "1000", "--reward-fit", "agent:n_batches_per_epoch=2,max_epochs=1"]


def test_segments_cover_the_run_and_add_up_to_its_totals(tmp_path):
    path = tmp_path / "segments.csv"
    command = [sys.executable, str(SCRIPT), "--segment-episodes", "24", "--csv", str(path), "--", *FLAGS]
    result = subprocess.run(command, capture_output=True, text=True, timeout=TIMEOUT)
    assert result.returncode == 0, result.stderr[-3000:]
    with path.open() as file:
        segments = list(csv.DictReader(file))
    # Two whole segments and the last, partial one; each ends with its episodes' 50 transitions stored.
    assert [(int(s["first_episode"]), int(s["last_episode"])) for s in segments] == [(0, 24), (24, 48), (48, 60)]
    assert [int(s["transitions"]) for s in segments] == [24 * 50, 48 * 50, 60 * 50]
    assert all(int(s["n_known"]) > 0 and int(s["memory_states"]) > 0 for s in segments)
    # The whole-run table (piece, CPU s, share, wall s) lists the pieces in the CSV's order, then the total.
    lines = result.stdout.splitlines()
    header = next(index for index, line in enumerate(lines) if line.startswith("piece "))
    pieces = [name.removesuffix("_cpu_s") for name in segments[0] if name.endswith("_cpu_s")]
    whole = [line[38:].split() for line in lines[header + 1 : header + 1 + len(pieces)]]
    assert lines[header + len(pieces)].startswith("total ")
    for piece, (cpu, _, wall) in zip(pieces, whole, strict=True):
        # The table rounds to 0.1 s, the CSV to 0.001 s.
        assert sum(float(s[f"{piece}_cpu_s"]) for s in segments) == pytest.approx(float(cpu), abs=0.06), piece
        assert sum(float(s[f"{piece}_wall_s"]) for s in segments) == pytest.approx(float(wall), abs=0.06), piece
    assert float(whole[-1][0]) > 1  # the run took time: the sums are not of zeros
    assert "last segment's CPU / the second's" in result.stdout
