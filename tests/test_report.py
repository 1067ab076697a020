import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

SCRIPTS = Path(__file__).parent.parent / "scripts"
PNG_HEADER = b"\x89PNG\r\n\x1a\n"
SETS = ("train", "test", "test_no_flower", "T1", "T2", "T3", "T4", "T5")
SR_TEST = {"early": [0.70, 0.80, 0.75], "never": [0.50, 0.55, 0.45]}


@pytest.fixture(scope="module")
def report(import_script):
    return import_script("report")


def write_run(run_dir: Path, sr_test: float, ic_test: int, with_ic=True, with_behaviour=True, finished=True):
    """A run folder with train_imagine.py's files: args.json, eval.csv, progress.csv and final.json."""
    run_dir.mkdir(parents=True)
    imagination = "none" if "never" in str(run_dir) else "cgh"
    (run_dir / "args.json").write_text(json.dumps({"imagination": imagination, "imagination_onset": 60}))
    columns = ["episodes", "timesteps", "seconds", *(f"sr_{s}" for s in SETS), "ic_train", "ic_test", "ic_extra"]
    with (run_dir / "eval.csv").open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(columns)
        for k, episodes in enumerate((100, 200, 300)):
            sr = sr_test * (k + 1) / 3
            writer.writerow([episodes, episodes * 50, k, *([sr] * len(SETS)), 10 * k, ic_test * (k + 1) / 3, k])
    with (run_dir / "progress.csv").open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["eval/ic_episodes", "eval/ic_test", "time/episodes"])
        writer.writerow([150, 1, 150])
        writer.writerow(["", "", 200])  # a row without IC, as SB3 writes between two IC logs
        writer.writerow([300, ic_test, 300])
    if not finished:
        return
    final = {
        "episodes": 300,
        "gradient_steps": 1250,
        "train_seconds": 600.0,
        "train_cpu_seconds": 1140.0,
        "sr": {s: sr_test for s in SETS} | {"train": 0.9},
        "sr_per_goal": {},
        "reward_vs_oracle": {"train": {"f1": 0.99, "precision": 1.0, "recall": 0.98}, "test": {"f1": None}},
        "imagination": {"coverage": 0.875, "precision": 0.45, "n_imagined": 124},
    }
    if with_ic:
        final["ic"] = {"train": 1000, "test": ic_test, "extra": 5}
    if with_behaviour:
        final["behaviour"] = {"water_share": 0.6, "food_share": 0.3, "adaptation_sr": 0.5}
    (run_dir / "final.json").write_text(json.dumps(final))


@pytest.fixture
def runs(tmp_path):
    runs_dir = tmp_path / "runs"
    for condition, values in SR_TEST.items():
        for seed, sr in enumerate(values):
            # early seed_2 lacks IC in final.json (read from eval.csv); never runs lack the behaviour test
            write_run(
                runs_dir / "onset" / condition / f"seed_{seed}",
                sr,
                ic_test=100 * (seed + 1) if condition == "early" else 10,
                with_ic=(condition, seed) != ("early", 2),
                with_behaviour=condition == "early",
            )
    write_run(runs_dir / "onset" / "never" / "seed_7", 0.0, 0, finished=False)  # still running
    write_run(runs_dir / "onset" / "never" / "seed_0.failed-1", 0.0, 0)  # a failed attempt kept aside
    return runs_dir


def row_of(markdown: str, first_cell: str) -> list[str]:
    for line in markdown.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells[0] == first_cell:
            return cells
    raise AssertionError(f"no row {first_cell!r} in\n{markdown}")


