"""What a short run learned, to look at: its learning curve, and a GIF of it beside the shipped agent.

    python scripts/demo_report.py                        # the run of `make demo`, runs/demo
    python scripts/demo_report.py --run-dir runs/imagine --goals "go left" "grow any plant"
    python scripts/demo_report.py --shipped-model pretrained/imagine_2020_release.zip   # beside the release's agent

Reads a run folder of ``examples/train_imagine.py`` (``eval.csv``, ``final.json``, ``model.zip``) and writes into it
``learning_curve.png`` (success rate on train and test goals against training episodes: the periodic evaluations
of ``eval.csv`` and the final one of ``final.json``) and ``beside_shipped.gif`` (the run's agent, left, and the
shipped agent ``pretrained/imagine.zip``, right, each goal on the same scene). It prints a table of both agents'
final success rates on train and test goals and per predicate, R's F1 against the oracle, and the GIF's episodes
(``examples/evaluate.py`` gives every goal set).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import tyro
from gymnasium.error import DependencyNotInstalled
from PIL import Image, ImageDraw

import playground_env  # registers Playground-v1
from sb3_imagine import ImagineDDPG
from sb3_imagine.language import Vocabulary
from sb3_imagine.play import play

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ROOT / "pretrained"
FRAME_WIDTH = 360  # pixels per agent in the GIF (the env draws 600)
LABEL_HEIGHT = 22


@dataclass
class Args:
    run_dir: Path = Path("runs/demo")
    """folder of the run (eval.csv, final.json, model.zip); the plot and the GIF are written into it"""
    shipped_dir: Path = SHIPPED
    """folder of the agent to compare with (imagine.zip and its run's final.json)"""
    shipped_model: Path | None = None
    """another agent to compare with, its figures in <stem>.final.json beside it (e.g.
    pretrained/imagine_2020_release.zip); None: --shipped-dir's"""
    goals: tuple[str, ...] = ("go left", "grasp any animal", "grasp red tree")
    """sentences both agents pursue in the GIF, one scene each (grasp red tree is a test goal)"""
    seed: int = 3
    """seed of the first goal's scene (the next goals use seed + 1, ...)"""
    fps: int = 10
    """frames per second of the GIF"""


def main(args: Args) -> dict[str, Path]:
    model_path, final_path, eval_path = (args.run_dir / name for name in ("model.zip", "final.json", "eval.csv"))
    if args.shipped_model is None:
        shipped_path, shipped_final = args.shipped_dir / "imagine.zip", args.shipped_dir / "final.json"
    else:
        shipped_path = args.shipped_model
        shipped_final = shipped_path.with_name(shipped_path.stem + ".final.json")
    missing = [path for path in (model_path, final_path, shipped_path, shipped_final) if not path.is_file()]
    if missing:
        raise SystemExit(f"missing {', '.join(map(str, missing))}: give a finished run of examples/train_imagine.py")
    if not args.goals or args.fps < 1:
        raise SystemExit(f"give at least one goal and a positive --fps, got {list(args.goals)} and {args.fps}")
    vocabulary = Vocabulary(playground_env.VOCABULARY)
    for goal in args.goals:
        try:
            vocabulary.encode(goal)
        except ValueError as error:
            raise SystemExit(str(error)) from None
    final, shipped = json.loads(final_path.read_text()), json.loads(shipped_final.read_text())
    curve = args.run_dir / "learning_curve.png"
    plot_learning_curve(read_csv(eval_path) if eval_path.is_file() else [], final, curve)
    try:  # made before the models load, so that a missing pygame is said at once
        env = gym.make("Playground-v1", render_mode="rgb_array")
    except DependencyNotInstalled as error:
        raise SystemExit(str(error)) from None
    agents = {
        f"this run ({final['episodes']:,} episodes)": ImagineDDPG.load(model_path, device="cpu", buffer_size=1),
        f"shipped ({shipped['episodes']:,} episodes)": ImagineDDPG.load(shipped_path, device="cpu", buffer_size=1),
    }
    gif = args.run_dir / "beside_shipped.gif"
    outcomes = write_gif(agents, env, args.goals, args.seed, args.fps, gif)
    env.close()
    print(table([final, shipped], list(agents), outcomes))
    print(f"\nlearning curve: {curve}\nthe two agents side by side: {gif}")
    return {"curve": curve, "gif": gif}


def read_csv(path: Path) -> list[dict[str, float]]:
    with path.open(newline="") as file:
        return [{key: float(value) for key, value in row.items() if value} for row in csv.DictReader(file)]


def plot_learning_curve(rows: list[dict[str, float]], final: dict, path: Path) -> None:
    """Success rates against training episodes: the periodic evaluations (lines) and the final one (points)."""
    import matplotlib

    matplotlib.use("Agg")  # a file, no display
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6, 3.6), dpi=120)
    for name, colour in (("train", "tab:blue"), ("test", "tab:orange")):
        points = [(row["episodes"], row[f"sr_{name}"]) for row in rows if f"sr_{name}" in row]
        if points:
            axis.plot(*zip(*points, strict=True), marker="o", color=colour, label=f"{name} goals")
        axis.plot([final["episodes"]], [final["sr"][name]], marker="*", markersize=12, color=colour, linestyle="none")
    axis.plot([], [], marker="*", color="grey", linestyle="none", label="final evaluation")
    axis.set(xlabel="training episodes", ylabel="success rate", ylim=(0, 1), xlim=(0, None))
    axis.set_title("success rate (the oracle's verdict on the final state)", fontsize=10)
    axis.grid(alpha=0.3)
    axis.legend(fontsize=8)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    plt.close(figure)


