"""Does the critic's action gradient keep a good actor? Fit the critic alone on a checkpoint's replay, then let the
actor follow it, and watch the success rate.

    python scripts/probe_critic.py runs/continue/checkpoints/model_600_episodes
    python scripts/probe_critic.py CHECKPOINT --critic-rounds 100 --target-every-step --actor-steps 400 --batch-size 1536

Loads a checkpoint folder of ``examples/train_imagine.py`` (its model and replay memory), trains the critic alone for
``--critic-rounds`` rounds of 50 gradient steps on that fixed replay (with ``--target-every-step`` the critic's target
follows every step, as in ``ImagineDDPG``'s critic warm-up; otherwise once a round, the paper's), then critic and actor
together for ``--actor-steps`` steps, with no new episodes. It prints, on a batch of the replay, the critic's mean
Q(s, a) for the actor's actions a = pi(s), pi(s) / 2, 0, the stored actions and uniform random ones, and the cosine
between dQ/da and the actor's move (positive: the critic asks for larger moves); and every 100 actor steps the greedy
success rate on a fixed sample of train and test goals (the env's oracle on the final state). Offline on purpose:
with the data fixed, whatever the actor loses comes from the critic's action gradients, not from what it collects.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
import tyro
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure

import playground_env
from sb3_imagine import ImagineDDPG
from sb3_imagine.checkpoint import load_checkpoint_model
from sb3_imagine.evaluation import mean_success, success_rates

STEPS_PER_ROUND = 50


@dataclass
class Args:
    checkpoint: tyro.conf.Positional[Path]
    """a checkpoint folder of a training run (``<run>/checkpoints/model_<N>_episodes``)"""
    critic_rounds: int = 100
    """rounds of 50 critic-only gradient steps on the fixed replay"""
    target_every_step: bool = False
    """during the critic-only rounds the critic's target follows every step (the critic warm-up's rule)"""
    actor_steps: int = 400
    """gradient steps of critic and actor together after the critic-only rounds (a multiple of 100)"""
    batch_size: int = 512
    """transitions per gradient step of the actor phase (the critic-only rounds use 512)"""
    actor_learning_rate: float | None = None
    """the actor's learning rate in the actor phase (None: the model's)"""
    n_train_goals: int = 40
    """train goals of the success-rate sample (drawn once with seed 0)"""
    n_test_goals: int = 20
    """test goals of the success-rate sample"""
    episodes: int = 2
    """episodes a goal of the success-rate sample"""
    torch_threads: int = 1
    """torch threads"""


def probe(model: ImagineDDPG, batch_size: int = 4096) -> str:
    """The critic's preferences over actions on a batch of the replay, as one line."""
    assert model.replay_buffer is not None
    data = model.replay_buffer.sample(batch_size)
    observations, critic = data.observations, model.critic
    with th.no_grad():
        actions = model.actor(observations)
        values = {
            "pi": critic.q1_forward(observations, actions),
            "pi/2": critic.q1_forward(observations, actions / 2),
            "0": critic.q1_forward(observations, th.zeros_like(actions)),
            "stored": critic.q1_forward(observations, data.actions),
            "random": critic.q1_forward(observations, th.rand_like(actions) * 2 - 1),
        }
    actions = actions.detach().requires_grad_(True)
    (gradient,) = th.autograd.grad(critic.q1_forward(observations, actions).sum(), actions)
    # the move is the first two action dimensions; the third is the gripper
    cosine = th.nn.functional.cosine_similarity(gradient[:, :2], actions.detach()[:, :2], dim=1).mean().item()
    q = "  ".join(f"Q({name}) {value.mean().item():7.2f}" for name, value in values.items())
    return f"{q}  cos(dQ/da, move) {cosine:+.2f}  mean move^2 {actions.detach()[:, :2].pow(2).mean().item():.3f}"


def fit_critic(model: ImagineDDPG, rounds: int, target_every_step: bool, report_every: int = 0) -> None:
    """Train ``model``'s critic alone for ``rounds`` rounds of 50 steps, the actor left as it is (with the paper's rule
    its target still follows it once a round); then the model's next updates train both (no warm-up left)."""
    actor_learning_rate = model.actor_learning_rate
    if target_every_step:
        model.critic_warmup_steps = model._n_updates + rounds * STEPS_PER_ROUND
    else:
        # The actor stays put (a zero step), the targets follow once a round: the paper's rule.
        model.critic_warmup_steps, model.actor_learning_rate = 0, 0.0
    for round_index in range(rounds):
        model.train(gradient_steps=STEPS_PER_ROUND, batch_size=512)
        if report_every and (round_index + 1) % report_every == 0:
            print(f"critic round {round_index + 1}: {probe(model)}", flush=True)
    model.actor_learning_rate, model.critic_warmup_steps = actor_learning_rate, 0


def main(args: Args) -> None:
    if args.actor_steps % 100:
        raise SystemExit(f"--actor-steps {args.actor_steps}: give a multiple of 100")
    th.set_num_threads(args.torch_threads)
    model = load_checkpoint_model(args.checkpoint, make_vec_env("Playground-v1", n_envs=6), "cpu")
    assert isinstance(model, ImagineDDPG)
    model.set_logger(configure(None, []))
    rng = np.random.default_rng(0)
    train_goals = list(rng.choice(playground_env.TRAIN_GOALS, args.n_train_goals, replace=False))
    test_goals = list(rng.choice(playground_env.TEST_GOALS, args.n_test_goals, replace=False))

    def success(goals: list[str]) -> float:
        return mean_success(success_rates(model, lambda: gym.make("Playground-v1"), goals, n_episodes=args.episodes, seed=5))

    def report(tag: str) -> None:
        print(f"{tag}: SR train {success(train_goals):.3f}, test {success(test_goals):.3f}", flush=True)

    print(f"start: {probe(model)}", flush=True)
    report("start")
    fit_critic(model, args.critic_rounds, args.target_every_step, report_every=max(1, args.critic_rounds // 5))
    if args.actor_learning_rate is not None:
        model.actor_learning_rate = args.actor_learning_rate
    for hundred in range(args.actor_steps // 100):
        model.train(gradient_steps=100, batch_size=args.batch_size)
        print(f"actor steps {100 * (hundred + 1)}: {probe(model)}", flush=True)
        report(f"actor steps {100 * (hundred + 1)}")


if __name__ == "__main__":
    main(tyro.cli(Args))
