"""The default update's sample-gradients/s beside the bare fp32 yardstick, for this checkout or another one.

Builds ``ImagineDDPG`` with its defaults on Playground-v1, fills the buffer with 240 episodes and fits R
once (at most 5 epochs), then times ``model.train(50)`` (sampling and relabelling included) three times,
each beside the yardstick of ``loop_throughput.py`` in the same process. It uses nothing newer than the
package's first release, so it also measures an older checkout of the package:

    python benchmarks/update_throughput.py                              # this checkout
    python benchmarks/update_throughput.py --package-root /tmp/old      # e.g. a git worktree of 88638b6

The "before" column of docs/benchmarks.md ("The learner's speed") and its busy-neighbour figures come from this
script.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch as th
from torch import nn


def yardstick(n_updates: int = 100) -> float:
    """Sample-gradients/s of a bare fp32 update of the paper's critic shapes (batch 256, 3 passes per update)."""
    encoder = nn.Sequential(nn.Linear(87, 256), nn.ReLU(), nn.Linear(256, 261), nn.ReLU())
    head = nn.Sequential(nn.Linear(261, 256), nn.ReLU(), nn.Linear(256, 1))
    optimizer = th.optim.Adam([*encoder.parameters(), *head.parameters()], lr=1e-3)
    objects, targets = th.randn(256, 3, 87), th.randn(256, 1)

    def update() -> None:
        loss = (head(encoder(objects).sum(dim=1)) - targets).pow(2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    for _ in range(50):
        update()
    start = time.perf_counter()
    for _ in range(n_updates):
        update()
    return 256 * n_updates / (3 * (time.perf_counter() - start))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--package-root", type=Path, default=None, help="a checkout whose sb3_imagine to measure")
    parser.add_argument("--torch-threads", type=int, default=2, help="torch threads")
    parser.add_argument("--n-repeats", type=int, default=3, help="timings of 50 gradient steps")
    args = parser.parse_args()
    if args.package_root is not None:
        sys.path.insert(0, str(args.package_root.resolve()))
    th.set_num_threads(args.torch_threads)
    from stable_baselines3.common.env_util import make_vec_env

    import playground_env  # noqa: F401 (registers the env)
    import sb3_imagine
    from sb3_imagine import ImagineDDPG, LearnedRewardCallback
    from sb3_imagine.reward.trainer import RewardFitConfig

    print(f"package: {Path(sb3_imagine.__file__).parent}, {th.get_num_threads()} torch threads")
    env = make_vec_env("playground_env:Playground-v1", n_envs=6, seed=0)
    model = ImagineDDPG("ImaginePolicy", env, seed=0)
    callback = LearnedRewardCallback(
        imagination="cgh",
        imagination_onset=0,
        first_reward_update=240,
        reward_update_freq=10**9,
        reward_fit=RewardFitConfig(max_epochs=5),
    )
    model.learn(240 * 50, callback=callback)
    model.train(gradient_steps=30, batch_size=model.batch_size)  # warm-up
    for _ in range(args.n_repeats):
        bare = yardstick()
        start = time.perf_counter()
        model.train(gradient_steps=50, batch_size=model.batch_size)
        rate = model.batch_size * 50 / (time.perf_counter() - start)
        print(
            f"batch {model.batch_size}: default update {rate:,.0f} sample-gradients/s, yardstick {bare:,.0f}, "
            f"ratio {rate / bare:.2f}"
        )


if __name__ == "__main__":
    main()
