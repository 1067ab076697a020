"""Train IMAGINE on the Playground, then report what it learned.

    python examples/train_imagine.py                                  # the reference settings, 100,200 episodes
    python examples/train_imagine.py --total-episodes 1200 --n-envs 2 # a small run
    python examples/train_imagine.py --imagination none               # the no-imagination baseline
    python examples/train_imagine.py --reward-source oracle --goal-family go  # sanity check on the 9 go goals
    python examples/train_imagine.py --output-dir runs/imagine --resume  # go on from the run's latest checkpoint

Writes to ``--output-dir``: ``args.json``, ``progress.csv`` (SB3 logger: imagine/*, train/*, eval/*,
with the interesting-interaction counts eval/ic_* every 600 episodes; the same values go to tensorboard with
``--tensorboard-log DIR``), ``monitor/`` (SB3's ``Monitor`` files, one per env: return, length and time of every
episode; ``stable_baselines3.common.monitor.load_results`` reads them), ``eval.csv`` (periodic
evaluations: success rates, R vs the oracle, behavioural adaptation, imagined-set coverage and
precision, IC), ``checkpoints/`` (every ``--checkpoint-freq`` episodes, at the end and on SIGTERM or Ctrl-C;
the newest named in ``checkpoints/latest``), ``model.zip`` and ``final.json`` (success rate per goal, judged
by the oracle, and the run's figures: the same measures on the final evaluation, IC over the last 600
training episodes); ``run.lock`` while it runs (``sb3_imagine.run_folder``). ``--resume`` continues a stopped
or finished run exactly where its latest checkpoint left it: on one torch thread it ends bit-identical to a run
never stopped (README, "Stopping and resuming").
"""

from __future__ import annotations

import errno
import importlib.util
import json
import math
import signal
import sys
from collections.abc import Collection
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Literal

import gymnasium as gym
import torch as th
import tyro
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

import playground_env
from playground_env import grow_plant_scenes
from sb3_imagine import ImagineDDPG, LearnedRewardCallback
from sb3_imagine.behaviour import InteractionCountCallback
from sb3_imagine.callbacks import REWARD_TRAINER_DEFAULTS, FeedbackScheduleCallback
from sb3_imagine.checkpoint import EpisodeCheckpointCallback, save_atomically
from sb3_imagine.evaluation import GoalEvalCallback, evaluate_agent, goal_sets
from sb3_imagine.run_folder import (
    RunFolderError,
    RunLock,
    fields_on_command_line,
    forget_after,
    load_resumable,
    make_logger,
    prepare,
    resumed_settings,
    saved_settings,
    write_json,
)