def test_runs_are_found_and_read(report, runs):
    found = report.find_runs(runs)
    onset = found["onset"]
    assert list(onset.conditions) == ["early", "never"]  # run_experiments' order
    assert [run.seed for run in onset.conditions["never"]] == [0, 1, 2]  # seed_7 unfinished, .failed-1 ignored
    assert onset.unfinished == [runs / "onset" / "never" / "seed_7"]
    early_2 = onset.conditions["early"][2]
    assert early_2.metrics["ic_test"] == 300 and early_2.from_eval_csv == {"ic_train", "ic_test", "ic_extra"}
    assert "reward_f1_test" not in early_2.metrics  # None in final.json and absent from eval.csv: missing, not 0
    episodes, values = report.run_curve(early_2, "ic_test")
    assert episodes.tolist() == [150, 300] and values.tolist() == [1, 300]  # IC from progress.csv
    episodes, values = report.run_curve(early_2, "sr_test")
    assert episodes.tolist() == [100, 200, 300]
    np.testing.assert_allclose(values, [0.25, 0.5, 0.75])


@pytest.mark.parametrize("text", ["", '{"sr": {"train": 0.'], ids=["empty", "torn"])
def test_a_torn_final_json_is_named_and_its_run_listed_as_unfinished(report, runs, text):
    torn = runs / "onset" / "never" / "seed_1"
    (torn / "final.json").write_text(text)  # a full disk or a crash as it was written
    with pytest.warns(UserWarning, match=rf"{torn}/final.json is torn or garbled .*listed as unfinished"):
        onset = report.find_runs(runs)["onset"]
    assert [run.seed for run in onset.conditions["never"]] == [0, 2] and torn in onset.unfinished


def test_tables_and_welch_tests(report, runs, tmp_path):
    markdown = report.main(report.Args(runs_dir=runs, output_dir=tmp_path / "out"))
    assert (tmp_path / "out" / "report.md").read_text() == markdown
    early, never = SR_TEST["early"], SR_TEST["never"]
    sr_row = row_of(markdown.split("### Exploration")[0], "early onset")
    assert sr_row[1] == "3"
    assert sr_row[3] == f"{np.mean(early):.2f} ± {np.std(early, ddof=1):.2f}" == "0.75 ± 0.05"
    assert sr_row[2] == "0.90 ± 0.00"  # SR train
    other = markdown.split("### Exploration")[1].split("### Welch")[0]
    early_other, never_other = row_of(other, "early onset"), row_of(other, "no imagination")
    # IC test: 100 and 200 from final.json, 300 from eval.csv's last row (marked)
    assert early_other[3] == "200 ± 100 †"
    assert never_other[3] == "10 ± 0" and never_other[8] == "—"  # no behaviour measured for the baseline
    assert early_other[8] == "0.60 ± 0.00" and early_other[7] == "—"  # R F1 on test: None everywhere
    assert early_other[10] == "0.67 ± 0.00" and never_other[10] == "—"  # water 0.6 of the 0.6 + 0.3 brought
    p_value = stats.ttest_ind(early, never, equal_var=False).pvalue
    assert p_value < 0.05
    ttests = markdown.split("### Welch")[1]
    assert row_of(ttests, "early onset vs no imagination")[1] == f"{p_value:.3g} *"
    assert "half-way" not in ttests  # a condition without runs is not compared
    assert str(runs / "onset" / "never" / "seed_7") in markdown
    # Every run's budget, result and cost, one row each.
    every_run = markdown.split("### Every run")[1].split("### Welch")[0]
    assert every_run.count("| early onset |") == 3 and every_run.count("| no imagination |") == 3
    assert row_of(every_run, "early onset")[1:] == ["0", "300", "1,250", "0.90", f"{early[0]:.2f}", "10.0", "19.0"]


def test_summaries_and_p_values(report):
    summary = report.summarise([1.0, 2.0, 4.0])
    assert summary.n == 3 and summary.mean == pytest.approx(7 / 3) and summary.std == pytest.approx(np.std([1, 2, 4], ddof=1))
    assert math.isnan(report.summarise([0.5]).std) and report.summarise([]) is None
    assert report.format_summary(report.summarise([0.5]), "sr_test", 1, False) == "0.50"
    assert report.format_summary(report.summarise([0.5, 0.7]), "sr_test", 3, False) == "0.60 ± 0.14 (n=2)"
    assert math.isnan(report.welch_p_value([0.1], [0.2, 0.3])) and math.isnan(report.welch_p_value([1, 1], [2, 2]))
    assert report.welch_p_value([0.1, 0.2, 0.4], [0.5, 0.6]) == pytest.approx(
        stats.ttest_ind([0.1, 0.2, 0.4], [0.5, 0.6], equal_var=False).pvalue
    )


