"""Aggregate experiment runs into the paper's tables and figures.

    python scripts/report.py                                  # results/runs/ -> results/runs/report/report.md, figures
    python scripts/report.py --runs-dir results/runs --output-dir results --experiments onset mechanisms
    python scripts/report.py --runs-dir results/runs --output-dir results --experiments onset --update RESULTS.md

Reads ``<runs-dir>/<experiment>/<condition>/seed_<k>/`` (what ``run_experiments.py`` writes; only
runs whose ``final.json`` reads count, unfinished ones are listed, a torn ``final.json`` named) and writes ``report.md`` (also
printed) and the figures to ``--output-dir``:

- per experiment, tables of mean ± standard deviation over seeds (sample std, ddof = 1; a single
  seed shows its value alone) of SR on train, test, test without flower and T1-T5 (final
  evaluation), then IC on the train, test and extra sets (last 600 training episodes), R against
  the oracle, behavioural adaptation and the imagined set's coverage and precision, and SR per
  predicate (go, grasp, grow) on train and test goals, from ``final.json``'s per-goal rates. A metric
  missing from ``final.json`` is read from the last row of ``eval.csv`` (marked †) or shown as —;
  no number is made up;
- the interquartile mean (IQM) of SR train / test with its 95% percentile-bootstrap interval over
  seeds, the aggregate rliable popularised (Agarwal et al., 2021);
- Welch's t-tests (``scipy.stats.ttest_ind(equal_var=False)``) of each condition against the
  baseline of its experiment (MA vs FA pairs for ``architecture``), p-values starred below ``--alpha`` (0.05);
- figures: ``onset_fig3a_sr_test.png`` (SR on G_test over episodes, mean ± std bands),
  ``onset_fig3b_behaviour.png`` (water vs food on grow-plant goals), ``onset_fig6_ic.png`` (IC
  on train / test / extra over episodes; the test panel is Fig. 3c), ``architecture_fig4.png`` (MA vs
  FA bars), ``mechanisms_fig9.png`` (SR test and IC curves per imagination mechanism),
  ``relaxations_fig8.png`` (SR test over episodes per social-partner setting). Curves come from
  ``eval.csv`` (IC: from ``progress.csv``, every 600 episodes, when it has them), each seed
  interpolated on the episodes common to all seeds. A figure without runs is skipped with a note.

``--update FILE`` also rewrites, in FILE, what lies between each ``<!-- report.py <experiment> -->`` line and the
next ``<!-- /report.py -->`` line with that experiment's tables (its headings one level deeper), so that a
results page quotes the runs as they are; the rest of FILE is left as it was.
"""

from __future__ import annotations

import csv
import math
import re
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import tyro
from run_experiments import EXPERIMENTS
from scipy import stats

from playground_env import TEST_GOALS, TRAIN_GOALS
from sb3_imagine.checkpoint import write_text_atomically
from sb3_imagine.run_folder import RunFileError, read_final, read_json

SR_METRICS = {
    "sr_train": "SR train",
    "sr_test": "SR test",
    "sr_test_no_flower": "SR test (no flower)",
    **{f"sr_T{i}": f"SR T{i}" for i in range(1, 6)},
}
IQM_METRICS = {key: SR_METRICS[key] for key in ("sr_train", "sr_test", "sr_test_no_flower")}
# SR over the goals of one predicate (the sentence's first word), from final.json's sr_per_goal.
_PREDICATE_SETS = [
    (name, predicate, [g for g in goals if g.split()[0] == predicate])
    for name, goals in (("train", TRAIN_GOALS), ("test", TEST_GOALS))
    for predicate in ("go", "grasp", "grow")
]
PREDICATE_GOALS = {f"sr_{name}_{predicate}": goals for name, predicate, goals in _PREDICATE_SETS if goals}
PREDICATE_METRICS = {
    f"sr_{name}_{predicate}": f"{predicate} ({name}, {len(goals)} goals)"
    for name, predicate, goals in _PREDICATE_SETS
    if goals
}
OTHER_METRICS = {
    "ic_train": "IC train",
    "ic_test": "IC test",
    "ic_extra": "IC extra",
    "reward_f1_train": "R F1 train",
    "reward_f1_test": "R F1 test",
    "reward_f1_test_no_flower": "R F1 test (no flower)",
    "water_share": "water share",
    "food_share": "food share",
    "water_of_brought": "water of supplies brought",
    "coverage": "imagined coverage",
    "precision": "imagined precision",
}
TESTED_METRICS = {
    "sr_test": "SR test",
    "sr_train": "SR train",
    "ic_test": "IC test",
    "ic_extra": "IC extra",
    "water_of_brought": "water of supplies brought",
}
RUN_FACTS = ("episodes", "env_steps", "gradient_steps", "train_seconds", "train_cpu_seconds")
CPU_BUDGETS = (15, 30, 45, 60)  # CPU-minutes at which the budget table reads SR on G_train
SEED_DIR = re.compile(r"^seed_(\d+)$")