@dataclass
class Args:
    total_episodes: int | None = None
    """training episodes, all envs together (default 100,200, the paper's 167 epochs of 600; with --resume, the run's)"""
    n_envs: int = 6
    """parallel envs (the reference ran 6 MPI workers)"""
    vec_env: Literal["dummy", "subproc"] = "dummy"
    """run the envs in this process or in subprocesses"""
    seed: int = 0
    """seed of the envs, the networks, the exploration and the replay sampling"""
    imagination: Literal["cgh", "low_coverage", "low_precision", "oracle", "random", "none"] = "cgh"
    """goal imagination: CGH (the paper); its low-coverage or low-precision variants; oracle (only the test goals
    among CGH's); random sentences; or none (the baseline)"""
    imagination_onset: int = 6_000
    """episodes (all envs together) before imagination starts (paper: 6,000 early, 48,000 half-way)"""
    architecture: Literal["modular", "flat"] = "modular"
    """modular attention (MA, the paper's) or the flat baseline (FA) for the actor and critic"""
    goal_encoder: Literal["reward", "own"] = "reward"
    """the actor and critic read the reward's language encoder (the paper), or train their own"""
    normalize_goals: bool = False
    """standardise R's goal embeddings before the actor and critic read them (docs/defaults.md, "Goal embeddings
    that stay put": it wins the go-goal check and lost full IMAGINE); off, the paper's raw embeddings; with
    --goal-encoder own there is nothing to standardise"""
    critic_layer_norm: bool = True
    """a layer norm after every hidden layer of the critic, before its ReLU (not in the paper; docs/defaults.md,
    "Other sample-efficiency levers"); --no-critic-layer-norm is the paper's critic"""
    reward_source: Literal["learned", "oracle"] = "learned"
    """hindsight rewards from the learned R, or from the env's oracle (a baseline)"""
    positive_choice: Literal["uniform", "rarest"] = "uniform"
    """which transitions get a positive hindsight goal, and which goal: uniformly (the reference), or the rarely
    achieved goals first (not in the paper; ImagineReplayBuffer's docstring)"""
    future_fraction: float = 0.0
    """share of each batch that may take a goal its episode achieves later (HER's "future"; 0: the reference)"""
    n_steps: int = 1
    """steps of the critic's return before bootstrapping (1: the reference's one-step targets)"""
    random_gripper_prob: float = 1.0
    """probability that an exploratory random action also redraws the gripper (1: the reference; 0 keeps hold)"""
    tau: float = 0.05
    """polyak coefficient of the target-network updates (the reference: 0.05 once per round)"""
    goal_selection: Literal["uniform", "learning_progress"] = "uniform"
    """targets drawn uniformly (the paper), or over the goal families by learning progress (not in the paper)"""
    goal_family: Literal["all", "go", "grasp", "grow"] = "all"
    """restrict the goals the agent can learn to one family (e.g. go, with the oracle, as a sanity check)"""
    batch_size: int = 1536
    """transitions per gradient step (the reference: 6 workers x 256)"""
    gradient_steps: int = 50
    """gradient steps per round of 2 episodes per env"""
    target_update_interval: int | None = None
    """gradient steps between two target-network updates (None: one per round, the reference)"""
    mixed_precision: Literal["auto", "bf16", "fp32"] = "auto"
    """bf16 autocast of the updates where the hardware runs it fast (auto), always, or never"""
    sp_presence: float = 1.0
    """probability that the social partner speaks in an episode"""
    held_supply_prob: float = 0.0
    """probability that a training episode with a grow goal starts with its supply in hand (a curriculum; 0: the
    paper's; evaluation episodes always start empty-handed)"""
    near_supply_prob: float = 0.0
    """probability that a training grow episode not started with its supply in hand starts with the agent beside it
    (a curriculum for fetching the supply; 0: the paper's)"""
    sp_mode: Literal["exhaustive", "one_pos_one_neg"] = "exhaustive"
    """the social partner describes everything true (exhaustive) or one true and one false sentence"""
    feedback_episodes: int | None = None
    """if set, the social partner speaks only during the first this-many episodes"""
    reward_update_freq: int = 1_200
    """episodes between two fits of the learned reward (and of the language encoder the policy reads)"""
    first_reward_update: int = 600
    """episodes before the first fit; above --total-episodes, R and the encoder keep their initial weights"""
    reward_learning_rate: float = 3e-3
    """learning rate of the reward fits (the reference: 1e-3)"""
    reward_weight_decay: float = 0.5
    """AdamW weight decay of the reward fits (the reference: 0, plain Adam)"""
    reward_lr_drops: int = 1
    """held-out plateaus met by a tenfold learning-rate drop in each reward fit (the reference: 0)"""
    reward_batches_per_epoch: int = REWARD_TRAINER_DEFAULTS["n_batches_per_epoch"]
    """batches between two held-out evaluations of a reward fit (the paper: 100; the 2020 release: 200)"""
    reward_patience: int = REWARD_TRAINER_DEFAULTS["patience"]
    """epochs without held-out improvement that end a reward fit or drop its learning rate (the paper: 10; release: 15)"""
    eval_freq: int = 6_000
    """episodes (all envs together, not env steps as SB3's *_freq) between periodic evaluations (0: none)"""
    eval_episodes: int = 5
    """episodes per goal in periodic evaluations"""
    final_eval_episodes: int = 30
    """episodes per goal in the final evaluation"""
    checkpoint_freq: int = 6_000
    """episodes (all envs together) between checkpoints (0: only at the end of training and on SIGTERM)"""
    output_dir: Path = Path("runs/imagine")
    """folder of the run's files; one that already holds a run is refused unless --overwrite or --resume"""
    overwrite: bool = False
    """replace the run already in --output-dir (its files are deleted first)"""
    tensorboard_log: Path | None = None
    """also log every imagine/*, train/* and eval/* value to tensorboard, in DIR/ImagineDDPG_<n> as SB3 does (needs
    tensorboard); the x axis is env steps, 50 per episode"""
    resume: bool = False
    """continue the run in --output-dir from its latest checkpoint, with its settings (args.json); --total-episodes
    may extend it"""
    strict_resume: bool = False
    """with --resume, refuse a latest checkpoint that does not load, rather than resume from the newest one that does"""
    progress_bar: bool = True
    """show SB3's progress bar (tqdm and rich)"""
    device: str = "auto"
    """torch device: auto (a GPU if there is one), cpu or cuda"""
    torch_threads: int = 1
    """torch threads (0: torch's default, one per core); one is the default because 2 threads gain only ~15% on
    2 cores and slow several-fold when another busy process shares them (docs/benchmarks.md, "Threads and a busy
    neighbour")"""


