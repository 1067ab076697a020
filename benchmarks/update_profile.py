"""Where the learner's update goes (torch profiler), and eager against torch.compile beside the bare fp32 yardstick.

    python benchmarks/update_profile.py                       # batch 512 (the onset grid's), one thread
    python benchmarks/update_profile.py --batch-size 1536 --no-compile

Builds ``ImagineDDPG`` with its defaults on Playground-v1, fills the buffer with 240 episodes and fits R once (as
``loop_throughput.py`` does), then prints the profiler's table of ``model.train`` by self CPU time and, unless
``--no-compile``, times ``model.train(100)`` with the eager networks and with the four networks (actor, critic and
their targets) compiled by ``torch.compile``, each repeat beside the yardstick, in sample-gradients per second.
"""

from __future__ import annotations

import argparse
import time

import torch as th
from loop_throughput import yardstick
from stable_baselines3.common.env_util import make_vec_env
from torch.profiler import ProfilerActivity, profile

import playground_env  # noqa: F401 (registers the env)
from sb3_imagine import ImagineDDPG, LearnedRewardCallback


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch-size", type=int, default=512, help="transitions per gradient step")
    parser.add_argument("--torch-threads", type=int, default=1, help="torch threads")
    parser.add_argument("--n-repeats", type=int, default=3, help="timed repeats of eager and compiled")
    parser.add_argument("--no-compile", action="store_true", help="profile only")
    args = parser.parse_args()
    th.set_num_threads(args.torch_threads)
    print(f"torch {th.__version__}, CPU capability {th.backends.cpu.get_cpu_capability()}, {args.torch_threads} thread(s)")
    env = make_vec_env("playground_env:Playground-v1", n_envs=6, seed=0)
    model = ImagineDDPG("ImaginePolicy", env, seed=0, batch_size=args.batch_size)
    callback = LearnedRewardCallback(imagination="cgh", imagination_onset=0, first_reward_update=240, reward_update_freq=10**9)
    model.learn(240 * 50, callback=callback)  # fills the buffer, fits R once, imagines
    model.train(gradient_steps=20, batch_size=args.batch_size)  # warms torch up and scores the buffer

    with profile(activities=[ProfilerActivity.CPU]) as profiler:
        model.train(gradient_steps=30, batch_size=args.batch_size)
    print(profiler.key_averages().table(sort_by="self_cpu_time_total", row_limit=20))
    if args.no_compile:
        return

    def rate(n_steps: int = 100) -> float:
        start = time.perf_counter()
        model.train(gradient_steps=n_steps, batch_size=args.batch_size)
        return args.batch_size * n_steps / (time.perf_counter() - start)

    eager = (model.actor.net, model.actor_target.net, model.critic.q_networks[0], model.critic_target.q_networks[0])
    compiled = tuple(th.compile(network, dynamic=False) for network in eager)

    def use(networks: tuple) -> None:
        model.actor.net, model.actor_target.net = networks[0], networks[1]
        model.critic.q_networks[0], model.critic_target.q_networks[0] = networks[2], networks[3]

    use(compiled)
    start = time.perf_counter()
    model.train(gradient_steps=20, batch_size=args.batch_size)
    print(f"compilation and 20 steps: {time.perf_counter() - start:.0f} s")
    for repeat in range(args.n_repeats):
        bare = yardstick()
        use(eager)
        eager_rate = rate()
        use(compiled)
        compiled_rate = rate()
        print(
            f"repeat {repeat}: yardstick {bare:,.0f}, eager {eager_rate:,.0f} ({eager_rate / bare:.2f}), "
            f"compiled {compiled_rate:,.0f} ({compiled_rate / bare:.2f}) sample-gradients/s"
        )


if __name__ == "__main__":
    main()