@dataclass
class Args:
    runs_dir: Path = Path("results/runs")
    """folder of the runs (run_experiments.py's --runs-dir): <runs-dir>/<experiment>/<condition>/seed_<k>/"""
    output_dir: Path | None = None
    """where report.md and the figures go (default: <runs-dir>/report)"""
    experiments: tuple[str, ...] = ()
    """experiment folders to report (default: every one found)"""
    baseline: str | None = None
    """compare every condition with this one (default: the baseline of each experiment in run_experiments.py)"""
    alpha: float = 0.05
    """significance level of the t-tests"""
    update: Path | None = None
    """a Markdown file whose <!-- report.py <experiment> --> ... <!-- /report.py --> blocks get the tables"""


@dataclass
class RunData:
    """One finished run: its metrics (final.json, else eval.csv's last row) and its curves."""

    path: Path
    seed: int
    metrics: dict[str, float]
    from_eval_csv: set[str]
    eval_rows: list[dict[str, float]]
    progress_rows: list[dict[str, float]]
    args: dict
    facts: dict = field(default_factory=dict)  # final.json's run facts: episodes, gradient steps, times


@dataclass
class ExperimentData:
    name: str
    conditions: dict[str, list[RunData]] = field(default_factory=dict)
    unfinished: list[Path] = field(default_factory=list)

    def label(self, condition: str) -> str:
        known = EXPERIMENTS.get(self.name)
        return known.conditions[condition].label if known and condition in known.conditions else condition


# ---------------------------------------------------------------------------------------------------
# Reading runs
# ---------------------------------------------------------------------------------------------------
def read_csv(path: Path) -> list[dict[str, float]]:
    """Rows of a CSV file as floats, blank or unreadable cells left out."""
    if not path.exists():
        return []
    rows = []
    with path.open(newline="") as file:
        for row in csv.DictReader(file):
            parsed = {}
            for key, value in row.items():
                try:
                    number = float(value)
                except (TypeError, ValueError):
                    continue
                if math.isfinite(number):
                    parsed[key] = number
            rows.append(parsed)
    return rows


def final_metrics(final: dict) -> dict[str, float]:
    """The flat metrics of a ``final.json`` (train_imagine.py's schema); None and NaN left out."""
    metrics = {f"sr_{name}": value for name, value in final.get("sr", {}).items()}
    metrics.update({f"ic_{name}": value for name, value in (final.get("ic") or {}).items()})
    for name, scores in (final.get("reward_vs_oracle") or {}).items():
        metrics.update({f"reward_{key}_{name}": value for key, value in scores.items()})
    behaviour = final.get("behaviour") or {}
    metrics.update(behaviour)
    water, food = behaviour.get("water_share"), behaviour.get("food_share")
    if isinstance(water, int | float) and isinstance(food, int | float) and water + food > 0:
        # Fig. 3b's measure: of the supplies brought to the plant, the share that was water
        metrics["water_of_brought"] = water / (water + food)
    metrics.update(final.get("imagination") or {})
    per_goal = final.get("sr_per_goal") or {}
    for key, goals in PREDICATE_GOALS.items():
        if all(g in per_goal for g in goals):  # only over every goal of the predicate, never a part of them
            metrics[key] = float(np.mean([per_goal[g] for g in goals]))
    return {k: float(v) for k, v in metrics.items() if isinstance(v, int | float) and math.isfinite(v)}