DEFAULT_TOTAL_EPISODES = 100_200
# What a resumed run may set anew (when the command line gives it); every other setting comes from args.json.
RESUME_OVERRIDES = ("total_episodes", "progress_bar", "device", "strict_resume")


def main(args: Args, given: Collection[str] | None = None) -> dict:
    """Train, evaluate and report; ``given`` names the fields the command line set (None: those unlike the defaults)."""
    if args.tensorboard_log is not None and importlib.util.find_spec("tensorboard") is None:
        raise SystemExit('--tensorboard-log needs tensorboard: pip install tensorboard (or "sb3-imagine[examples]")')
    if args.resume and args.overwrite:
        raise SystemExit("--resume continues the run in --output-dir and --overwrite deletes it: pass one of them")
    if args.resume and not args.output_dir.is_dir():
        raise SystemExit(f"{args.output_dir} holds no run to resume (no args.json)")
    try:
        # The folder is this process's until it ends: a second run, a resume or an overwrite meanwhile is refused.
        with RunLock(args.output_dir):
            return run(args, given)
    except RunFolderError as error:
        raise SystemExit(str(error)) from None
    except KeyboardInterrupt:
        raise SystemExit(f"interrupted: continue with --output-dir {args.output_dir} --resume") from None
    except OSError as error:
        if error.errno not in (errno.ENOSPC, errno.EDQUOT):
            raise
        raise SystemExit(f"{error}: free some space, then continue with --output-dir {args.output_dir} --resume") from None


def run(args: Args, given: Collection[str] | None) -> dict:
    if args.resume:
        args = resumed_args(args, given)
    else:
        prepare(args.output_dir, args.overwrite)
        if args.total_episodes is None:
            args.total_episodes = DEFAULT_TOTAL_EPISODES
    if args.torch_threads:
        th.set_num_threads(args.torch_threads)
    env_kwargs = {
        "sp_presence": args.sp_presence,
        "sp_mode": args.sp_mode,
        "held_supply_prob": args.held_supply_prob,
        "near_supply_prob": args.near_supply_prob,
    }
    vec_env_cls = SubprocVecEnv if args.vec_env == "subproc" else DummyVecEnv
    env = make_vec_env(
        "playground_env:Playground-v1",
        n_envs=args.n_envs,
        seed=args.seed,
        env_kwargs=env_kwargs,
        vec_env_cls=vec_env_cls,
        monitor_dir=str(args.output_dir / "monitor"),
        # A resumed run appends to its monitor files (cut back to its checkpoint by forget_after).
        monitor_kwargs={"override_existing": not args.resume},
        # SIGTERM and SIGINT are the trainer's to handle (it checkpoints, then closes the workers), also when sent to
        # the group (Ctrl-C in a terminal).
        wrapper_class=_ignore_stop_signals if args.vec_env == "subproc" else None,
    )
    try:
        return train(args, env)
    finally:
        env.close()


