"""Where a short training run's CPU time goes: rollouts, gradient steps, relabelling, reward fits, evaluations.

Runs ``examples/train_imagine.py`` in this process with its flags (after ``--``), timing the pieces by wrapping
their methods (benchmark only): CPU seconds of this process (all its threads) and wall-clock seconds of each,
exclusive of the pieces nested in it (a reward fit and a periodic evaluation run inside a rollout's callbacks,
the relabelling inside a gradient step's sampling).

It prints them for the whole run, then per segment of ``--segment-episodes`` episodes (0-N, N-2N, ..., the last one
partial where the run is not a whole number of segments), with the sizes that drive the costs at each segment's end:
transitions in the replay buffer, known and imagined goals, states in the reward memory. A segment ends when the first
round of rollouts after its last episode starts, so it holds the reward fit and the evaluation at its last episode and
the gradient steps after them; the first also holds the set-up, the last the saving and the final evaluation.
``--csv`` writes the segments' table; ``--keep-run DIR`` keeps the run's folder (eval.csv, progress.csv, final.json).

    python benchmarks/run_breakdown.py                                   # 1,200 episodes at batch 512, 1 thread
    python benchmarks/run_breakdown.py -- --total-episodes 2400 --batch-size 1536 --torch-threads 2
    python benchmarks/run_breakdown.py --segment-episodes 1200 --csv breakdown.csv -- --total-episodes 7200
"""

from __future__ import annotations

import argparse
import csv
import itertools
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, NamedTuple

import torch as th
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "examples"))
import train_imagine

from sb3_imagine import evaluation
from sb3_imagine.buffers import ImagineReplayBuffer
from sb3_imagine.callbacks import LearnedRewardCallback
from sb3_imagine.ddpg import ImagineDDPG
from sb3_imagine.reward.trainer import RewardTrainer
from sb3_imagine.run_settings import Args

DEFAULT_FLAGS = [
    "--total-episodes", "1200", "--batch-size", "512", "--eval-freq", "600", "--eval-episodes", "2",
    "--final-eval-episodes", "2", "--checkpoint-freq", "0", "--torch-threads", "1", "--no-progress-bar",
]  # fmt: skip
CPU, WALL = 0, 1
# The rows of the breakdown: their names in the CSV and their labels in the tables.
ROWS = {
    "rollouts": "rollouts (envs, acting, callbacks)",
    "updates": "gradient steps (updates)",
    "relabelling": "relabelling (sampling, goals)",
    "rescoring": "decision-cache rescoring (R)",
    "reward_fits": "reward fits",
    "periodic_evaluations": "periodic evaluations",
    "final_evaluation": "final evaluation",
    "other": "other (set-up, saving)",
}
SIZES = {
    "transitions": "transitions in the replay buffer",
    "n_known": "known goals",
    "n_imagined": "imagined goals",
    "memory_states": "states in the reward memory",
}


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


class Snapshot(NamedTuple):
    """The timed totals so far and the sizes that drive the costs, at a segment's end (or the run's start)."""

    episodes: int
    cpu: float  # time.process_time()
    wall: float  # time.perf_counter()
    totals: dict[str, tuple[float, float]]
    sizes: dict[str, int]


class SegmentSnapshots:
    """Snapshots of the run: at its start (on construction), at the first round of rollouts after every ``n_episodes``
    episodes (by wrapping ``LearnedRewardCallback._on_rollout_start``, called once per round, when every piece timed so
    far has returned) and at its end (:meth:`take`).

    :param totals: the timed pieces' CPU and wall-clock seconds so far, as :func:`time_method` adds them
    :param n_episodes: episodes per segment
    """

    def __init__(self, totals: dict[str, list[float]], n_episodes: int) -> None:
        self.totals, self.n_episodes = totals, n_episodes
        self.reward: LearnedRewardCallback | None = None  # the run's, seen at its first round
        self.snapshots = [self.take()]
        on_rollout_start = LearnedRewardCallback._on_rollout_start

        def wrapper(callback: LearnedRewardCallback) -> None:
            self.reward = callback
            if callback.n_episodes >= len(self.snapshots) * self.n_episodes:
                self.snapshots.append(self.take())
            on_rollout_start(callback)

        LearnedRewardCallback._on_rollout_start = wrapper  # type: ignore[method-assign]

    def take(self) -> Snapshot:
        """The totals and the sizes now."""
        reward, sizes = self.reward, dict.fromkeys(SIZES, 0)
        if reward is not None:
            sizes = {
                "transitions": reward.model.replay_buffer.size(),
                "n_known": len(reward.known_goals),
                "n_imagined": len(reward.imagined_goals),
                "memory_states": len(reward.memory),
            }
        totals = {label: (cpu, wall) for label, (cpu, wall) in self.totals.items()}
        return Snapshot(reward.n_episodes if reward else 0, time.process_time(), time.perf_counter(), totals, sizes)


def breakdown(start: Snapshot, end: Snapshot) -> dict[str, list[float]]:
    """CPU and wall-clock seconds of each of :data:`ROWS` between two snapshots, and of the whole ("total")."""
    spent = {label: [end.totals[label][i] - start.totals[label][i] for i in (CPU, WALL)] for label in end.totals}

    def exclusive(outer: str, *inner: str) -> list[float]:
        return [spent[outer][i] - sum(spent[name][i] for name in inner) for i in (CPU, WALL)]

    rows = {
        "rollouts": exclusive("rollouts", "reward fits", "periodic evaluations"),
        "updates": exclusive("train", "sample"),
        "relabelling": exclusive("sample", "rescoring"),
        "rescoring": spent["rescoring"],
        "reward_fits": spent["reward fits"],
        "periodic_evaluations": spent["periodic evaluations"],
        "final_evaluation": spent["final evaluation"],
    }
    total = [end.cpu - start.cpu, end.wall - start.wall]
    rows["other"] = [total[i] - sum(row[i] for row in rows.values()) for i in (CPU, WALL)]
    rows["total"] = total
    return rows