def write_gif(
    agents: dict[str, ImagineDDPG], env: gym.Env, goals: tuple[str, ...], seed: int, fps: int, path: Path
) -> dict[str, list[bool]]:
    """The agents side by side, one goal after another on the same scene; returns each agent's success per goal."""
    outcomes: dict[str, list[bool]] = {name: [] for name in agents}
    frames: list[Image.Image] = []
    for index, goal in enumerate(goals):
        episodes = [play(model, env, goal, seed=seed + index) for model in agents.values()]
        for name, episode in zip(agents, episodes, strict=True):
            outcomes[name].append(episode.success)
        # Both episodes last 50 steps: 51 frames each, the reset included.
        for step in range(len(episodes[0].frames)):
            frames.append(_beside([episode.frames[step] for episode in episodes], list(agents), episodes, step))
        frames += [frames[-1]] * fps  # hold the last frame for a second
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=1000 // fps, loop=0)
    return outcomes


def _beside(images: list[np.ndarray], names: list[str], episodes: list, step: int) -> Image.Image:
    """One GIF frame: each agent's frame, scaled to FRAME_WIDTH, under a label (with its verdict at the end)."""
    last = step == len(episodes[0].frames) - 1
    height = round(images[0].shape[0] * FRAME_WIDTH / images[0].shape[1])
    canvas = Image.new("RGB", (FRAME_WIDTH * len(images), height + LABEL_HEIGHT), "white")
    draw = ImageDraw.Draw(canvas)
    for column, (image, name, episode) in enumerate(zip(images, names, episodes, strict=True)):
        canvas.paste(Image.fromarray(image).resize((FRAME_WIDTH, height)), (column * FRAME_WIDTH, LABEL_HEIGHT))
        verdict = (": success" if episode.success else ": failure") if last else ""
        draw.text((column * FRAME_WIDTH + 6, 5), name + verdict, fill=(25, 25, 25))
    return canvas


def table(finals: list[dict], names: list[str], outcomes: dict[str, list[bool]]) -> str:
    """Both agents' final success rates on train and test goals and per predicate, R's F1, and their GIF episodes."""
    rows = [("", *names)]
    for name in ("train", "test"):
        rows.append((f"SR {name} goals", *(f"{final['sr'][name]:.2f}" for final in finals)))
    for predicate in ("go", "grasp", "grow"):
        goals = [goal for goal in playground_env.TRAIN_GOALS if goal.split()[0] == predicate]
        rates = [[final["sr_per_goal"][goal] for goal in goals if goal in final["sr_per_goal"]] for final in finals]
        if all(rates):
            rows.append((f"SR {predicate} (train)", *(f"{np.mean(share):.2f}" for share in rates)))
    for name in ("train", "test"):
        scores = [final.get("reward_vs_oracle", {}).get(name, {}).get("f1") for final in finals]
        rows.append((f"R's F1 ({name})", *("n/a" if score is None else f"{score:.2f}" for score in scores)))
    rows.append(("GIF successes", *(f"{sum(outcomes[name])} of {len(outcomes[name])}" for name in names)))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(cell.ljust(width) for cell, width in zip(row, widths, strict=True)) for row in rows)


if __name__ == "__main__":
    main(tyro.cli(Args))
