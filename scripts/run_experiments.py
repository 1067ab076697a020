"""Run the paper's experiments: conditions x seeds, one ``train_imagine.py`` process per run.

    python scripts/run_experiments.py --dry-run                         # list the commands of every run
    python scripts/run_experiments.py --experiments onset --seeds 0 1 2 # Fig. 3: imagination onset
    python scripts/run_experiments.py --conditions cgh random --total-episodes 12000 --max-parallel 2
    python scripts/run_experiments.py --backend ray                     # the same runs as Ray tasks

Each run writes ``<runs-dir>/<experiment>/<condition>/seed_<k>/`` (what ``train_imagine.py`` writes,
plus ``train.log``, its stdout and stderr). Every ``--status-freq`` seconds (5 minutes) the runner prints a
status line: runs finished, each running run's episode (from its ``monitor/`` files) and latest success rates
(from its ``eval.csv``), and an estimate of the time left. The runner is resumable: a run whose ``final.json``
reads is skipped; a run folder without one (a crash, an interrupted run; a torn ``final.json`` is named and
counts as none) is resumed from its last checkpoint (``train_imagine.py --resume``), or, without one, moved aside
to ``seed_<k>.failed-<n>`` and trained again from scratch. A folder that a live ``train_imagine.py`` owns (its
``run.lock``, ``sb3_imagine.run_folder``) is left alone. Use one runner per runs folder.

Experiments and their conditions (the paper's, Karch, Lair, Colas et al. 2020):

- ``onset`` (Fig. 3, 6): ``early`` (imagination after 6,000 episodes), ``half_way`` (after 48,000),
  ``never`` (no imagination, the baseline);
- ``architecture`` (Fig. 4): ``ma_imagination``, ``ma_no_imagination``, ``fa_imagination``,
  ``fa_no_imagination`` (MA: modular attention, FA: flat attention, ``--architecture flat``);
- ``mechanisms`` (Fig. 9, Table 3): ``cgh``, ``low_coverage``, ``low_precision``, ``oracle``, ``random``
  (``--imagination <name>``, early onset) and ``no_imagination``, the baseline;
- ``relaxations`` (Fig. 8): ``full_no_imagination`` (the baseline), ``full_imagination``, ``presence_10``
  (the SP speaks in 10% of the episodes), ``first_10_percent`` (the SP speaks only during the first
  10% of the episodes), ``one_pos_one_neg`` (one positive and one negative description per episode)
  and ``one_pos_one_neg_presence_50`` (the same in half of the episodes); all but the baseline imagine
  (CGH, early onset).

Budgets are in episodes (``--total-episodes``, the paper's 100,200 by default). With another budget
the onsets scale with it (``--no-scale-onsets`` keeps 6,000 and 48,000): onset = paper onset x
total / 100,200, so early is 6% and half-way 48% of training whatever the budget; the feedback of
``first_10_percent`` always covers 10% of the budget. Conditions that are the same run (e.g.
``onset/early``, ``mechanisms/cgh``, ``architecture/ma_imagination`` and ``relaxations/full_imagination``)
are trained once per seed and the others are links to it (``--no-share-identical`` trains each).
"""

from __future__ import annotations

import csv
import functools
import os
import shlex
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import tyro

from sb3_imagine.checkpoint import is_complete, list_checkpoints
from sb3_imagine.run_folder import RunFileError, lock_owner, read_final, read_json

PAPER_EPISODES = 100_200
PAPER_ONSETS = {"early": 6_000, "half_way": 48_000}
TRAIN_SCRIPT = Path(__file__).resolve().parents[1] / "examples" / "train_imagine.py"
EXPERIMENT_NAMES = ("onset", "architecture", "mechanisms", "relaxations")


