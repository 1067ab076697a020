"""Train IMAGINE on the Playground, then report what it learned.

    python examples/train_imagine.py                                  # the reference settings, 100,200 episodes
    python examples/train_imagine.py --total-episodes 1200 --n-envs 2 # a small run
    python examples/train_imagine.py --imagination none               # the no-imagination baseline
    python examples/train_imagine.py --reward-source oracle --goal-family go  # sanity check on the 9 go goals
    python examples/train_imagine.py --output-dir runs/imagine --resume  # go on from the run's latest checkpoint
    python examples/train_imagine.py --init-model pretrained/imagine_2020_release.zip --critic-warmup-steps 2500

Writes to ``--output-dir`` (``sb3_imagine.run_folder``): ``args.json``, ``progress.csv`` (SB3's logger: imagine/*,
train/*, eval/*; also to tensorboard with ``--tensorboard-log DIR``), ``monitor/`` (SB3's ``Monitor`` files, one per
env), ``eval.csv`` (periodic evaluations), ``checkpoints/`` (every ``--checkpoint-freq`` episodes, at the end and on
SIGTERM or Ctrl-C), ``model.zip`` and ``final.json`` (success rate per goal, judged by the oracle, and the run's
figures); ``run.lock`` while it runs. ``--resume`` continues a stopped or finished run where its latest checkpoint
left it: on one torch thread it ends bit-identical to a run never stopped (README, "Stopping and resuming").
Its flags are ``sb3_imagine.run_settings.Args``, each default read from the class that takes it.
"""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Collection
from pathlib import Path
from typing import NamedTuple

import gymnasium as gym
import torch as th
import tyro
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

import playground_env
from playground_env import grow_plant_scenes
from playground_env.objects import EPISODE_LENGTH
from sb3_imagine import (
    EpisodeCheckpointCallback,
    FeedbackScheduleCallback,
    GoalEvalCallback,
    ImagineDDPG,
    InteractionCountCallback,
    LearnedRewardCallback,
    removed,
)
from sb3_imagine.checkpoint import save_atomically
from sb3_imagine.evaluation import evaluate_agent, goal_sets
from sb3_imagine.goal_choice import GoalChooser, SteppingStoneChooser
from sb3_imagine.goals import GoalRepertoire
from sb3_imagine.policies import ImaginePolicy
from sb3_imagine.run_folder import (
    fields_on_command_line,
    flat_settings,
    forget_after,
    ignore_stop_signals,
    load_resumable,
    make_logger,
    prepare,
    resumed_args,
    running_in,
    write_json,
)
from sb3_imagine.run_report import print_summary, run_summary
from sb3_imagine.run_settings import DEFAULT_TOTAL_EPISODES, RESUME_OVERRIDES, Args, as_flags_now


def main(args: Args, given: Collection[str] | None = None) -> dict:
    """Train, evaluate and report; ``given`` names the flags the command line set (None: those unlike the defaults)."""
    folder = args.run_folder.output_dir
    if args.run_folder.tensorboard_log is not None and importlib.util.find_spec("tensorboard") is None:
        raise SystemExit('--tensorboard-log needs tensorboard: pip install tensorboard (or "sb3-imagine[examples]")')
    if args.run_folder.resume and args.run_folder.overwrite:
        raise SystemExit("--resume continues the run in --output-dir and --overwrite deletes it: pass one of them")
    if args.run_folder.resume and not folder.is_dir():
        raise SystemExit(f"{folder} holds no run to resume (no args.json)")
    try:
        args.reward_fit.config()
    except ValueError as error:
        raise SystemExit(f"--reward-fit: {error}") from None
    # The folder is this process's until it ends: a second run, a resume or an overwrite meanwhile is refused.
    with running_in(folder):
        if args.run_folder.resume:
            args = resumed_args(args, given, RESUME_OVERRIDES, removed.SETTINGS, as_flags_now)
        else:
            prepare(folder, args.run_folder.overwrite)
        if args.total_episodes is None:
            args.total_episodes = DEFAULT_TOTAL_EPISODES
        return run(args)


def run(args: Args) -> dict:
    if args.torch_threads:
        th.set_num_threads(args.torch_threads)
    env = make_vec_env(
        "playground_env:Playground-v1",
        n_envs=args.n_envs,
        seed=args.seed,
        env_kwargs={
            "sp_presence": args.social_partner.sp_presence,
            "sp_mode": args.social_partner.sp_mode,
        },
        vec_env_cls=SubprocVecEnv if args.vec_env == "subproc" else DummyVecEnv,
        monitor_dir=str(args.run_folder.output_dir / "monitor"),
        # A resumed run appends to its monitor files (cut back to its checkpoint by forget_after).
        monitor_kwargs={"override_existing": not args.run_folder.resume},
        wrapper_class=ignore_stop_signals if args.vec_env == "subproc" else None,
    )
    try:
        return train(args, env)
    finally:
        env.close()


