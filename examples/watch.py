"""Watch a trained IMAGINE agent pursue a sentence: a GIF, or a window.

    python examples/watch.py "grasp red cat"                                   # the shipped agent -> grasp_red_cat.gif
    python examples/watch.py "grow any plant" --model runs/imagine/model.zip   # an agent of yours
    python examples/watch.py "go left" --human                                 # a pygame window
    python examples/watch.py "grasp red tree" --episodes 3                     # a test goal, three scenes

The frames show the scene, the goal and, on the last frame, what the social partner said. Any
sentence made of the agent's words works: train goals, test goals and imagined ones; the social
partner organises a scene where the sentence can come true when the grammar knows it.
"""

from __future__ import annotations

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
from sb3_imagine.play import Episode, play

SHIPPED_MODEL = Path(__file__).resolve().parent.parent / "pretrained" / "imagine.zip"


@dataclass
class Args:
    goal: tyro.conf.Positional[str]
    """the sentence to pursue, e.g. "grasp red cat" """
    model: Path = SHIPPED_MODEL
    """the agent to load (a model.zip written by examples/train_imagine.py)"""
    output_dir: Path = Path(".")
    """folder of the GIF, named after the sentence (grasp_red_cat.gif)"""
    human: bool = False
    """open a window instead of writing a GIF (needs pygame: pip install "sb3-imagine[render]")"""
    episodes: int = 1
    """episodes to play, one after another, each in a new scene"""
    seed: int = 0
    """seed of the first scene (the next ones use seed + 1, ...)"""
    fps: int = 10
    """frames per second of the GIF"""


def with_stones(episode: Episode) -> list[np.ndarray]:
    """The episode's frames, those where the agent acts on a stepping stone captioned with it."""
    frames = []
    for step, frame in enumerate(episode.frames):
        acted = episode.acted_goals[step] if step < len(episode.acted_goals) else episode.goal
        if acted == episode.goal:
            frames.append(frame)
            continue
        image = Image.fromarray(frame)
        ImageDraw.Draw(image).text((8, image.height - 18), f"on the way: {acted}", fill=(200, 40, 40))
        frames.append(np.asarray(image))
    return frames


def main(args: Args) -> list[bool]:
    if not args.model.is_file():
        raise SystemExit(
            f"no model at {args.model}: train one with `python examples/train_imagine.py` and pass "
            "--model runs/imagine/model.zip"
        )
    if args.episodes < 1 or args.fps < 1:
        raise SystemExit(f"--episodes and --fps must be positive, got {args.episodes} and {args.fps}")
    goal = " ".join(args.goal.split())
    if not goal:
        raise SystemExit('the sentence is empty: give one of the agent\'s words, e.g. "grasp red cat"')
    try:
        Vocabulary(playground_env.VOCABULARY).encode(goal)
    except ValueError as error:
        raise SystemExit(str(error)) from None
    try:  # made before the model loads, so that a missing pygame is said at once
        env = gym.make("Playground-v1", render_mode="human" if args.human else "rgb_array")
    except DependencyNotInstalled as error:
        raise SystemExit(str(error)) from None
    # Watching needs no env in the model and no replay memory: the smallest buffer instead of the saved capacity.
    model = ImagineDDPG.load(args.model, device="cpu", buffer_size=1)
    frames: list[np.ndarray] = []
    successes = []
    for index in range(args.episodes):
        episode = play(model, env, goal, seed=args.seed + index)
        successes.append(episode.success)
        if not args.human:  # a window keeps no frames
            shown = with_stones(episode)
            frames += shown + [shown[-1]] * args.fps  # hold the last frame for a second
        said = ", ".join(episode.descriptions) or "nothing"
        print(f"episode {index + 1}: {'success' if episode.success else 'failure'}; the social partner said: {said}")
        stones = [acted for acted in episode.acted_goals if acted != goal]
        if stones:
            print(f"  acted on the stepping stone '{stones[0]}' for {len(stones)} of {len(episode.acted_goals)} steps")
    env.close()
    if not args.human:
        output = args.output_dir / (goal.replace(" ", "_") + ".gif")
        args.output_dir.mkdir(parents=True, exist_ok=True)
        images = [Image.fromarray(frame) for frame in frames]
        images[0].save(output, save_all=True, append_images=images[1:], duration=1000 // args.fps, loop=0)
        with Image.open(output) as gif:  # what the file holds: the writer merges identical frames into a longer one
            print(f"wrote {output} ({gif.n_frames} frames, {len(images) * (1000 // args.fps) / 1000:.1f} s)")
    return successes


if __name__ == "__main__":
    main(tyro.cli(Args))