def test_figures_are_png_files_and_missing_groups_are_noted(report, runs, tmp_path):
    out = tmp_path / "out"
    markdown = report.main(report.Args(runs_dir=runs, output_dir=out))
    for name in ("onset_fig3a_sr_test.png", "onset_fig3b_behaviour.png", "onset_fig6_ic.png"):
        data = (out / name).read_bytes()
        assert data.startswith(PNG_HEADER) and len(data) > 1000, name
        assert f"- {name}" in markdown
    for figure in ("Fig. 4 (architecture)", "Fig. 9, Table 3 (mechanisms)", "Fig. 8 (relaxations)"):
        assert f"{figure}: skipped, no runs" in markdown
    assert not list(out.glob("architecture_*.png"))


def test_mean_curves_cover_the_episodes_common_to_all_seeds(report, runs):
    early = report.find_runs(runs)["onset"].conditions["early"]
    episodes, mean, std = report.mean_curve(early, "sr_test")
    assert episodes.tolist() == [100, 200, 300]
    np.testing.assert_allclose(mean[-1], np.mean(SR_TEST["early"]))
    np.testing.assert_allclose(std[-1], np.std(SR_TEST["early"], ddof=1))


def test_an_unknown_experiment_and_an_explicit_baseline(report, runs, tmp_path):
    (runs / "onset").rename(runs / "pilot")
    markdown = report.main(report.Args(runs_dir=runs, output_dir=tmp_path / "out", baseline="never"))
    assert "## pilot" in markdown and row_of(markdown.split("### Welch")[1], "early vs never")[1].endswith("*")
    assert (tmp_path / "out" / "pilot_sr_test.png").read_bytes().startswith(PNG_HEADER)
    with pytest.raises(SystemExit, match="no runs folder"):
        report.main(report.Args(runs_dir=tmp_path / "nowhere"))


