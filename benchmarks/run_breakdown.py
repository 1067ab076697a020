"""Where a short training run's CPU time goes: rollouts, gradient steps, relabelling, reward fits, evaluations.

Runs ``examples/train_imagine.py`` in this process with its flags (after ``--``), timing the pieces by wrapping
their methods (benchmark only): CPU seconds of this process (all its threads) and wall-clock seconds of each,
exclusive of the pieces nested in it (a reward fit and a periodic evaluation run inside a rollout's callbacks,
the relabelling inside a gradient step's sampling).

    python benchmarks/run_breakdown.py                                   # 1,200 episodes at batch 512, 1 thread
    python benchmarks/run_breakdown.py -- --total-episodes 2400 --batch-size 1536 --torch-threads 2
"""

from __future__ import annotations

import argparse
import platform
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import torch as th
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "examples"))
import train_imagine

from sb3_imagine import evaluation
from sb3_imagine.buffers import ImagineReplayBuffer
from sb3_imagine.ddpg import ImagineDDPG
from sb3_imagine.reward.trainer import RewardTrainer
from sb3_imagine.run_settings import Args

DEFAULT_FLAGS = [
    "--total-episodes", "1200", "--batch-size", "512", "--eval-freq", "600", "--eval-episodes", "2",
    "--final-eval-episodes", "2", "--checkpoint-freq", "0", "--torch-threads", "1", "--no-progress-bar",
]  # fmt: skip
CPU, WALL = 0, 1


def time_method(totals: dict[str, list[float]], owner: object, name: str, label: str) -> None:
    """Wrap ``owner.name`` (a class's method or a module's function) so that each call adds its CPU and wall-clock
    seconds to ``totals[label]``."""
    function = getattr(owner, name)

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        cpu, wall = time.process_time(), time.perf_counter()
        try:
            return function(*args, **kwargs)
        finally:
            totals[label][CPU] += time.process_time() - cpu
            totals[label][WALL] += time.perf_counter() - wall

    setattr(owner, name, wrapper)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "train_flags", nargs=argparse.REMAINDER, help="examples/train_imagine.py's flags, after --, over the defaults"
    )
    flags = [flag for flag in parser.parse_args().train_flags if flag != "--"]
    with tempfile.TemporaryDirectory() as folder:
        args = tyro.cli(Args, args=[*DEFAULT_FLAGS, *flags, "--output-dir", folder, "--overwrite"])
        totals: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0])
        pieces: list[tuple[object, str, str]] = [
            (ImagineDDPG, "collect_rollouts", "rollouts"),
            (ImagineDDPG, "train", "train"),
            (ImagineReplayBuffer, "sample", "sample"),
            (ImagineReplayBuffer, "_refresh_decisions", "rescoring"),
            (RewardTrainer, "fit", "reward fits"),
            (evaluation.GoalEvalCallback, "evaluate", "periodic evaluations"),
            (train_imagine, "evaluate_agent", "final evaluation"),  # the name train_imagine calls
        ]
        for owner, name, label in pieces:
            time_method(totals, owner, name, label)
        cpu_start, wall_start = time.process_time(), time.perf_counter()
        train_imagine.main(args)
        cpu_total, wall_total = time.process_time() - cpu_start, time.perf_counter() - wall_start

    def exclusive(outer: str, *inner: str) -> list[float]:
        return [totals[outer][i] - sum(totals[name][i] for name in inner) for i in (CPU, WALL)]

    rows = {
        "rollouts (envs, acting, callbacks)": exclusive("rollouts", "reward fits", "periodic evaluations"),
        "gradient steps (updates)": exclusive("train", "sample"),
        "relabelling (sampling, goals)": exclusive("sample", "rescoring"),
        "decision-cache rescoring (R)": totals["rescoring"],
        "reward fits": totals["reward fits"],
        "periodic evaluations": totals["periodic evaluations"],
        "final evaluation": totals["final evaluation"],
    }
    counted = [sum(row[i] for row in rows.values()) for i in (CPU, WALL)]
    rows["other (set-up, saving)"] = [cpu_total - counted[CPU], wall_total - counted[WALL]]
    amx = any(bool(getattr(th.cpu, n, lambda: False)()) for n in ("_is_amx_tile_supported", "_is_avx512_bf16_supported"))
    print(
        f"machine: {platform.machine()}, {'AMX / AVX512-BF16' if amx else 'AVX2 only (no fast bf16)'}, "
        f"{args.torch_threads} torch thread(s); {args.total_episodes} episodes, batch {args.batch_size}"
    )
    print(f"{'piece':38s} {'CPU s':>8s} {'share':>6s} {'wall s':>8s}")
    for name, (cpu, wall) in rows.items():
        print(f"{name:38s} {cpu:8.1f} {cpu / cpu_total:6.1%} {wall:8.1f}")
    print(f"{'total':38s} {cpu_total:8.1f} {1:6.0%} {wall_total:8.1f}")


if __name__ == "__main__":
    main()
