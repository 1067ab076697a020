"""Throughput of the full IMAGINE loop: env steps/s, gradient steps/s, and where a round's time goes.

Trains ``ImagineDDPG`` + ``LearnedRewardCallback`` on Playground-v1 for a few rounds (after a warm-up
that fills the buffer and fits the reward once) and reports the rates with the reward fits left out
and counted separately, then times one relabelled batch (``buffer.sample``) and one gradient step.

Usage: python benchmarks/loop_throughput.py [--n-envs 6] [--batch-size 256] [--threads 2] [--rounds 10]
"""

from __future__ import annotations

import argparse
import platform
import time

import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import playground_env  # noqa: F401 (registers the env)
from sb3_imagine import ImagineDDPG, LearnedRewardCallback


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-envs", type=int, default=6)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--gradient-steps", type=int, default=50)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--vec-env", choices=["dummy", "subproc"], default="dummy")
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    vec_env_cls = SubprocVecEnv if args.vec_env == "subproc" else DummyVecEnv
    env = make_vec_env("playground_env:Playground-v1", n_envs=args.n_envs, seed=0, vec_env_cls=vec_env_cls)
    model = ImagineDDPG(
        "ImaginePolicy", env, batch_size=args.batch_size, gradient_steps=args.gradient_steps, seed=0, device=args.device
    )
    steps_per_round = 100 * args.n_envs  # 2 episodes of 50 steps per env
    warm_up_episodes = 2 * args.n_envs * max(1, -(-120 // (2 * args.n_envs)))
    # R is fitted once, at the end of the warm-up; the next fit would come 10**9 episodes later,
    # so the measured rounds hold none.
    callback = LearnedRewardCallback(
        imagination="cgh", imagination_onset=0, first_reward_update=warm_up_episodes, reward_update_freq=10**9
    )
    model.learn(warm_up_episodes * 50, callback=callback)  # fills the buffer, fits R once, imagines
    reward_seconds = callback.last_reward_metrics.seconds if callback.last_reward_metrics else 0.0
    updates_before, start = model._n_updates, time.perf_counter()
    model.learn(args.rounds * steps_per_round, callback=callback, reset_num_timesteps=False)
    seconds = time.perf_counter() - start
    n_updates = model._n_updates - updates_before
    buffer = model.replay_buffer
    start = time.perf_counter()
    for _ in range(20):
        buffer.sample(args.batch_size)
    sample_ms = (time.perf_counter() - start) / 20 * 1e3
    start = time.perf_counter()
    model.train(gradient_steps=20, batch_size=args.batch_size)
    step_ms = (time.perf_counter() - start) / 20 * 1e3

    print(
        f"machine: {platform.machine()}, {th.get_num_threads()} torch threads, device {model.device}, {args.vec_env} vec env"
    )
    print(
        f"n_envs {args.n_envs}, batch {args.batch_size}, {args.gradient_steps} gradient steps per round of 2 episodes per env"
    )
    print(
        f"full loop: {args.rounds * steps_per_round / seconds:,.0f} env steps/s, {n_updates / seconds:.1f} gradient steps/s, "
        f"{seconds / args.rounds:.2f} s per round ({2 * args.n_envs} episodes)"
    )
    print(f"one relabelled batch (buffer.sample, R on {buffer.last_stats.n_candidates} candidates): {sample_ms:.1f} ms")
    print(f"one gradient step, sampling included: {step_ms:.1f} ms")
    print(f"one reward fit on the warm-up memory ({len(callback.memory)} states): {reward_seconds:.1f} s")


if __name__ == "__main__":
    main()