@dataclass(frozen=True)
class Condition:
    """One training condition, as flags of ``train_imagine.py``."""

    label: str
    imagination: str = "cgh"
    onset: Literal["early", "half_way"] = "early"
    architecture: str = "modular"
    sp_presence: float = 1.0
    sp_mode: str = "exhaustive"
    feedback_fraction: float | None = None
    """the SP speaks only during this first fraction of the episodes"""

    def flags(self, total_episodes: int, scale_onsets: bool = True) -> list[str]:
        flags = ["--imagination", self.imagination, "--architecture", self.architecture]
        if self.imagination != "none":
            onset = PAPER_ONSETS[self.onset]
            flags += ["--imagination-onset", str(round(onset * total_episodes / PAPER_EPISODES) if scale_onsets else onset)]
        if self.sp_presence != 1.0:
            flags += ["--sp-presence", str(self.sp_presence)]
        if self.sp_mode != "exhaustive":
            flags += ["--sp-mode", self.sp_mode]
        if self.feedback_fraction is not None:
            flags += ["--feedback-episodes", str(round(self.feedback_fraction * total_episodes))]
        return flags


@dataclass(frozen=True)
class Experiment:
    """A group of conditions, a figure of the paper, and the pairs of conditions to compare."""

    figure: str
    conditions: dict[str, Condition]
    baseline: str
    comparisons: tuple[tuple[str, str], ...] = ()
    """(condition, reference) pairs for Welch's t-tests; default: every condition vs the baseline"""

    def pairs(self) -> list[tuple[str, str]]:
        return list(self.comparisons) or [(name, self.baseline) for name in self.conditions if name != self.baseline]


NO_IMAGINATION = Condition("no imagination", imagination="none")
EXPERIMENTS: dict[str, Experiment] = {
    "onset": Experiment(
        "Fig. 3a, 3c, 6",
        {
            "early": Condition("early onset"),
            "half_way": Condition("half-way onset", onset="half_way"),
            "never": NO_IMAGINATION,
        },
        baseline="never",
    ),
    "architecture": Experiment(
        "Fig. 4",
        {
            "ma_imagination": Condition("MA, imagination"),
            "ma_no_imagination": Condition("MA, no imagination", imagination="none"),
            "fa_imagination": Condition("FA, imagination", architecture="flat"),
            "fa_no_imagination": Condition("FA, no imagination", imagination="none", architecture="flat"),
        },
        baseline="ma_no_imagination",
        comparisons=(
            ("ma_imagination", "ma_no_imagination"),
            ("fa_imagination", "fa_no_imagination"),
            ("ma_imagination", "fa_imagination"),
        ),
    ),
    "mechanisms": Experiment(
        "Fig. 9, Table 3",
        {
            "cgh": Condition("CGH"),
            "low_coverage": Condition("low coverage", imagination="low_coverage"),
            "low_precision": Condition("low precision", imagination="low_precision"),
            "oracle": Condition("oracle", imagination="oracle"),
            "random": Condition("random goals", imagination="random"),
            "no_imagination": NO_IMAGINATION,
        },
        baseline="no_imagination",
    ),
    "relaxations": Experiment(
        "Fig. 8",
        {
            "full_no_imagination": Condition("exhaustive, full presence, no imagination", imagination="none"),
            "full_imagination": Condition("exhaustive, full presence"),
            "presence_10": Condition("presence 10%", sp_presence=0.1),
            "first_10_percent": Condition("feedback in the first 10% of episodes", feedback_fraction=0.1),
            "one_pos_one_neg": Condition("one positive, one negative", sp_mode="one_pos_one_neg"),
            "one_pos_one_neg_presence_50": Condition(
                "one positive, one negative, presence 50%", sp_mode="one_pos_one_neg", sp_presence=0.5
            ),
        },
        baseline="full_no_imagination",
    ),
}


# Every condition's name (unique across experiments), for --conditions' choices.
CONDITION_NAMES = tuple(name for experiment in EXPERIMENTS.values() for name in experiment.conditions)
ConditionName = Literal[CONDITION_NAMES]  # type: ignore[valid-type]


