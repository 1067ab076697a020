"""Throughput of the IMAGINE learner against a bare fp32 yardstick, and where a round's time goes.

In one process:

1. the **yardstick**: a bare fp32 update of the paper's critic shapes (per-object Linear 87 -> 256 -> 261
   with ReLU, sum over 3 objects, head 261 -> 256 -> 1, Adam, batch 256), one DDPG update counted as
   3 such passes, in sample-gradients per second (batch x updates / s);
2. ``ImagineDDPG`` + ``LearnedRewardCallback`` (CGH on) with the given settings (the defaults by
   default) on Playground-v1: after a warm-up that fills the buffer and fits R once, a few rounds are
   timed, split into env (rollouts, policy inference, callback), sampling (goal-balanced draws, state
   gathering, relabelling from the decision cache), decision-cache refresh (R on new episodes) and
   the update itself; sample-gradients/s counts sampling, relabelling and updates;
3. one reward fit and the rescoring of the whole buffer that follows it, with the rescoring rate
   and what it comes to for larger buffers.

Usage: python benchmarks/loop_throughput.py [--torch-threads 2] [--batch-size N] [--mixed-precision auto]
"""

from __future__ import annotations

import argparse
import platform
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import torch as th
from stable_baselines3.common.env_util import make_vec_env
from torch import nn

import playground_env  # noqa: F401 (registers the env)
from sb3_imagine import ImagineDDPG, LearnedRewardCallback
from sb3_imagine.ddpg import MIXED_PRECISION, bf16_is_fast

YARDSTICK_BATCH = 256
PASSES_PER_UPDATE = 3