def test_the_command_line(runs, tmp_path):
    command = [sys.executable, str(SCRIPTS / "report.py"), "--runs-dir", str(runs), "--output-dir", str(tmp_path / "out")]
    result = subprocess.run([*command, "--experiments", "onset"], capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 0, result.stderr
    assert "## onset" in result.stdout and (tmp_path / "out" / "report.md").exists()
    assert "architecture" not in result.stdout  # only the experiments asked for


def test_iqm_and_its_bootstrap_interval(report, runs, tmp_path):
    # The IQM drops the top and bottom quarter: one wild seed out of five does not move it.
    iqm, low, high = report.iqm_with_interval([0.1, 0.2, 0.3, 0.4, 10.0])
    assert iqm == pytest.approx(0.3) and low <= iqm <= high and high < 10.0
    assert report.iqm_with_interval([0.1, 0.2, 0.3, 0.4, 10.0]) == (iqm, low, high)  # seeded resampling
    single = report.iqm_with_interval([0.5])
    assert single[0] == 0.5 and math.isnan(single[1]) and math.isnan(single[2])
    markdown = report.main(report.Args(runs_dir=runs, output_dir=tmp_path / "out"))
    table = markdown.split("### Success rates: IQM")[1].split("###")[0]
    early = SR_TEST["early"]
    expected, low, high = report.iqm_with_interval(early)
    assert row_of(table, "early onset")[3] == f"{expected:.2f} [{low:.2f}, {high:.2f}]"


def test_sr_at_equal_cpu_minutes_and_updates_per_transition(report, runs, tmp_path):
    # Two runs that log eval.csv's cpu_seconds: batch 512 reaches SR 0.4 at 30 CPU-minutes, batch 256 at 15.
    for batch, minutes in ((512, (10, 30, 60)), (256, (5, 15, 35))):
        run_dir = runs / "updates" / f"batch{batch}" / "seed_0"
        run_dir.mkdir(parents=True)
        (run_dir / "args.json").write_text(json.dumps({"batch_size": batch, "imagination": "cgh"}))
        rows = ["episodes,cpu_seconds,sr_train"] + [f"{100 * k},{60 * m},{0.2 * k}" for k, m in enumerate(minutes, 1)]
        (run_dir / "eval.csv").write_text("\n".join(rows) + "\n")
        facts = {"episodes": 300, "env_steps": 15_000, "gradient_steps": 1_500, "train_cpu_seconds": 60 * minutes[-1]}
        (run_dir / "final.json").write_text(json.dumps({**facts, "sr": {"train": 0.65}}))
    data = report.find_runs(runs)["updates"]
    fast, slow = data.conditions["batch256"][0], data.conditions["batch512"][0]
    assert report.updates_per_transition(slow) == pytest.approx(1_500 * 512 / 15_000)
    assert report.value_at_cpu(slow, 30) == pytest.approx(0.4) and report.value_at_cpu(slow, 45) == pytest.approx(0.5)
    assert report.value_at_cpu(fast, 45) is None  # past its last evaluation: not extrapolated
    markdown = report.main(report.Args(runs_dir=runs, output_dir=tmp_path / "out", experiments=("updates",)))
    table = markdown.split("### SR on G_train at equal CPU-minutes")[1].split("###")[0]
    assert row_of(table, "batch512")[1:] == ["0", "512", "51", "0.25", "0.40", "0.50", "0.60", "0.65", "60.0"]
    assert row_of(table, "batch256")[4:8] == ["0.40", "0.55", "—", "—"]
    assert (tmp_path / "out" / "updates_sr_train_cpu.png").read_bytes().startswith(PNG_HEADER)
    # Runs without cpu_seconds (the onset fixture's) get neither the table nor the figure.
    onset = report.main(report.Args(runs_dir=runs, output_dir=tmp_path / "onset", experiments=("onset",)))
    assert "equal CPU-minutes" not in onset and not (tmp_path / "onset" / "onset_sr_train_cpu.png").exists()


def test_the_cpu_figure_names_each_condition_once_even_when_its_first_run_lacks_cpu_seconds(report, runs):
    import matplotlib.pyplot as plt

    for seed, with_cpu in ((0, False), (1, True), (2, True)):
        run_dir = runs / "updates" / "batch512" / f"seed_{seed}"
        run_dir.mkdir(parents=True)
        (run_dir / "args.json").write_text(json.dumps({"batch_size": 512}))
        header, row = ("episodes,cpu_seconds,sr_train", "100,60,0.2") if with_cpu else ("episodes,sr_train", "100,0.2")
        (run_dir / "eval.csv").write_text(f"{header}\n{row}\n")
        (run_dir / "final.json").write_text(json.dumps({"sr": {"train": 0.2}}))
    fig, ax = plt.subplots()
    assert report.plot_cpu_curves(ax, report.find_runs(runs)["updates"], "sr_train", "SR")
    assert ax.get_legend_handles_labels()[1] == ["batch512"] and len(ax.get_lines()) == 2
    plt.close(fig)


def test_sr_per_predicate_averages_every_goal_of_it_and_only_then(report, runs, tmp_path):
    from playground_env import TEST_GOALS, TRAIN_GOALS

    # Train goals: go 1.0, grasp 0.5, grow 0.1; test goals: grasp 0.3, grow 0.0.
    rates = {"go": 1.0, "grasp": 0.5, "grow": 0.1}
    per_goal = {g: rates[g.split()[0]] for g in TRAIN_GOALS} | {g: 0.3 if g.startswith("grasp") else 0.0 for g in TEST_GOALS}
    for seed, goals in enumerate((per_goal, {g: r for g, r in per_goal.items() if g != "grow any cat"})):
        run_dir = runs / "families" / "early" / f"seed_{seed}"
        run_dir.mkdir(parents=True)
        (run_dir / "final.json").write_text(json.dumps({"sr": {"train": 0.5}, "sr_per_goal": goals}))
    data = report.find_runs(runs)["families"]
    whole, partial = data.conditions["early"]
    assert whole.metrics["sr_train_go"] == 1.0 and whole.metrics["sr_train_grasp"] == 0.5
    assert whole.metrics["sr_train_grow"] == pytest.approx(0.1)
    assert whole.metrics["sr_test_grasp"] == pytest.approx(0.3) and whole.metrics["sr_test_grow"] == 0.0
    assert "sr_test_go" not in whole.metrics  # no test goal is a go goal
    assert "sr_train_grow" not in partial.metrics and partial.metrics["sr_train_grasp"] == 0.5  # a grow goal missing
    markdown = report.main(report.Args(runs_dir=runs, output_dir=tmp_path / "out", experiments=("families",)))
    table = markdown.split("### Success rates per predicate")[1].split("###")[0]
    assert "grow (train, 46 goals)" in table and "grasp (test, 15 goals)" in table
    assert row_of(table, "early")[1:] == ["2", "1.00 ± 0.00", "0.50 ± 0.00", "0.10 (n=1)", "0.30 ± 0.00", "0.00 ± 0.00"]
    # The onset fixture's runs have no per-goal rates: no table.
    assert "per predicate" not in report.main(report.Args(runs_dir=runs, output_dir=tmp_path / "o", experiments=("onset",)))


def test_update_rewrites_only_the_marked_blocks(report, runs, tmp_path):
    page = tmp_path / "RESULTS.md"
    before, after = "# Results\n\nProse that stays.\n\n", "\n\n## What reproduces\n\nMore prose.\n"
    page.write_text(f"{before}<!-- report.py onset -->\nstale table\n<!-- /report.py -->{after}")
    markdown = report.main(report.Args(runs_dir=runs, output_dir=tmp_path / "out", update=page))
    text = page.read_text()
    assert text.startswith(before + "<!-- report.py onset -->\n") and text.endswith("<!-- /report.py -->" + after)
    assert "stale table" not in text
    block = text.split("<!-- report.py onset -->\n")[1].split("<!-- /report.py -->")[0]
    # The report's tables, headings one level deeper; no experiment heading, no list of unfinished runs.
    section = markdown.split("\n## onset")[1].split("\n\n", 1)[1].split("\n\nUnfinished runs")[0]
    assert "### Welch" in section and block.strip() == section.replace("### ", "#### ")
    report.main(report.Args(runs_dir=runs, output_dir=tmp_path / "out", update=page))
    assert page.read_text() == text  # a second update changes nothing
    assert not list(tmp_path.glob(".RESULTS.md*"))  # no temporary file left


def test_update_refuses_a_file_it_cannot_fill(report, runs, tmp_path):
    page = tmp_path / "RESULTS.md"
    for text, message in (
        ("no markers at all\n", "no block to fill"),
        ("<!-- report.py mechanisms -->\n<!-- /report.py -->\n", "no runs of mechanisms"),
    ):
        page.write_text(text)
        with pytest.raises(SystemExit, match=message):
            report.main(report.Args(runs_dir=runs, output_dir=tmp_path / "out", update=page))
        assert page.read_text() == text
    with pytest.raises(SystemExit, match="no such file"):
        report.main(report.Args(runs_dir=runs, output_dir=tmp_path / "out", update=tmp_path / "missing.md"))


def test_the_water_share_of_supplies_brought_needs_a_supply_brought(report):
    assert report.final_metrics({"behaviour": {"water_share": 0.3, "food_share": 0.1}})["water_of_brought"] == pytest.approx(
        0.75
    )
    assert "water_of_brought" not in report.final_metrics({"behaviour": {"water_share": 0.0, "food_share": 0.0}})
    assert "water_of_brought" not in report.final_metrics({})