def load_run(path: Path, final: dict) -> RunData:
    """A finished run, from its ``final.json`` (``final``, read) and its other files."""
    match = SEED_DIR.match(path.name)
    assert match is not None
    metrics = final_metrics(final)
    facts = {key: final[key] for key in RUN_FACTS if isinstance(final.get(key), int | float)}
    eval_rows = read_csv(path / "eval.csv")
    from_eval_csv = set()
    if eval_rows:
        for key in (*SR_METRICS, *OTHER_METRICS):
            if key not in metrics and key in eval_rows[-1]:
                metrics[key] = eval_rows[-1][key]
                from_eval_csv.add(key)
    try:
        args = read_json(path / "args.json")
    except FileNotFoundError:
        args = {}
    except RunFileError as error:
        warnings.warn(f"{error}: the run's settings are left out", stacklevel=2)
        args = {}
    progress = read_csv(path / "progress.csv")
    return RunData(path, int(match.group(1)), metrics, from_eval_csv, eval_rows, progress, args, facts)


def find_runs(runs_dir: Path, experiments: Sequence[str] = ()) -> dict[str, ExperimentData]:
    """Finished runs under ``runs_dir/<experiment>/<condition>/seed_<k>``, in run_experiments' order."""
    names = list(experiments) or sorted(
        (p.name for p in runs_dir.iterdir() if p.is_dir() and p.name != "report" and not p.name.startswith(".")),
        key=_experiment_order,
    )
    found = {}
    for name in names:
        data = ExperimentData(name)
        found[name] = data
        folder = runs_dir / name
        if not folder.is_dir():
            continue
        conditions = sorted((p for p in folder.iterdir() if p.is_dir()), key=lambda p: _condition_order(name, p.name))
        for condition in conditions:
            seeds = sorted((p for p in condition.iterdir() if SEED_DIR.match(p.name) and p.is_dir()), key=_seed_of)
            finals = {p: _final_of(p) for p in seeds}
            data.unfinished += [p for p in seeds if finals[p] is None]
            finished = [load_run(p, final) for p, final in finals.items() if final is not None]
            if finished:
                data.conditions[condition.name] = finished
    return found


def _final_of(path: Path) -> dict | None:
    """A run's final.json, None while it has none; a torn one is named and the run counted as unfinished."""
    try:
        return read_final(path)
    except RunFileError as error:
        warnings.warn(f"{error}: the run is listed as unfinished", stacklevel=2)
        return None


def _seed_of(path: Path) -> int:
    match = SEED_DIR.match(path.name)
    return int(match.group(1)) if match else -1


def _experiment_order(name: str) -> tuple[int, str]:
    return (list(EXPERIMENTS).index(name) if name in EXPERIMENTS else len(EXPERIMENTS), name)


def _condition_order(experiment: str, condition: str) -> tuple[int, str]:
    known = list(EXPERIMENTS[experiment].conditions) if experiment in EXPERIMENTS else []
    return (known.index(condition) if condition in known else len(known), condition)


# ---------------------------------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------------------------------
@dataclass
class Summary:
    mean: float
    std: float  # sample standard deviation (ddof = 1); NaN for one value
    n: int


def summarise(values: Sequence[float]) -> Summary | None:
    if not values:
        return None
    array = np.asarray(values, dtype=float)
    return Summary(float(array.mean()), float(array.std(ddof=1)) if len(array) > 1 else math.nan, len(array))


def values_of(runs: Sequence[RunData], key: str) -> list[float]:
    return [run.metrics[key] for run in runs if key in run.metrics]


