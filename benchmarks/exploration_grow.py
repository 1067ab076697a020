"""How often exploring episodes grow something, under each rule for the gripper of the random actions.

No training: a trained agent explores as it does in training (Gaussian noise 0.2, 30% uniform random actions)
on grow train goals, and the oracle counts, per 1,000 episodes, those that ended with their target grown and
those that grew anything. The rules differ only in whether a random action redraws the gripper
(``ImagineDDPG``'s ``random_gripper_prob``: 1.0 is the reference's, 0.0 keeps the policy's gripper).

    python benchmarks/exploration_grow.py                                   # the shipped agent, 1,000 episodes
    python benchmarks/exploration_grow.py --model runs/x/model.zip --episodes 600 --rules 1.0 0.0 0.1
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

import playground_env
from playground_env import PlaygroundEnv
from sb3_imagine import ImagineDDPG

N_ENVS = 10


def explore(model: ImagineDDPG, goals: list[str], gripper_prob: float | None, seed: int) -> dict[str, float]:
    """Play one exploring episode per goal (``gripper_prob`` None: greedy), in lockstep; the share of targets grown
    and of episodes that grew anything."""
    envs = [PlaygroundEnv() for _ in range(N_ENVS)]
    model.exploration_rng = np.random.default_rng(seed)
    model.random_gripper_prob = 1.0 if gripper_prob is None else gripper_prob
    reached, grew = 0, 0
    for start in range(0, len(goals), N_ENVS):
        batch = goals[start : start + N_ENVS]
        pairs = enumerate(zip(envs, batch, strict=False))
        observations = [env.reset(seed=seed + start + i, options={"goal": goal})[0] for i, (env, goal) in pairs]
        infos: list[dict] = [{} for _ in batch]
        for _ in range(50):
            model._last_obs = {key: np.stack([obs[key] for obs in observations]) for key in observations[0]}
            if gripper_prob is None:
                actions, _ = model.predict(model._last_obs, deterministic=True)
            else:
                model._noise_free_round = False
                actions = model._sample_action(0, n_envs=len(batch))[0]
            steps = [env.step(action) for env, action in zip(envs, actions, strict=False)]
            observations = [step[0] for step in steps]
            infos = [step[4] for step in steps]
        reached += sum(bool(info["is_success"]) for info in infos)
        grew += sum(any(s.startswith("grow") for s in info["oracle_descriptions"]) for info in infos)
    return {"target grown": reached / len(goals), "anything grown": grew / len(goals)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="pretrained/imagine.zip", help="the trained agent (a model.zip)")
    parser.add_argument("--episodes", type=int, default=1000, help="exploring episodes per rule, on grow train goals")
    parser.add_argument("--rules", type=float, nargs="+", default=[1.0, 0.0, 0.1], help="random_gripper_prob values")
    parser.add_argument("--seed", type=int, default=0, help="seed of the goals, the scenes and the exploration")
    parser.add_argument("--torch-threads", type=int, default=1, help="torch threads")
    args = parser.parse_args()
    th.set_num_threads(args.torch_threads)
    env = DummyVecEnv([PlaygroundEnv for _ in range(N_ENVS)])
    model = ImagineDDPG.load(args.model, env=env, device="cpu")
    grow_goals = [goal for goal in playground_env.TRAIN_GOALS if goal.startswith("grow")]
    goals = list(np.random.default_rng(args.seed).choice(grow_goals, size=args.episodes))
    print(f"{args.model}: {args.episodes} episodes on grow train goals, counts per 1,000 episodes")
    print(f"{'rule':34s} {'target grown':>13s} {'anything grown':>15s} {'seconds':>8s}")
    for rule in [None, *args.rules]:
        started = time.perf_counter()
        shares = explore(model, goals, rule, args.seed)
        name = "greedy (no exploration)" if rule is None else f"random_gripper_prob={rule:g}"
        print(
            f"{name:34s} {1000 * shares['target grown']:13.0f} {1000 * shares['anything grown']:15.0f} "
            f"{time.perf_counter() - started:8.0f}"
        )


if __name__ == "__main__":
    main()