class Segment(NamedTuple):
    """A segment of the run: the snapshots at its start and end, and the breakdown between them."""

    start: Snapshot
    end: Snapshot
    rows: dict[str, list[float]]


def print_segments(segments: list[Segment], n_episodes: int) -> None:
    print(f"\nper segment of {n_episodes} episodes: CPU s (wall s), then the sizes at the segment's end")
    print(f"{'episodes':38s}" + "".join(f"{f'{start.episodes}-{end.episodes}':>16s}" for start, end, _ in segments))
    for name, label in [*ROWS.items(), ("total", "total")]:
        print(f"{label:38s}" + "".join(f"{f'{s.rows[name][CPU]:.1f} ({s.rows[name][WALL]:.1f})':>16s}" for s in segments))
    for name, label in SIZES.items():
        print(f"{label:38s}" + "".join(f"{s.end.sizes[name]:16d}" for s in segments))
    if len(segments) >= 3:  # against the second: the first holds the set-up
        second, last = segments[1].rows, segments[-1].rows
        training = [rows["total"][CPU] - rows["final_evaluation"][CPU] for rows in (second, last)]
        print(
            f"last segment's CPU / the second's: {last['total'][CPU] / second['total'][CPU]:.2f} "
            f"({training[1] / training[0]:.2f} without the final evaluation)"
        )


def write_csv(path: Path, segments: list[Segment]) -> None:
    """One row per segment: its episodes, each row's CPU and wall-clock seconds, the sizes at its end."""
    names = [*ROWS, "total"]
    with path.open("w", newline="") as file:
        writer = csv.writer(file)
        seconds = [f"{name}_{unit}" for name in names for unit in ("cpu_s", "wall_s")]
        writer.writerow(["first_episode", "last_episode", *seconds, *SIZES])
        for start, end, rows in segments:
            seconds = [f"{rows[name][i]:.3f}" for name in names for i in (CPU, WALL)]
            writer.writerow([start.episodes, end.episodes, *seconds, *(end.sizes[name] for name in SIZES)])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--segment-episodes", type=int, default=1200, help="episodes per segment of the per-segment breakdown")
    parser.add_argument("--csv", type=Path, default=None, help="write the per-segment breakdown to this CSV file")
    parser.add_argument(
        "--keep-run", type=Path, default=None, help="write the run's folder here (default: a temporary one, removed)"
    )
    parser.add_argument(
        "train_flags", nargs=argparse.REMAINDER, help="examples/train_imagine.py's flags, after --, over the defaults"
    )
    options = parser.parse_args()
    if options.segment_episodes < 1:
        parser.error(f"--segment-episodes {options.segment_episodes}: a segment needs at least 1 episode")
    flags = [flag for flag in options.train_flags if flag != "--"]
    with tempfile.TemporaryDirectory() as temporary:
        # A kept run's folder is never overwritten: the run refuses a folder that holds one.
        folder = (
            ["--output-dir", temporary, "--overwrite"] if options.keep_run is None else ["--output-dir", str(options.keep_run)]
        )
        args = tyro.cli(Args, args=[*DEFAULT_FLAGS, *flags, *folder])
        pieces: list[tuple[object, str, str]] = [
            (ImagineDDPG, "collect_rollouts", "rollouts"),
            (ImagineDDPG, "train", "train"),
            (ImagineReplayBuffer, "sample", "sample"),
            (ImagineReplayBuffer, "_refresh_decisions", "rescoring"),
            (RewardTrainer, "fit", "reward fits"),
            (evaluation.GoalEvalCallback, "evaluate", "periodic evaluations"),
            (train_imagine, "evaluate_agent", "final evaluation"),  # the name train_imagine calls
        ]
        totals = {label: [0.0, 0.0] for _, _, label in pieces}
        for owner, name, label in pieces:
            time_method(totals, owner, name, label)
        watched = SegmentSnapshots(totals, options.segment_episodes)
        train_imagine.main(args)
        snapshots = [*watched.snapshots, watched.take()]

    rows = breakdown(snapshots[0], snapshots[-1])
    cpu_total, wall_total = rows.pop("total")
    amx = any(bool(getattr(th.cpu, n, lambda: False)()) for n in ("_is_amx_tile_supported", "_is_avx512_bf16_supported"))
    print(
        f"machine: {platform.machine()}, {'AMX / AVX512-BF16' if amx else 'AVX2 only (no fast bf16)'}, "
        f"{args.torch_threads} torch thread(s); {args.total_episodes} episodes, batch {args.batch_size}"
    )
    print(f"{'piece':38s} {'CPU s':>8s} {'share':>6s} {'wall s':>8s}")
    for name, (cpu, wall) in rows.items():
        print(f"{ROWS[name]:38s} {cpu:8.1f} {cpu / cpu_total:6.1%} {wall:8.1f}")
    print(f"{'total':38s} {cpu_total:8.1f} {1:6.0%} {wall_total:8.1f}")

    segments = [Segment(start, end, breakdown(start, end)) for start, end in itertools.pairwise(snapshots)]
    print_segments(segments, options.segment_episodes)
    if options.csv is not None:
        write_csv(options.csv, segments)


if __name__ == "__main__":
    main()