def format_summary(summary: Summary | None, key: str, n_runs: int, from_eval_csv: bool) -> str:
    if summary is None:
        return "—"
    digits = 0 if key.startswith("ic_") else 2
    text = f"{summary.mean:.{digits}f}" + ("" if math.isnan(summary.std) else f" ± {summary.std:.{digits}f}")
    if summary.n < n_runs:
        text += f" (n={summary.n})"
    return text + (" †" if from_eval_csv else "")


def condition_table(data: ExperimentData, metrics: dict[str, str], cell: Callable[[Sequence[RunData], str], str]) -> str:
    """A row per condition, a column per metric; ``cell(runs, key)`` writes each value."""
    header = ["condition", "seeds", *metrics.values()]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for condition, runs in data.conditions.items():
        cells = [data.label(condition), str(len(runs)), *(cell(runs, key) for key in metrics)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def metric_table(data: ExperimentData, metrics: dict[str, str]) -> str:
    def cell(runs: Sequence[RunData], key: str) -> str:
        marked = any(key in run.from_eval_csv for run in runs)
        return format_summary(summarise(values_of(runs, key)), key, len(runs), marked)

    return condition_table(data, metrics, cell)


def runs_table(data: ExperimentData) -> str:
    """One row per run: its budget, its final SR and what its training cost (wall-clock and CPU minutes)."""

    def minutes(facts: dict, key: str) -> str:
        return f"{facts[key] / 60:.1f}" if key in facts else "n/a"

    rows = [
        "| condition | seed | episodes | gradient steps | SR train | SR test | wall-clock (min) | CPU (min) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for condition, runs in data.conditions.items():
        for run in runs:
            sr = [f"{run.metrics[key]:.2f}" if key in run.metrics else "n/a" for key in ("sr_train", "sr_test")]
            budget = [f"{int(run.facts[key]):,}" if key in run.facts else "n/a" for key in ("episodes", "gradient_steps")]
            times = [minutes(run.facts, "train_seconds"), minutes(run.facts, "train_cpu_seconds")]
            rows.append(f"| {data.label(condition)} | {run.seed} | " + " | ".join([*budget, *sr, *times]) + " |")
    return "\n".join(rows)


def updates_per_transition(run: RunData) -> float | None:
    """Sample-gradients per environment transition: gradient steps x batch size / env steps (the update-to-data ratio)."""
    batch, steps, transitions = run.args.get("batch_size"), run.facts.get("gradient_steps"), run.facts.get("env_steps")
    if not (isinstance(batch, int) and steps and transitions):
        return None
    return steps * batch / transitions


def cpu_curve(run: RunData, key: str = "sr_train") -> tuple[np.ndarray, np.ndarray]:
    """(CPU-minutes, values) of a metric over training, from eval.csv's ``cpu_seconds`` (empty for older runs)."""
    rows = [r for r in run.eval_rows if key in r and "cpu_seconds" in r]
    return np.array([r["cpu_seconds"] / 60 for r in rows]), np.array([r[key] for r in rows])


def value_at_cpu(run: RunData, minutes: float, key: str = "sr_train") -> float | None:
    """A metric at a CPU budget, linear between two evaluations; None outside the run's evaluations."""
    cpu, values = cpu_curve(run, key)
    if len(cpu) == 0 or not cpu[0] <= minutes <= cpu[-1]:
        return None
    return float(np.interp(minutes, cpu, values))


def budget_table(data: ExperimentData, budgets: Sequence[float] = CPU_BUDGETS) -> str | None:
    """SR on G_train at equal CPU-minutes, one row per run, with its batch and updates per transition."""
    runs = [(condition, run) for condition, runs in data.conditions.items() for run in runs if len(cpu_curve(run)[0])]
    if not runs:
        return None

    def cell(value: float | None, digits: int = 2) -> str:
        return "—" if value is None else f"{value:.{digits}f}"

    header = " | ".join(f"{b:g} min" for b in budgets)
    rows = [
        f"| condition | seed | batch | updates per transition | {header} | final SR train | CPU (min) |",
        "|---|---|---|---|" + "---|" * len(budgets) + "---|---|",
    ]
    for condition, run in runs:
        at = [cell(value_at_cpu(run, b)) for b in budgets]
        cpu = run.facts.get("train_cpu_seconds")
        final = [cell(run.metrics.get("sr_train")), cell(cpu / 60 if cpu else None, 1)]
        batch = str(run.args.get("batch_size", "—"))
        rows.append(
            f"| {data.label(condition)} | {run.seed} | {batch} | {cell(updates_per_transition(run), 0)} | "
            + " | ".join([*at, *final])
            + " |"
        )
    return "\n".join(rows)


def plot_cpu_curves(ax: plt.Axes, data: ExperimentData, key: str, title: str) -> bool:
    """One line per run (seeds do not share a CPU axis), coloured by condition, against CPU-minutes."""
    drawn = False
    for index, (condition, runs) in enumerate(data.conditions.items()):
        labelled = False
        for run in runs:
            cpu, values = cpu_curve(run, key)
            if len(cpu):
                label = None if labelled else data.label(condition)
                ax.plot(cpu, values, color=f"C{index}", marker="o", markersize=3, label=label)
                drawn = labelled = True
    return _finish_axes(ax, title, "CPU-minutes (training and evaluation)", drawn)


def _finish_axes(ax: plt.Axes, title: str, xlabel: str, drawn: bool) -> bool:
    """Title and x label of a curve panel, and its legend if anything was drawn; returns ``drawn``."""
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    if drawn:
        ax.legend(fontsize="small")
    return drawn


def iqm_with_interval(values: Sequence[float], n_resamples: int = 2_000, seed: int = 0) -> tuple[float, float, float]:
    """Interquartile mean and its 95% percentile-bootstrap interval (rliable's aggregate for few seeds).

    Agarwal et al. (2021), "Deep RL at the Edge of the Statistical Precipice": the IQM is the mean of
    the middle 50% of runs (``scipy.stats.trim_mean`` with 25% cut on each side, as rliable computes it),
    and the interval comes from resampling runs. scipy's ``bootstrap`` does the resampling; the
    rliable package itself would bring arch, pandas and seaborn for these two lines. NaN bounds for
    fewer than two values.
    """
    array = np.asarray(values, dtype=float)
    iqm = float(stats.trim_mean(array, 0.25))
    if len(array) < 2 or np.all(array == array[0]):
        return iqm, (math.nan if len(array) < 2 else iqm), (math.nan if len(array) < 2 else iqm)
    result = stats.bootstrap(
        (array,),
        lambda sample, axis: stats.trim_mean(sample, 0.25, axis=axis),
        n_resamples=n_resamples,
        confidence_level=0.95,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    return iqm, float(result.confidence_interval.low), float(result.confidence_interval.high)


def iqm_table(data: ExperimentData, metrics: dict[str, str]) -> str:
    def cell(runs: Sequence[RunData], key: str) -> str:
        values = values_of(runs, key)
        if not values:
            return "—"
        iqm, low, high = iqm_with_interval(values)
        return f"{iqm:.2f}" + ("" if math.isnan(low) else f" [{low:.2f}, {high:.2f}]")

    return condition_table(data, metrics, cell)


def welch_p_value(a: Sequence[float], b: Sequence[float]) -> float:
    """Welch's t-test p-value; NaN with fewer than two values on a side or no variance at all."""
    if len(a) < 2 or len(b) < 2 or (np.ptp(a) == 0 and np.ptp(b) == 0):
        return math.nan
    with warnings.catch_warnings():
        # scipy warns of precision loss when one side is constant (e.g. a baseline that never imagines); the test holds
        warnings.simplefilter("ignore", RuntimeWarning)
        return float(stats.ttest_ind(a, b, equal_var=False).pvalue)


def comparisons(data: ExperimentData, baseline: str | None = None) -> list[tuple[str, str]]:
    """(condition, reference) pairs with runs on both sides."""
    if baseline is not None:
        pairs = [(c, baseline) for c in data.conditions if c != baseline]
    elif data.name in EXPERIMENTS:
        pairs = EXPERIMENTS[data.name].pairs()
    else:
        pairs = []
    return [(a, b) for a, b in pairs if a in data.conditions and b in data.conditions]


def ttest_table(data: ExperimentData, pairs: Sequence[tuple[str, str]], alpha: float) -> str:
    header = ["comparison", *TESTED_METRICS.values()]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for a, b in pairs:
        cells = [f"{data.label(a)} vs {data.label(b)}"]
        for key in TESTED_METRICS:
            p = welch_p_value(values_of(data.conditions[a], key), values_of(data.conditions[b], key))
            cells.append("n/a" if math.isnan(p) else f"{p:.3g}" + (" *" if p < alpha else ""))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------------------
def run_curve(run: RunData, key: str) -> tuple[np.ndarray, np.ndarray]:
    """(episodes, values) of a metric over training: IC from progress.csv when logged there, else eval.csv."""
    if key.startswith("ic_"):
        rows = [r for r in run.progress_rows if f"eval/{key}" in r and "eval/ic_episodes" in r]
        if rows:
            return np.array([r["eval/ic_episodes"] for r in rows]), np.array([r[f"eval/{key}"] for r in rows])
    rows = [r for r in run.eval_rows if key in r and "episodes" in r]
    return np.array([r["episodes"] for r in rows]), np.array([r[key] for r in rows])


def mean_curve(runs: Sequence[RunData], key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Episodes, mean and std over seeds, each seed interpolated on the episodes that all seeds cover."""
    curves = [run_curve(run, key) for run in runs]
    curves = [(x, y) for x, y in curves if len(x)]
    if not curves:
        return None
    low, high = max(x.min() for x, _ in curves), min(x.max() for x, _ in curves)
    grid = np.unique(np.concatenate([x[(x >= low) & (x <= high)] for x, _ in curves]))
    if len(grid) == 0:
        return None
    values = np.stack([np.interp(grid, x, y) for x, y in curves])  # (n_seeds, n_points)
    std = values.std(axis=0, ddof=1) if len(values) > 1 else np.zeros(len(grid))
    return grid, values.mean(axis=0), std


def plot_curves(ax: plt.Axes, data: ExperimentData, key: str, title: str, onsets: bool = False) -> bool:
    drawn = False
    for index, (condition, runs) in enumerate(data.conditions.items()):
        curve = mean_curve(runs, key)
        if curve is None:
            continue
        episodes, mean, std = curve
        colour = f"C{index}"
        ax.plot(episodes, mean, color=colour, label=data.label(condition), marker="o" if len(episodes) == 1 else None)
        ax.fill_between(episodes, mean - std, mean + std, color=colour, alpha=0.2)
        onset = runs[0].args.get("imagination_onset")
        if onsets and runs[0].args.get("imagination", "none") != "none" and onset is not None:
            ax.axvline(onset, color=colour, linestyle="--", linewidth=1)
        drawn = True
    return _finish_axes(ax, title, "episodes", drawn)


def plot_bars(ax: plt.Axes, data: ExperimentData, keys: dict[str, str], title: str) -> bool:
    conditions = list(data.conditions)
    width = 0.8 / len(keys)
    drawn = False
    for k, (key, label) in enumerate(keys.items()):
        summaries = [summarise(values_of(data.conditions[c], key)) for c in conditions]
        means = [s.mean if s else math.nan for s in summaries]
        errors = [0.0 if s is None or math.isnan(s.std) else s.std for s in summaries]
        ax.bar(np.arange(len(conditions)) + k * width, means, width, yerr=errors, capsize=3, label=label)
        drawn |= any(s is not None for s in summaries)
    ax.set_xticks(np.arange(len(conditions)) + width * (len(keys) - 1) / 2)
    ax.set_xticklabels([data.label(c) for c in conditions], rotation=20, ha="right", fontsize="small")
    ax.set_title(title)
    if len(keys) > 1:
        ax.legend(fontsize="small")
    return drawn


def _save(fig: plt.Figure, path: Path, drawn: bool) -> Path | None:
    if drawn:
        fig.tight_layout()
        fig.savefig(path, dpi=120)
    plt.close(fig)
    return path if drawn else None


IC_PANELS = {"ic_train": "IC train", "ic_test": "IC test", "ic_extra": "IC extra"}


def experiment_figures(data: ExperimentData, output_dir: Path) -> tuple[list[Path], list[str]]:
    """The figures of one experiment; returns the files written and notes on those skipped."""
    name, written, notes = data.name, [], []
    planned: list[tuple[str, str, tuple[int, int], list]] = []
    if name == "onset":
        planned += [
            ("fig3a_sr_test", "Fig. 3a", (6, 4), [("curve", "sr_test", "SR on G_test")]),
            ("fig3b_behaviour", "Fig. 3b", (6, 4), [("bars", {"water_share": "water", "food_share": "food"}, "grow plants")]),
            ("fig6_ic", "Fig. 3c / 6", (15, 4), [("curve", key, title) for key, title in IC_PANELS.items()]),
        ]
    elif name == "architecture":
        planned.append(("fig4", "Fig. 4", (6, 4), [("bars", {"sr_test": "SR test"}, "SR on G_test, MA vs FA")]))
    elif name == "mechanisms":
        fig9 = [("curve", "sr_test", "SR on G_test"), *(("curve", k, t) for k, t in IC_PANELS.items())]
        planned.append(("fig9", "Fig. 9", (20, 4), fig9))
    elif name == "relaxations":
        planned.append(("fig8", "Fig. 8", (7, 4), [("curve", "sr_test", "SR on G_test, social feedback")]))
    else:
        planned.append(("sr_test", "SR test", (6, 4), [("curve", "sr_test", "SR on G_test")]))
    if any(len(cpu_curve(run)[0]) for runs in data.conditions.values() for run in runs):
        planned.append(("sr_train_cpu", "SR train per CPU-minute", (6, 4), [("cpu", "sr_train", "SR on G_train")]))
    for stem, figure, size, panels in planned:
        if not data.conditions:
            notes.append(f"{figure} ({name}): skipped, no finished runs")
            continue
        fig, axes = plt.subplots(1, len(panels), figsize=size, squeeze=False)
        drawn = False
        for ax, (kind, what, title) in zip(axes[0], panels, strict=True):
            if kind == "bars":
                drawn |= plot_bars(ax, data, what, title)
            elif kind == "cpu":
                drawn |= plot_cpu_curves(ax, data, what, title)
            else:
                drawn |= plot_curves(ax, data, what, title, onsets=name in ("onset", "mechanisms"))
        path = _save(fig, output_dir / f"{name}_{stem}.png", drawn)
        if path is None:
            notes.append(f"{figure} ({name}): skipped, the runs have no data for it (e.g. --eval-freq 0)")
        else:
            written.append(path)
    return written, notes


# ---------------------------------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------------------------------
def experiment_tables(data: ExperimentData, baseline: str | None, alpha: float, level: int = 3) -> str:
    """An experiment's tables, each under a Markdown heading of ``level``."""
    if not data.conditions:
        return "No finished runs."
    heading = "#" * level
    parts = [f"{heading} Success rates (final evaluation)", metric_table(data, SR_METRICS)]
    parts += [f"{heading} Success rates: IQM [95% bootstrap CI] over seeds", iqm_table(data, IQM_METRICS)]
    if any(key in run.metrics for runs in data.conditions.values() for run in runs for key in PREDICATE_METRICS):
        parts += [
            f"{heading} Success rates per predicate (final evaluation, per-goal rates)",
            metric_table(data, PREDICATE_METRICS),
        ]
    parts += [f"{heading} Exploration, reward function, behaviour, imagination", metric_table(data, OTHER_METRICS)]
    parts += [f"{heading} Every run: budget, result, cost", runs_table(data)]
    budget = budget_table(data)
    if budget:
        parts += [f"{heading} SR on G_train at equal CPU-minutes (eval.csv's cpu_seconds)", budget]
    pairs = comparisons(data, baseline)
    if pairs:
        parts += [f"{heading} Welch's t-tests (p-values; * p < {alpha})", ttest_table(data, pairs, alpha)]
    else:
        parts.append("No t-tests: no baseline with runs for this experiment (see --baseline).")
    return "\n\n".join(parts)


def experiment_section(data: ExperimentData, baseline: str | None, alpha: float) -> str:
    figure = f" ({EXPERIMENTS[data.name].figure})" if data.name in EXPERIMENTS else ""
    parts = [f"## {data.name}{figure}", experiment_tables(data, baseline, alpha)]
    if data.unfinished:
        parts.append("Unfinished runs (left out): " + ", ".join(str(p) for p in data.unfinished))
    return "\n\n".join(parts)


UPDATE_BLOCK = re.compile(r"^(<!-- report\.py (?P<name>\S+) -->\n).*?^(<!-- /report\.py -->)$", re.DOTALL | re.MULTILINE)


def update_file(path: Path, found: dict[str, ExperimentData], baseline: str | None, alpha: float) -> None:
    """Rewrite the ``<!-- report.py <experiment> -->`` blocks of ``path`` with those experiments' tables."""
    if not path.is_file():
        raise SystemExit(f"--update {path}: no such file")
    text = path.read_text()
    names = [match["name"] for match in UPDATE_BLOCK.finditer(text)]
    if not names:
        raise SystemExit(
            f"--update {path}: no block to fill; mark one with a line '<!-- report.py <experiment> -->' and, "
            "further down, a line '<!-- /report.py -->'"
        )
    missing = sorted(set(names) - set(found))
    if missing:
        raise SystemExit(f"--update {path}: no runs of {', '.join(missing)} here (found: {', '.join(found) or 'none'})")
    updated = UPDATE_BLOCK.sub(
        lambda match: f"{match[1]}\n{experiment_tables(found[match['name']], baseline, alpha, level=4)}\n\n{match[3]}",
        text,
    )
    write_text_atomically(path, updated)


def main(args: Args) -> str:
    if not args.runs_dir.is_dir():
        raise SystemExit(f"no runs folder {args.runs_dir}: run scripts/run_experiments.py first, or pass --runs-dir")
    output_dir = args.output_dir or args.runs_dir / "report"
    output_dir.mkdir(parents=True, exist_ok=True)
    found = find_runs(args.runs_dir, args.experiments)
    sections, notes, figures = [], [], []
    for data in found.values():
        sections.append(experiment_section(data, args.baseline, args.alpha))
        written, skipped = experiment_figures(data, output_dir)
        figures += written
        notes += skipped
    for name in EXPERIMENTS:
        if name not in found and not args.experiments:
            notes.append(f"{EXPERIMENTS[name].figure} ({name}): skipped, no runs")
    intro = (
        f"# IMAGINE experiments: {args.runs_dir}\n\nMean ± sample standard deviation over seeds. "
        "SR: final evaluation (success rate per goal, judged by the oracle, averaged over the set). "
        "IC: interesting interactions over the last 600 training episodes (raw counts). "
        "† : read from the last row of eval.csv, final.json lacking it. —: not measured."
    )
    tail = ["## Figures", *(f"- {p.name}" for p in figures), *(f"- {note}" for note in notes)]
    report = "\n\n".join([intro, *sections, "\n".join(tail)]) + "\n"
    (output_dir / "report.md").write_text(report)
    if args.update is not None:
        update_file(args.update, found, args.baseline, args.alpha)
    print(report)
    return report


if __name__ == "__main__":
    main(tyro.cli(Args))