class Callbacks(NamedTuple):
    """What a run does around SB3's training loop; ``all`` in the order they run."""

    reward: LearnedRewardCallback
    interactions: InteractionCountCallback
    checkpoints: EpisodeCheckpointCallback
    all: list[BaseCallback]


def goals_evaluated(args: Args) -> dict[str, list[str]]:
    """The goal sets evaluated: train, test and the test families T1-T5, or with --goal-family (or --target-family)
    that family's train goals only."""
    family = args.imagination.goal_family if args.imagination.target_family == "all" else args.imagination.target_family
    if family == "all":
        return goal_sets(playground_env.TRAIN_GOALS, playground_env.TEST_GOALS, playground_env.TEST_FAMILIES)
    return {"train": [g for g in playground_env.TRAIN_GOALS if g.split()[0] == family]}


def allowed_goals(args: Args) -> list[str] | None:
    """The goals that may become known: with --goal-family that family's train goals, else any."""
    family = args.imagination.goal_family
    return None if family == "all" else [g for g in playground_env.TRAIN_GOALS if g.split()[0] == family]


def target_goals(args: Args) -> list[str] | None:
    """The goals episodes may target: with --target-family one family's train and test goals, else any."""
    family = args.imagination.target_family
    if family == "all":
        return None
    return [g for g in playground_env.TRAIN_GOALS + playground_env.TEST_GOALS if g.split()[0] == family]


def goal_chooser(args: Args) -> GoalChooser:
    """How each episode's goal is chosen: the paper's goal generator, or with --stepping-stones through a stone."""
    if args.departures.stepping_stones:
        return SteppingStoneChooser(target_goals(args), seed=args.seed)
    return GoalChooser(target_goals(args))


def make_callbacks(args: Args, evaluated: dict[str, list[str]]) -> Callbacks:
    """The IMAGINE loop, the partner's schedule, the evaluations (oracle only, the paper's Section 4), the checkpoints."""
    full = "T5" in evaluated
    reward = LearnedRewardCallback(
        imagination=args.imagination.imagination,
        imagination_onset=args.imagination.imagination_onset,
        reward_update_freq=args.reward_fit.reward_update_freq,
        first_reward_update=args.reward_fit.first_reward_update,
        reward_fit=args.reward_fit.config(),
        goal_chooser=goal_chooser(args),
        allowed_goals=allowed_goals(args),
        verbose=1,
    )
    feedback = args.social_partner.feedback_episodes
    schedule = [] if feedback is None else [FeedbackScheduleCallback(feedback)]
    interactions = InteractionCountCallback(
        playground_env.TRAIN_GOALS, playground_env.TEST_GOALS, playground_env.EXTRA_DESCRIPTIONS, window=600
    )
    assert args.total_episodes is not None
    periodic = GoalEvalCallback(
        lambda: gym.make("Playground-v1"),
        evaluated,
        eval_freq=args.evaluation.eval_freq or args.total_episodes + 1,
        n_episodes=args.evaluation.eval_episodes,
        csv_path=args.run_folder.output_dir / "eval.csv",
        interaction_counter=interactions.counter,
        # Behavioural adaptation on the grow-plant test goals (T5), with both supplies in the scene.
        adaptation_scenes=grow_plant_scenes(evaluated["T5"], args.evaluation.eval_episodes) if full else None,
        reward_sets=["train", "test", "test_no_flower"] if full else ["train"],
        score_imagination=full,
        verbose=1,
    )
    callbacks = [reward, *schedule, interactions, periodic]
    folder = args.run_folder.output_dir / "checkpoints"
    checkpoints = EpisodeCheckpointCallback(
        args.run_folder.checkpoint_freq or None, folder, callbacks=list(callbacks), settings=flat_settings(args), verbose=1
    )
    return Callbacks(reward, interactions, checkpoints, [*callbacks, checkpoints])


def new_model(args: Args, env: VecEnv) -> ImagineDDPG:
    model = ImagineDDPG(
        "ImaginePolicy",
        env,
        batch_size=args.batch_size,
        mixed_precision=args.mixed_precision,
        gradient_steps=args.gradient_steps,
        tau=args.departures.tau,
        critic_warmup_steps=args.departures.critic_warmup_steps,
        action_l2=args.departures.action_l2,
        actor_learning_rate=args.departures.actor_learning_rate,
        replay_buffer_kwargs={
            "reward_source": args.reward_fit.reward_source,
            "seed": args.seed,
        },
        policy_kwargs={
            "architecture": args.architecture,
            "critic_layer_norm": args.departures.critic_layer_norm,
        },
        seed=args.seed,
        device=args.device,
    )
    model.set_logger(make_logger(args.run_folder.output_dir, args.run_folder.tensorboard_log))
    if args.init_model is not None:
        start_from(model, args.init_model)
    return model