@dataclass
class Args:
    experiments: tuple[Literal["onset", "architecture", "mechanisms", "relaxations"], ...] = EXPERIMENT_NAMES
    """experiment groups to run (their conditions are listed above)"""
    conditions: tuple[ConditionName, ...] = ()
    """if given, only these conditions of the selected experiments (each experiment's are listed above)"""
    seeds: tuple[int, ...] = (0, 1, 2)
    """seeds to train each condition with"""
    total_episodes: int = PAPER_EPISODES
    """training episodes per run, all envs together"""
    scale_onsets: bool = True
    """scale the imagination onsets (6,000 and 48,000 of 100,200 episodes) to --total-episodes"""
    runs_dir: Path = Path("results/runs")
    """folder of the runs: <runs-dir>/<experiment>/<condition>/seed_<k>/; the default is where finished runs' small
    files are committed, so committed runs count as done (a finished run with other settings stops the runner)"""
    max_parallel: int = os.cpu_count() or 1
    """runs at once (local backend)"""
    torch_threads: int = 1
    """torch threads per run (0: cores // max-parallel, at least 1). One by default: two threads on a core another
    process keeps busy wait on each other and run slower than one (docs/benchmarks.md)"""
    backend: Literal["local", "ray"] = "local"
    """run locally in subprocesses, or as Ray tasks (needs pip install "sb3-imagine[ray]")"""
    ray_address: str | None = None
    """Ray cluster to join (default: a local Ray, or RAY_ADDRESS); runs-dir must be shared by the nodes"""
    dry_run: bool = False
    """print what would run and exit"""
    share_identical: bool = True
    """train conditions that are the same run once per seed and link the others to it"""
    status_freq: float = 300.0
    """seconds between two status lines (run, episode, latest SR, time left); 0: none"""
    n_envs: int | None = None
    """train_imagine.py's --n-envs (default: its own, 6)"""
    eval_freq: int | None = None
    """train_imagine.py's --eval-freq, in episodes (default: its own, 6,000)"""
    eval_episodes: int | None = None
    """train_imagine.py's --eval-episodes, per goal (default: its own, 5)"""
    final_eval_episodes: int | None = None
    """train_imagine.py's --final-eval-episodes, per goal (default: its own, 30)"""
    checkpoint_freq: int | None = None
    """train_imagine.py's --checkpoint-freq, in episodes (default: its own, 6,000)"""
    train_args: str = ""
    """more flags for train_imagine.py, e.g. "--vec-env subproc --device cpu" """
    train_script: Path = TRAIN_SCRIPT
    """the training script each run executes"""
    python: str = sys.executable
    """the Python interpreter that runs it"""


@dataclass
class Run:
    """One (experiment, condition, seed) of the plan."""

    experiment: str
    condition: str
    seed: int
    run_dir: Path
    command: list[str]
    status: Literal["run", "rerun", "resume", "done", "link", "running"] = "run"
    link_to: Path | None = None
    returncode: int | None = None

    @property
    def done(self) -> bool:
        """Whether the run finished: its final.json reads (a torn one does not count)."""
        try:
            return read_final(self.run_dir) is not None
        except RunFileError:
            return False


@dataclass
class Plan:
    runs: list[Run] = field(default_factory=list)

    def with_status(self, *statuses: str) -> list[Run]:
        return [run for run in self.runs if run.status in statuses]


