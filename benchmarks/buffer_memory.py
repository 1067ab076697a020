"""Memory of the replay buffer per million transitions: ImagineReplayBuffer vs SB3's HerReplayBuffer.

Fills an ``ImagineReplayBuffer`` of 1M transitions with Playground-shaped episodes (6 envs, 50 steps;
random features, with the env's episode-constant features held at their first value) and the decision
cache of 315 candidate goals (191 known, 124 imagined, CGH's count) in use, and reports the resident
memory it added; then the bytes SB3's ``HerReplayBuffer`` allocates for the same capacity (its arrays,
which it would fill as training goes).

Usage: python benchmarks/buffer_memory.py [--transitions 1000000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

from playground_env import PlaygroundEnv
from sb3_imagine import ImagineReplayBuffer


def resident_bytes() -> int:
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * 4096


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--transitions", type=int, default=1_000_000, help="transitions stored (the buffer's capacity)")
    parser.add_argument("--n-envs", type=int, default=6, help="parallel envs writing episodes")
    args = parser.parse_args()
    env = PlaygroundEnv()
    vec_env = make_vec_env(PlaygroundEnv)  # the buffer reads episode_constant_features from it
    n_envs, steps = args.n_envs, 50
    rng = np.random.default_rng(0)
    before = resident_bytes()
    buffer = ImagineReplayBuffer(
        args.transitions, env.observation_space, env.action_space, env=vec_env, device="cpu", n_envs=n_envs
    )
    candidates = rng.integers(1, 51, size=(315, 4))
    buffer.set_goals(candidates[:191], candidates[191:])
    states = rng.normal(size=(steps + 1, n_envs, 240)).astype(np.float32)
    states[:, :, buffer.constant_features] = states[:1, :, buffer.constant_features]
    goals = np.tile(rng.integers(1, 51, size=(1, 4)), (n_envs, 1))
    actions = rng.uniform(-1, 1, size=(n_envs, 3)).astype(np.float32)
    start = time.perf_counter()
    for _ in range(args.transitions // (steps * n_envs)):
        for t in range(steps):
            obs = {"observation": states[t], "achieved_goal": states[t], "desired_goal": goals}
            nxt = {"observation": states[t + 1], "achieved_goal": states[t + 1], "desired_goal": goals}
            done = np.full(n_envs, t == steps - 1)
            infos = [{"descriptions": ["go left"]} if t == steps - 1 else {} for _ in range(n_envs)]
            buffer.add(obs, nxt, actions, np.zeros(n_envs), done, infos)
    fill_seconds = time.perf_counter() - start
    # The decision bits are written when the first batch is sampled after a fit; write them here (R on
    # 16M state-goal pairs would take minutes) so that their pages count as resident.
    buffer.decisions.bits.fill_(1)
    added = resident_bytes() - before
    print(
        f"ImagineReplayBuffer, {buffer.size():,} transitions stored: {added / 1e9:.3f} GB resident "
        f"({added / buffer.size():.0f} bytes per transition), filled in {fill_seconds:.1f} s "
        f"({buffer.size() / fill_seconds:,.0f} transitions/s through add()); storage and decision bits of "
        f"{len(candidates)} goals allocated: {buffer.nbytes / 1e9:.3f} GB"
    )
    her = HerReplayBuffer(args.transitions, env.observation_space, env.action_space, env=vec_env, device="cpu", n_envs=n_envs)
    her_bytes = sum(a.nbytes for a in (*her.observations.values(), *her.next_observations.values(), her.actions))
    print(
        f"SB3 HerReplayBuffer, same capacity: {her_bytes / 1e9:.3f} GB of arrays "
        f"({her_bytes / args.transitions:.0f} bytes per transition)"
    )


if __name__ == "__main__":
    main()