def start_from(model: ImagineDDPG, path: Path) -> None:
    """Give ``model`` the weights (actor, critic, their targets, R) and the goals of the model saved at ``path``; the
    episode count starts again from 0, so that the run's schedules (reward fits, imagination onset) do too."""
    try:
        saved = ImagineDDPG.load(path, device=model.device, buffer_size=1)
    except (FileNotFoundError, IsADirectoryError) as error:
        raise SystemExit(f"--init-model: {error}") from None
    try:
        model.policy.load_state_dict(saved.policy.state_dict())
    except RuntimeError as error:
        raise SystemExit(f"--init-model {path} was built with other network settings than this run's: {error}") from None
    repertoire = GoalRepertoire.of(saved)
    repertoire.n_episodes = 0
    setattr(model, GoalRepertoire.ATTRIBUTE, repertoire.to_dict())


def resumed_model(args: Args, env: VecEnv, callbacks: Callbacks) -> tuple[ImagineDDPG, Path]:
    """The model of the run's newest checkpoint that loads, with what the run wrote after it forgotten."""
    folder, checkpoints, total_episodes = args.run_folder.output_dir, callbacks.checkpoints, args.total_episodes
    assert total_episodes is not None
    model, checkpoint = load_resumable(checkpoints, env, callbacks.all, args.device, not args.run_folder.strict_resume)
    # A run stops at the first round of updates that reaches its budget.
    steps_per_round = model.train_freq.frequency * args.n_envs
    if model.num_timesteps > -(-total_episodes * EPISODE_LENGTH // steps_per_round) * steps_per_round:
        raise SystemExit(f"{checkpoint} is at {checkpoints.n_episodes} episodes, past --total-episodes {total_episodes}")
    forget_after(folder, checkpoints, env)
    model.set_logger(make_logger(folder, args.run_folder.tensorboard_log, continue_from=model.num_timesteps))
    print(f"resuming from {checkpoint} ({checkpoints.n_episodes} episodes, {model.num_timesteps} steps)")
    assert isinstance(model, ImagineDDPG)
    return model, checkpoint


def train(args: Args, env: VecEnv) -> dict:
    assert args.total_episodes is not None
    folder, evaluated = args.run_folder.output_dir, goals_evaluated(args)
    callbacks = make_callbacks(args, evaluated)
    model, checkpoint = resumed_model(args, env, callbacks) if args.run_folder.resume else (new_model(args, env), None)
    write_json(folder / "args.json", flat_settings(args))

    model.learn(
        max(0, args.total_episodes * EPISODE_LENGTH - model.num_timesteps),
        callback=CallbackList(callbacks.all),
        progress_bar=args.progress_bar,
        log_interval=120,
        reset_num_timesteps=checkpoint is None,
    )
    reward, checkpoints = callbacks.reward, callbacks.checkpoints
    if checkpoints.stopped:
        print(
            f"\nstopped by {checkpoints.stop_signal} after {reward.n_episodes} episodes; checkpoint "
            f"{checkpoints.last_checkpoint}; continue with: --output-dir {folder} --resume"
        )
        return {"stopped": True, "episodes": reward.n_episodes, "checkpoint": str(checkpoints.last_checkpoint)}
    save_atomically(model, folder / "model")

    # The final evaluation, on another seed than training's.
    full, n_episodes = "T5" in evaluated, args.evaluation.final_eval_episodes
    final = evaluate_agent(
        model,
        lambda: gym.make("Playground-v1"),
        evaluated,
        n_episodes=n_episodes,
        seed=1,
        adaptation_scenes=grow_plant_scenes(evaluated["T5"], n_episodes, seed=1) if full else None,
        reward_sets=["train", "test", "test_no_flower"] if full else ["train"],
        vocabulary=playground_env.VOCABULARY,
        imagined_goals=reward.imagined_goals if full else None,
    )
    summary = run_summary(model, final, reward, callbacks.interactions, checkpoints, resumed_from=checkpoint)
    if isinstance(model.policy, ImaginePolicy) and model.policy.subgoals is not None:
        # The paper's measure as well: the flat policy, acting on every goal itself, on the same scenes.
        model.policy.use_subgoals = False
        flat = evaluate_agent(model, lambda: gym.make("Playground-v1"), evaluated, n_episodes=n_episodes, seed=1)
        model.policy.use_subgoals = True
        summary["flat"] = {"sr": flat.sr, "sr_per_goal": flat.success_rates}
    write_json(folder / "final.json", summary)
    print_summary(summary)
    return summary


if __name__ == "__main__":
    main(tyro.cli(Args), given=fields_on_command_line(sys.argv[1:], list(flat_settings(Args()))))