def threads_per_run(args: Args) -> int:
    return args.torch_threads or max(1, (os.cpu_count() or 1) // max(1, args.max_parallel))


def selected_conditions(args: Args) -> list[tuple[str, str, Condition]]:
    """(experiment, condition name, condition) of the runs asked for."""
    chosen = [(e, name, c) for e in args.experiments for name, c in EXPERIMENTS[e].conditions.items()]
    if args.conditions:
        known = {name for _, name, _ in chosen}
        unknown = [name for name in dict.fromkeys(args.conditions) if name not in known]
        if unknown:
            homes = {name: e for e, experiment in EXPERIMENTS.items() for name in experiment.conditions}
            where = ", ".join(f"{name} is in {homes[name]}" if name in homes else f"{name} is in none" for name in unknown)
            raise ValueError(
                f"conditions {unknown} are not in the experiments chosen ({' '.join(args.experiments)}): {where}; add "
                f"that experiment to --experiments, or choose among {sorted(known)}"
            )
        chosen = [item for item in chosen if item[1] in args.conditions]
    return chosen


def train_command(args: Args, condition: Condition, seed: int, run_dir: Path) -> list[str]:
    """The ``train_imagine.py`` command line of one run."""
    command = [args.python, str(args.train_script), "--total-episodes", str(args.total_episodes), "--seed", str(seed)]
    command += condition.flags(args.total_episodes, args.scale_onsets)
    for flag, value in (
        ("--n-envs", args.n_envs),
        ("--eval-freq", args.eval_freq),
        ("--eval-episodes", args.eval_episodes),
        ("--final-eval-episodes", args.final_eval_episodes),
        ("--checkpoint-freq", args.checkpoint_freq),
    ):
        if value is not None:
            command += [flag, str(value)]
    command += ["--torch-threads", str(threads_per_run(args)), "--no-progress-bar", "--output-dir", str(run_dir)]
    return command + shlex.split(args.train_args)


def _identity(command: list[str]) -> tuple[str, ...]:
    """A run's command without its output folder (and --resume): two runs with the same identity are the same run."""
    at = command.index("--output-dir")
    return tuple(word for word in command[:at] + command[at + 2 :] if word != "--resume")


# Settings that do not change what a run learns: a finished run made with other values still counts as done.
_NOT_COMPARED = frozenset({"output_dir", "torch_threads", "checkpoint_freq", "progress_bar", "device", "vec_env"})


def _settings_of(command: Sequence[str]) -> dict[str, str]:
    """The ``--flag value`` pairs of a train_imagine.py command, keyed as its args.json keys them."""
    settings, words = {}, list(command)
    for at, word in enumerate(words[:-1]):
        if word.startswith("--") and not words[at + 1].startswith("--"):
            settings[word[2:].replace("-", "_")] = words[at + 1]
    return settings


def _same_setting(recorded: object, asked: str) -> bool:
    """Whether an args.json value is what a command-line word asks for: numbers by value (``1e-3`` is ``0.001``)."""
    if isinstance(recorded, (int, float)) and not isinstance(recorded, bool):
        try:
            return float(asked) == recorded
        except ValueError:
            return False
    return str(recorded) == asked


def finished_with_other_settings(run: Run) -> list[str]:
    """Where a finished run's args.json disagrees with the command asked for it: 'name: theirs != asked'."""
    try:
        recorded = read_json(run.run_dir / "args.json")
    except (OSError, RunFileError):
        return []
    return [
        f"{key}: {recorded[key]} != {value}"
        for key, value in _settings_of(run.command).items()
        if key in recorded and key not in _NOT_COMPARED and not _same_setting(recorded[key], value)
    ]


def _report_torn_final(run_dir: Path) -> None:
    """Say so when a run's final.json is torn (a crash or a full disk as it was written): the run is not done."""
    try:
        read_final(run_dir)
    except RunFileError as error:
        print(f"{error}: the run is not counted as done", file=sys.stderr)


def plan_runs(args: Args) -> Plan:
    """Every run asked for, with what to do about it: run, rerun, done, running (elsewhere) or link (to an identical run)."""
    plan = Plan()
    for experiment, name, condition in selected_conditions(args):
        for seed in args.seeds:
            run_dir = args.runs_dir / experiment / name / f"seed_{seed}"
            run = Run(experiment, name, seed, run_dir, train_command(args, condition, seed, run_dir))
            _report_torn_final(run_dir)
            if run.done:
                mismatches = finished_with_other_settings(run)
                if mismatches:
                    raise SystemExit(
                        f"{run_dir} holds a finished run with other settings ({'; '.join(mismatches)}): "
                        "choose another --runs-dir, or move that run away to train this one"
                    )
                run.status = "done"
            elif lock_owner(run_dir) is not None:
                run.status = "running"
            elif any(is_complete(path) for _, path in list_checkpoints(run_dir / "checkpoints")):
                # Stopped (SIGTERM, a killed process, a crash) after a checkpoint: train_imagine.py continues it exactly.
                run.status, run.command = "resume", [*run.command, "--resume"]
            elif run_dir.exists() or run_dir.is_symlink():
                run.status = "rerun"
            plan.runs.append(run)
    if args.share_identical:
        groups: dict[tuple[str, ...], list[Run]] = {}
        for run in plan.runs:
            groups.setdefault(_identity(run.command), []).append(run)
        for group in groups.values():
            # Train the first of identical runs, unless one is already done or running.
            source = min(group, key=lambda r: ("done", "running", "resume", "run", "rerun").index(r.status))
            for run in group:
                if run is not source and run.status in ("run", "rerun", "resume"):
                    run.status, run.link_to = "link", source.run_dir
    return plan


def _move_aside(run_dir: Path) -> None:
    """Keep a failed attempt for inspection: ``seed_<k>`` -> ``seed_<k>.failed-<n>`` (a stale link is just removed)."""
    if run_dir.is_symlink():
        run_dir.unlink()
        return
    if not run_dir.exists():
        return
    n = 1
    while run_dir.with_name(f"{run_dir.name}.failed-{n}").exists():
        n += 1
    run_dir.rename(run_dir.with_name(f"{run_dir.name}.failed-{n}"))


def make_link(run: Run) -> None:
    assert run.link_to is not None
    _move_aside(run.run_dir)
    run.run_dir.parent.mkdir(parents=True, exist_ok=True)
    run.run_dir.symlink_to(os.path.relpath(run.link_to, run.run_dir.parent), target_is_directory=True)


def execute(command: list[str], run_dir: str, threads: int) -> int:
    """Run one training in ``run_dir``; its output goes to ``train.log``. A fresh run first moves a failed attempt
    aside; a resumed one (``--resume`` in ``command``) continues in its folder and appends to its log."""
    path = Path(run_dir)
    resume = "--resume" in command
    if not resume:
        _move_aside(path)
    path.mkdir(parents=True, exist_ok=resume)
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    with (path / "train.log").open("a" if resume else "w") as log:
        return subprocess.run(command, stdout=log, stderr=subprocess.STDOUT, env=env, check=False).returncode


def run_local(runs: Sequence[Run], max_parallel: int, threads: int, report: Callable[[str], None] = print) -> None:
    def one(run: Run) -> None:
        start = time.perf_counter()
        run.returncode = execute(run.command, str(run.run_dir), threads)
        outcome = "done" if run.returncode == 0 and run.done else f"FAILED (exit {run.returncode}, see train.log)"
        report(f"{outcome}: {run.run_dir} in {(time.perf_counter() - start) / 60:.1f} min")

    with ThreadPoolExecutor(max_workers=max(1, max_parallel)) as pool:
        list(pool.map(one, runs))


def _last_row(path: Path) -> dict[str, str]:
    """The last row of a CSV file that may be being written (``{}`` if none yet)."""
    try:
        with path.open(newline="") as file:
            rows = list(csv.DictReader(file))
    except OSError:
        return {}
    return rows[-1] if rows else {}


def run_progress(run_dir: Path) -> tuple[int, dict[str, float]]:
    """Episodes a run has trained so far (rows of its ``monitor/`` files) and its latest success rates (``eval.csv``)."""
    episodes = 0
    for path in (run_dir / "monitor").glob("*.monitor.csv"):
        with path.open() as file:
            episodes += max(sum(1 for _ in file) - 2, 0)  # a JSON comment and the header, then one row per episode
    rates = {}
    for key, value in _last_row(run_dir / "eval.csv").items():
        if key is not None and key.startswith("sr_") and value:
            rates[key] = float(value)
    return episodes, rates


def _duration(seconds: float) -> str:
    minutes = round(seconds / 60)
    return f"{minutes // 60} h {minutes % 60:02d} min" if minutes >= 60 else f"{minutes} min"


def status_line(runs: Sequence[Run], total_episodes: int, elapsed: float) -> str:
    """Runs finished, each running run's episode and latest SR on train / test goals, and the time left.

    The time left assumes the episodes still to train go at the rate of those trained since the runner started.
    """
    finished = [run for run in runs if run.returncode is not None]
    trained, parts = total_episodes * len(finished), []
    for run in runs:
        if run.returncode is None and lock_owner(run.run_dir) is not None:
            episodes, rates = run_progress(run.run_dir)
            trained += min(episodes, total_episodes)
            shown = "".join(f", SR {key[3:]} {rates[key]:.2f}" for key in ("sr_train", "sr_test") if key in rates)
            parts.append(f"{run.experiment}/{run.condition}/seed_{run.seed} episode {episodes:,}/{total_episodes:,}{shown}")
    left = total_episodes * len(runs) - trained
    eta = f"about {_duration(elapsed * left / trained)} left" if trained else "time left unknown yet"
    running = f"; running: {'; '.join(parts)}" if parts else ""
    return f"[{time.strftime('%H:%M')}] {len(finished)}/{len(runs)} runs finished{running}; {eta}"


@contextmanager
def status_every(
    seconds: float, runs: Sequence[Run], total_episodes: int, report: Callable[[str], None] = print
) -> Iterator[None]:
    """Print :func:`status_line` every ``seconds`` (none if ``seconds`` <= 0) while the block runs."""
    if seconds <= 0 or not runs:
        yield
        return
    start, stop = time.perf_counter(), threading.Event()

    def loop() -> None:
        while not stop.wait(seconds):
            report(status_line(runs, total_episodes, time.perf_counter() - start))

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def import_ray() -> Any:
    """The ray module, or a clear error when Ray is not installed."""
    try:
        import ray
    except ImportError as error:
        raise SystemExit(
            'the ray backend needs Ray: pip install "sb3-imagine[ray]" (or "ray[tune]"), or use --backend local'
        ) from error
    return ray


def run_ray(runs: Sequence[Run], threads: int, address: str | None, report: Callable[[str], None] = print) -> None:
    """Each run as a Ray task asking for ``threads`` CPUs: Ray schedules them on the cores of the cluster."""
    ray = import_ray()
    ray.init(address=address)
    task = ray.remote(num_cpus=threads)(execute)
    codes = ray.get([task.remote(run.command, str(run.run_dir), threads) for run in runs])
    for run, code in zip(runs, codes, strict=True):
        run.returncode = code
        report(f"{'done' if code == 0 and run.done else f'FAILED (exit {code})'}: {run.run_dir}")


def main(args: Args) -> Plan:
    if args.backend == "ray" and not args.dry_run:
        import_ray()  # fail before touching any run folder
    try:
        plan = plan_runs(args)
    except ValueError as error:
        raise SystemExit(str(error)) from None
    threads = threads_per_run(args)
    for run in plan.runs:
        if run.status == "link":
            print(f"link  {run.run_dir} -> {run.link_to}")
        elif run.status in ("done", "running"):
            print(f"{run.status:5s} {run.run_dir}")
        else:
            print(f"{run.status:5s} {shlex.join(run.command)}")
    to_run = plan.with_status("run", "rerun", "resume")
    print(
        f"{len(to_run)} runs to train, {len(plan.with_status('done'))} done, {len(plan.with_status('link'))} links, "
        f"{len(plan.with_status('running'))} running elsewhere; {threads} torch threads per run; "
        f"{len(plan.with_status('resume'))} of the runs to train resume from a checkpoint"
    )
    if args.dry_run:
        return plan
    for run in plan.with_status("link"):
        make_link(run)
    with status_every(args.status_freq, to_run, args.total_episodes, functools.partial(print, flush=True)):
        if args.backend == "ray":
            run_ray(to_run, threads, args.ray_address)
        else:
            run_local(to_run, args.max_parallel, threads)
    failed = [run for run in to_run if run.returncode != 0 or not run.done]
    if failed:
        print(f"{len(failed)} runs failed: " + ", ".join(str(run.run_dir) for run in failed), file=sys.stderr)
    return plan


if __name__ == "__main__":
    result = main(tyro.cli(Args, description=__doc__))
    sys.exit(1 if any(run.returncode not in (None, 0) for run in result.runs) else 0)
