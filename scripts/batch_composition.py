"""Which goals fill the policy's batches, and which of them get the positive rewards?

    python scripts/batch_composition.py runs/demo/checkpoints/model_1500_episodes
    python scripts/batch_composition.py CHECKPOINT --batches 40 --batch-size 1536

Loads a checkpoint folder written by ``examples/train_imagine.py`` (``model.zip``, ``replay_buffer.pkl`` and
``state.pkl``: a checkpoint that still keeps its replay buffer), attaches the model's reward function R and draws
``--batches`` batches as training does (goal-balanced episodes, candidate goals, R's verdicts, half of each batch
positive where possible). Per predicate (the goal's first word: go, grasp, grow) and origin (a known goal, heard
from the social partner, or an imagined one): its share of the batch's transitions and its share of the batch
given a positive reward.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import torch as th
import tyro

from playground_env import VOCABULARY, PlaygroundEnv
from sb3_imagine import ImagineDDPG
from sb3_imagine.buffers import ImagineReplayBuffer
from sb3_imagine.checkpoint import CHECKPOINT_FILES, load_checkpoint_model
from sb3_imagine.goals import GoalRepertoire
from sb3_imagine.language import Vocabulary


@dataclass
class Args:
    checkpoint: tyro.conf.Positional[Path]
    """a checkpoint folder of train_imagine.py that keeps its replay buffer (one of the newest two)"""
    batches: int = 40
    """batches to draw"""
    batch_size: int = 512
    """transitions per batch"""
    torch_threads: int = 1
    """torch threads"""


Group = tuple[str, str]  # (predicate, "known" or "imagined")


def load(checkpoint: Path) -> ImagineDDPG:
    """The checkpoint's model with its replay buffer and R attached, as training left them."""
    missing = [name for name in CHECKPOINT_FILES if not (checkpoint / name).is_file()]
    if missing:
        raise SystemExit(
            f"{checkpoint} lacks {', '.join(missing)}: give a checkpoint folder of train_imagine.py that keeps its "
            "replay buffer (the newest two do)"
        )
    model = load_checkpoint_model(checkpoint, PlaygroundEnv(), device="cpu")
    if not isinstance(model, ImagineDDPG):
        raise SystemExit(f"{checkpoint} holds a {type(model).__name__}, not an ImagineDDPG")
    return model


def composition(model: ImagineDDPG, n_batches: int, batch_size: int) -> tuple[dict[Group, float], dict[Group, float]]:
    """(share of the transitions, share of the transitions with a positive reward) per group, over the batches."""
    buffer = model.replay_buffer
    assert isinstance(buffer, ImagineReplayBuffer)
    vocabulary = Vocabulary(VOCABULARY)
    known = set(GoalRepertoire.of(model).known_goals)
    drawn: Counter[Group] = Counter()
    positive: Counter[Group] = Counter()
    for _ in range(n_batches):
        batch = buffer.sample(batch_size)
        sentences = vocabulary.decode_batch(batch.observations["desired_goal"].cpu().numpy())
        for sentence, reward in zip(sentences, batch.rewards[:, 0].tolist(), strict=True):
            group = (sentence.split()[0], "known" if sentence in known else "imagined")
            drawn[group] += 1
            positive[group] += reward == 0.0
    total = n_batches * batch_size
    groups = sorted(drawn)
    return {g: drawn[g] / total for g in groups}, {g: positive[g] / total for g in groups}


def table(shares: dict[Group, float], positives: dict[Group, float]) -> str:
    all_positive = sum(positives.values())
    rows = [
        "| predicate | goals | share of the batch | share of the batch, positive | share of the positives |",
        "| --- | --- | --- | --- | --- |",
    ]
    for (predicate, origin), share in shares.items():
        positive = positives[predicate, origin]
        of_positives = positive / all_positive if all_positive else float("nan")
        rows.append(f"| {predicate} | {origin} | {share:.3f} | {positive:.3f} | {of_positives:.2f} |")
    rows.append(f"| all | | 1.000 | {all_positive:.3f} | 1.00 |")
    return "\n".join(rows)


def main(args: Args) -> str:
    if args.batches < 1 or args.batch_size < 1:
        raise SystemExit(f"--batches and --batch-size must be positive, got {args.batches} and {args.batch_size}")
    th.set_num_threads(args.torch_threads)
    model = load(args.checkpoint)
    buffer = model.replay_buffer
    assert isinstance(buffer, ImagineReplayBuffer)
    text = f"{args.checkpoint}: {buffer.size():,} transitions, {args.batches} batches of {args.batch_size}\n\n" + table(
        *composition(model, args.batches, args.batch_size)
    )
    print(text)
    return text


if __name__ == "__main__":
    main(tyro.cli(Args))