def yardstick(n_updates: int = 100, n_warm_up: int = 50) -> float:
    """Sample-gradients/s of the bare fp32 critic update (batch 256, 3 passes per DDPG update)."""
    encoder = nn.Sequential(nn.Linear(87, 256), nn.ReLU(), nn.Linear(256, 261), nn.ReLU())
    head = nn.Sequential(nn.Linear(261, 256), nn.ReLU(), nn.Linear(256, 1))
    optimizer = th.optim.Adam([*encoder.parameters(), *head.parameters()], lr=1e-3)
    objects, targets = th.randn(YARDSTICK_BATCH, 3, 87), th.randn(YARDSTICK_BATCH, 1)

    def update() -> None:
        # (batch, 3, 87) -> (batch, 3, 261) -> (batch, 261) -> (batch, 1)
        loss = (head(encoder(objects).sum(dim=1)) - targets).pow(2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    for _ in range(n_warm_up):
        update()
    start = time.perf_counter()
    for _ in range(n_updates):
        update()
    return YARDSTICK_BATCH * n_updates / (PASSES_PER_UPDATE * (time.perf_counter() - start))


def timed(totals: dict[str, float], name: str, function: Callable[..., Any]) -> Callable[..., Any]:
    """``function`` with its wall-clock time added to ``totals[name]`` (instance-level wrapper, benchmark only)."""

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return function(*args, **kwargs)
        finally:
            totals[name] += time.perf_counter() - start

    return wrapper


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-envs", type=int, default=6, help="parallel envs (DummyVecEnv)")
    parser.add_argument("--batch-size", type=int, default=None, help="transitions per gradient step (default: ImagineDDPG's)")
    parser.add_argument("--gradient-steps", type=int, default=None, help="gradient steps per round (default: ImagineDDPG's)")
    parser.add_argument("--mixed-precision", choices=MIXED_PRECISION, default="auto", help="precision of the updates")
    parser.add_argument("--torch-threads", type=int, default=2, help="torch threads")
    parser.add_argument("--rounds", type=int, default=6, help="timed rounds of 2 episodes per env")
    parser.add_argument("--device", default="cpu", help="torch device (cpu or cuda)")
    args = parser.parse_args()
    th.set_num_threads(args.torch_threads)
    bare = yardstick()

    env = make_vec_env("playground_env:Playground-v1", n_envs=args.n_envs, seed=0)
    overrides = {k: v for k, v in (("batch_size", args.batch_size), ("gradient_steps", args.gradient_steps)) if v}
    model = ImagineDDPG("ImaginePolicy", env, mixed_precision=args.mixed_precision, seed=0, device=args.device, **overrides)
    steps_per_round = 100 * args.n_envs  # 2 episodes of 50 steps per env
    warm_up_episodes = 2 * args.n_envs * max(1, -(-240 // (2 * args.n_envs)))
    # R is fitted once, at the end of the warm-up; the next fit would come 10**9 episodes later.
    callback = LearnedRewardCallback(
        imagination="cgh", imagination_onset=0, first_reward_update=warm_up_episodes, reward_update_freq=10**9
    )
    model.learn(warm_up_episodes * 50, callback=callback)  # fills the buffer, fits R once, imagines
    model.train(gradient_steps=20, batch_size=model.batch_size)  # warms torch up and scores the buffer

    totals: dict[str, float] = defaultdict(float)
    buffer = model.replay_buffer
    buffer._refresh_decisions = timed(totals, "refresh", buffer._refresh_decisions)  # type: ignore[method-assign]
    buffer.sample = timed(totals, "sample", buffer.sample)  # type: ignore[method-assign]
    model.train = timed(totals, "train", model.train)  # type: ignore[method-assign]
    model.collect_rollouts = timed(totals, "rollouts", model.collect_rollouts)  # type: ignore[method-assign]
    updates_before, start = model._n_updates, time.perf_counter()
    model.learn(args.rounds * steps_per_round, callback=callback, reset_num_timesteps=False)
    seconds = time.perf_counter() - start
    n_updates = model._n_updates - updates_before
    learner_seconds = totals["train"]
    sample_gradients = model.batch_size * n_updates / learner_seconds

    # One reward fit, then the rescoring of every stored state against every candidate goal.
    fit_metrics = callback.trainer.fit()
    refresh_before = totals["refresh"]
    buffer.sample(model.batch_size)
    rescore_seconds = totals["refresh"] - refresh_before
    n_pairs = (buffer.lengths > 0).sum() * (buffer.max_episode_steps + 1) * len(buffer.decisions.column_goals)
    pairs_per_second = n_pairs / rescore_seconds

    device = model.device
    precision = "bf16 autocast" if model.use_bf16 else "fp32"
    print(
        f"machine: {platform.machine()} ({platform.processor() or 'cpu'}), {th.get_num_threads()} torch threads, "
        f"device {device}"
    )
    print(f"bf16 fast on this device: {bf16_is_fast(device)}; updates in {precision}")
    print(
        f"settings: {args.n_envs} envs, batch {model.batch_size}, {model.gradient_steps} gradient steps per round of "
        f"{2 * args.n_envs} episodes, {buffer.last_stats.n_candidates} candidate goals"
    )
    print(f"bare fp32 yardstick (critic shapes, batch {YARDSTICK_BATCH}, 3 passes per update): {bare:,.0f} sample-gradients/s")
    print(f"learner, sampling and relabelling included: {sample_gradients:,.0f} sample-gradients/s")
    print(f"ratio to the yardstick: {sample_gradients / bare:.2f}")
    print(f"full loop: {args.rounds * steps_per_round / seconds:,.0f} env steps/s, {seconds / args.rounds:.2f} s per round")
    env_seconds = totals["rollouts"]
    sample_seconds = totals["sample"] - (totals["refresh"] - rescore_seconds)
    update_seconds = learner_seconds - totals["sample"]
    print("where a round's time goes (ms per round):")
    for name, value in (
        ("env (rollouts, policy inference, callback)", env_seconds),
        ("sampling and relabelling from the cache", sample_seconds),
        ("decision cache: new episodes scored", totals["refresh"] - rescore_seconds),
        ("update (forward, backward, Adam)", update_seconds),
    ):
        print(f"  {name:45s} {value / args.rounds * 1e3:8.0f}")
    print(
        f"one reward fit ({len(callback.memory)} states, {fit_metrics.n_epochs} epochs): {fit_metrics.seconds:.1f} s; then "
        f"rescoring the buffer ({n_pairs:,} state-goal pairs): {rescore_seconds:.1f} s "
        f"({pairs_per_second / 1e6:.1f} M pairs/s)"
    )
    for episodes in (7_200, 20_000):
        transitions = min(episodes * 50, buffer.buffer_size)
        pairs = transitions * 51 / 50 * len(buffer.decisions.column_goals)
        print(f"  rescoring after a fit with {transitions:,} stored transitions: about {pairs / pairs_per_second:.0f} s")


if __name__ == "__main__":
    main()