def train(args: Args, env: VecEnv) -> dict:
    total_episodes = args.total_episodes
    assert total_episodes is not None
    train_goals, test_goals = playground_env.TRAIN_GOALS, playground_env.TEST_GOALS
    allowed = None if args.goal_family == "all" else [g for g in train_goals if g.split()[0] == args.goal_family]
    reward_callback = LearnedRewardCallback(
        imagination=args.imagination,
        imagination_onset=args.imagination_onset,
        reward_update_freq=args.reward_update_freq,
        first_reward_update=args.first_reward_update,
        allowed_goals=allowed,
        goal_selection=args.goal_selection,
        reward_trainer_kwargs={
            "learning_rate": args.reward_learning_rate,
            "weight_decay": args.reward_weight_decay,
            "lr_drops": args.reward_lr_drops,
            "n_batches_per_epoch": args.reward_batches_per_epoch,
            "patience": args.reward_patience,
        },
        verbose=1,
    )
    callbacks: list[BaseCallback] = [reward_callback]
    if args.feedback_episodes is not None:
        callbacks.append(FeedbackScheduleCallback(args.feedback_episodes))
    evaluated = goal_sets(train_goals, test_goals, playground_env.TEST_FAMILIES) if allowed is None else {"train": allowed}
    # Evaluation only (the paper, Section 4 and Supp. Section 8): IC from the env's oracle, R scored against the oracle,
    # behavioural adaptation on the grow-plant test goals (T5) with both supplies in the scene.
    ic_callback = InteractionCountCallback(train_goals, test_goals, playground_env.EXTRA_DESCRIPTIONS, window=600)
    full = allowed is None
    reward_sets = ["train", "test", "test_no_flower"] if full else ["train"]
    eval_callback = GoalEvalCallback(
        lambda: gym.make("Playground-v1"),
        evaluated,
        eval_freq=args.eval_freq or total_episodes + 1,
        n_episodes=args.eval_episodes,
        csv_path=args.output_dir / "eval.csv",
        interaction_counter=ic_callback.counter,
        adaptation_scenes=grow_plant_scenes(evaluated["T5"], args.eval_episodes) if full else None,
        reward_sets=reward_sets,
        score_imagination=full,
        verbose=1,
    )
    callbacks += [ic_callback, eval_callback]
    checkpoint_callback = EpisodeCheckpointCallback(
        args.checkpoint_freq or None,
        args.output_dir / "checkpoints",
        callbacks=list(callbacks),
        settings=_as_json(args),
        verbose=1,
    )
    callbacks.append(checkpoint_callback)

    checkpoint = None
    if not args.resume:
        model = ImagineDDPG(
            "ImaginePolicy",
            env,
            batch_size=args.batch_size,
            mixed_precision=args.mixed_precision,
            gradient_steps=args.gradient_steps,
            target_update_interval=args.target_update_interval,
            tau=args.tau,
            random_gripper_prob=args.random_gripper_prob,
            replay_buffer_kwargs={
                "reward_source": args.reward_source,
                "positive_choice": args.positive_choice,
                "future_fraction": args.future_fraction,
                "n_steps": args.n_steps,
                "seed": args.seed,
            },
            policy_kwargs={
                "architecture": args.architecture,
                "goal_encoder": args.goal_encoder,
                "normalize_goals": args.normalize_goals and args.goal_encoder == "reward",
                "critic_layer_norm": args.critic_layer_norm,
            },
            seed=args.seed,
            device=args.device,
        )
        model.set_logger(make_logger(args.output_dir, args.tensorboard_log))
    else:
        model, checkpoint = load_resumable(checkpoint_callback, env, callbacks, args.device, fallback=not args.strict_resume)
        # A run stops at the first round of updates that reaches its budget.
        steps_per_round = model.train_freq.frequency * args.n_envs
        if model.num_timesteps > -(-total_episodes * 50 // steps_per_round) * steps_per_round:
            raise SystemExit(
                f"{checkpoint} is at {checkpoint_callback.n_episodes} episodes, past --total-episodes {total_episodes}"
            )
        forget_after(args.output_dir, checkpoint_callback, env)
        model.set_logger(make_logger(args.output_dir, args.tensorboard_log, continue_from=model.num_timesteps))
        print(f"resuming from {checkpoint} ({checkpoint_callback.n_episodes} episodes, {model.num_timesteps} steps)")
    write_json(args.output_dir / "args.json", asdict(args))

    model.learn(
        max(0, total_episodes * 50 - model.num_timesteps),
        callback=CallbackList(callbacks),
        progress_bar=args.progress_bar,
        log_interval=120,
        reset_num_timesteps=checkpoint is None,
    )
    if checkpoint_callback.stopped:
        print(
            f"\nstopped by {checkpoint_callback.stop_signal} after {reward_callback.n_episodes} episodes; checkpoint "
            f"{checkpoint_callback.last_checkpoint}; continue with: --output-dir {args.output_dir} --resume"
        )
        return {
            "stopped": True,
            "episodes": reward_callback.n_episodes,
            "checkpoint": str(checkpoint_callback.last_checkpoint),
        }
    save_atomically(model, args.output_dir / "model")

    final = evaluate_agent(
        model,
        lambda: gym.make("Playground-v1"),
        evaluated,
        n_episodes=args.final_eval_episodes,
        seed=1,
        adaptation_scenes=grow_plant_scenes(evaluated["T5"], args.final_eval_episodes, seed=1) if full else None,
        reward_sets=reward_sets,
        vocabulary=playground_env.VOCABULARY,
        imagined_goals=reward_callback.imagined_goals if full else None,
    )
    summary = {
        "episodes": reward_callback.n_episodes,
        "env_steps": model.num_timesteps,
        "gradient_steps": model._n_updates,
        # Training only, every stretch of a resumed run (None: resumed from a checkpoint without the clock)
        "train_seconds": checkpoint_callback.train_seconds,
        # CPU time of this process (all its threads; subprocess envs excluded)
        "train_cpu_seconds": checkpoint_callback.train_cpu_seconds,
        "resumed_from": None if checkpoint is None else checkpoint.name,
        "n_known": len(reward_callback.known_goals),
        "n_imagined": len(reward_callback.imagined_goals),
        "reward_f1": None if reward_callback.last_reward_metrics is None else reward_callback.last_reward_metrics.f1,
        "sr": final.sr,
        "sr_per_goal": final.success_rates,
        "imagined_goals": reward_callback.imagined_goals,
        # IC over the last 600 training episodes (raw counts, the paper's), and per episode
        "ic": ic_callback.counter.counts(),
        "ic_rate": ic_callback.counter.rates(),
        "ic_n_episodes": ic_callback.counter.n_episodes,
        "reward_vs_oracle": {name: {k: _finite(v) for k, v in m._asdict().items()} for name, m in final.reward.items()},
        "behaviour": final.behaviour,
        "imagination": final.imagination,
    }
    write_json(args.output_dir / "final.json", summary)
    report(summary)
    return summary


def _ignore_stop_signals(env: gym.Env) -> gym.Env:
    """Run in each SubprocVecEnv worker as it builds its env: a SIGTERM or SIGINT to the process group leaves the
    worker be."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    return env


def resumed_args(args: Args, given: Collection[str] | None) -> Args:
    """The run's settings (args.json), with those of :data:`RESUME_OVERRIDES` that the command line gives.

    Any other setting the command line gives must agree with the run's, even when it gives its default value.
    """
    asked, defaults = _as_json(args), _as_json(Args())
    if given is None:
        given = {name for name in asked if asked[name] != defaults[name]}
    saved = saved_settings(args.output_dir, args.output_dir / "checkpoints")
    merged = resumed_settings(saved, asked, defaults, set(given) - {"output_dir", "resume"}, RESUME_OVERRIDES)
    if merged["total_episodes"] is None:
        merged["total_episodes"] = DEFAULT_TOTAL_EPISODES
    merged.update(output_dir=args.output_dir, resume=True, overwrite=False)
    return Args(**merged)


def _as_json(args: Args) -> dict:
    return json.loads(json.dumps(asdict(args), default=str))


def report(summary: dict) -> None:
    print(
        f"\ntrained {summary['episodes']} episodes ({summary['env_steps']} steps, {summary['gradient_steps']} "
        f"gradient steps) in "
        + ("an unknown time" if summary["train_seconds"] is None else f"{summary['train_seconds'] / 60:.1f} min")
    )
    print(
        f"known goals: {summary['n_known']}, imagined goals: {summary['n_imagined']}, reward F1 (held-out): "
        f"{summary['reward_f1'] if summary['reward_f1'] is None else round(summary['reward_f1'], 3)}"
    )
    for name, rate in summary["sr"].items():
        print(f"  success rate on {name:15s} {rate:.2f}")
    print("interesting interactions (last 600 episodes): " + ", ".join(f"{k} {v}" for k, v in summary["ic"].items()))
    for name, scores in summary["reward_vs_oracle"].items():
        print(f"  reward vs oracle on {name:15s} " + ", ".join(f"{k} {_shown(v)}" for k, v in scores.items()))
    if summary["behaviour"]:
        shares = summary["behaviour"]
        print(f"grow-plant test goals: water brought in {shares['water_share']:.2f}, food in {shares['food_share']:.2f}")
    if summary["imagination"]:
        print("imagined set: " + ", ".join(f"{k} {v:.3g}" for k, v in summary["imagination"].items()))
    ranked = sorted(summary["sr_per_goal"].items(), key=lambda item: -item[1])
    print("best goals:  " + ", ".join(f"{g} ({r:.2f})" for g, r in ranked[:5]))
    print("worst goals: " + ", ".join(f"{g} ({r:.2f})" for g, r in ranked[-5:]))


def _finite(value: float) -> float | None:
    return None if math.isnan(value) else value


def _shown(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3f}"


if __name__ == "__main__":
    main(tyro.cli(Args), given=fields_on_command_line(sys.argv[1:], [field.name for field in fields(Args)]))
