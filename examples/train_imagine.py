"""Train IMAGINE on the Playground, then report what it learned.

    python examples/train_imagine.py                                  # the reference settings, 100,200 episodes
    python examples/train_imagine.py --total-episodes 1200 --n-envs 2 # a small run
    python examples/train_imagine.py --imagination none               # the no-imagination baseline
    python examples/train_imagine.py --reward-source oracle --goal-family go  # sanity check on the 9 go goals
    python examples/train_imagine.py --output-dir runs/imagine --resume  # go on from the run's latest checkpoint

Writes to ``--output-dir`` (``sb3_imagine.run_folder``): ``args.json``, ``progress.csv`` (SB3's logger: imagine/*,
train/*, eval/*; also to tensorboard with ``--tensorboard-log DIR``), ``monitor/`` (SB3's ``Monitor`` files, one per
env), ``eval.csv`` (periodic evaluations), ``checkpoints/`` (every ``--checkpoint-freq`` episodes, at the end and on
SIGTERM or Ctrl-C), ``model.zip`` and ``final.json`` (success rate per goal, judged by the oracle, and the run's
figures); ``run.lock`` while it runs. ``--resume`` continues a stopped or finished run where its latest checkpoint
left it: on one torch thread it ends bit-identical to a run never stopped (README, "Stopping and resuming").
Each default is the library's, read from the class that takes it (``sb3_imagine.defaults``).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from collections.abc import Collection
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, NamedTuple

import gymnasium as gym
import torch as th
import tyro
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

import playground_env
from playground_env import PlaygroundEnv, grow_plant_scenes
from sb3_imagine import ImagineDDPG, ImaginePolicy, ImagineReplayBuffer
from sb3_imagine.callbacks import (
    EpisodeCheckpointCallback,
    FeedbackScheduleCallback,
    GoalEvalCallback,
    InteractionCountCallback,
    LearnedRewardCallback,
)
from sb3_imagine.checkpoint import save_atomically
from sb3_imagine.defaults import defaults_of
from sb3_imagine.evaluation import evaluate_agent, goal_sets
from sb3_imagine.reward.trainer import RewardFitConfig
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

DDPG, POLICY, BUFFER = defaults_of(ImagineDDPG), defaults_of(ImaginePolicy), defaults_of(ImagineReplayBuffer)
LOOP, ENV, FIT = defaults_of(LearnedRewardCallback), defaults_of(PlaygroundEnv), RewardFitConfig()


@dataclass
class Imagination:
    """which goals the agent targets and imagines (the paper, Section 3.2)"""

    imagination: Literal["cgh", "low_coverage", "low_precision", "oracle", "random", "none"] = LOOP["imagination"]
    """goal imagination: CGH (the paper), its low-coverage or low-precision variants, oracle (only the test goals among
    CGH's), random sentences, or none (the baseline)"""
    imagination_onset: int = LOOP["imagination_onset"]
    """episodes (all envs together) before imagination starts (paper: 6,000 early, 48,000 half-way)"""
    goal_selection: Literal["uniform", "learning_progress"] = LOOP["goal_selection"]
    """targets drawn uniformly (the paper) or over the goal families by learning progress (not in the paper)"""
    goal_family: Literal["all", "go", "grasp", "grow"] = "all"
    """restrict the goals the agent can learn to one family (e.g. go, with the oracle, as a sanity check)"""


@dataclass
class SocialPartner:
    """what the social partner says (the paper, Supp. Section 10)"""

    sp_presence: float = ENV["sp_presence"]
    """probability that the social partner speaks in an episode"""
    sp_mode: Literal["exhaustive", "one_pos_one_neg"] = ENV["sp_mode"]
    """the partner describes everything true (exhaustive) or one true and one false sentence"""
    feedback_episodes: int | None = None
    """if set, the partner speaks only during the first this-many episodes"""


@dataclass
class RewardFit:
    """how the learned reward R and its language encoder are fitted: the agent's recipe (RewardFitConfig; docs/defaults.md,
    "Learning the reward function"); docs/departures.md gives the paper's and the 2020 release's settings"""

    reward_source: Literal["learned", "oracle"] = BUFFER["reward_source"]
    """hindsight rewards from the learned R, or from the env's oracle (a baseline)"""
    reward_update_freq: int = LOOP["reward_update_freq"]
    """episodes between two fits of R"""
    first_reward_update: int = LOOP["first_reward_update"]
    """episodes before the first fit; above --total-episodes, R keeps its initial weights"""
    reward_learning_rate: float = FIT.learning_rate
    """learning rate at the start of each fit"""
    reward_weight_decay: float = FIT.weight_decay
    """AdamW's decoupled weight decay (0: plain Adam)"""
    reward_lr_drops: int = FIT.lr_drops
    """held-out plateaus met by a tenfold learning-rate drop in each fit"""
    reward_batches_per_epoch: int = FIT.n_batches_per_epoch
    """batches between two held-out evaluations"""
    reward_patience: int = FIT.patience
    """epochs without held-out improvement that end a fit or drop its learning rate"""
    reward_max_epochs: int = FIT.max_epochs
    """epochs per fit at most"""

    def config(self) -> RewardFitConfig:
        return dataclasses.replace(
            FIT,
            learning_rate=self.reward_learning_rate,
            weight_decay=self.reward_weight_decay,
            lr_drops=self.reward_lr_drops,
            n_batches_per_epoch=self.reward_batches_per_epoch,
            patience=self.reward_patience,
            max_epochs=self.reward_max_epochs,
        )


@dataclass
class Departures:
    """departures from the paper and the reference (docs/departures.md); the defaults are the reference's, but for the
    critic's layer norm"""

    critic_layer_norm: bool = POLICY["critic_layer_norm"]
    """a layer norm after every hidden layer of the critic (docs/defaults.md); --no-critic-layer-norm: the paper's"""
    tau: float = DDPG["tau"]
    """polyak coefficient of the target-network updates"""
    target_update_interval: int | None = DDPG["target_update_interval"]
    """gradient steps between two target-network updates (None: one per round)"""
    future_fraction: float = BUFFER["future_fraction"]
    """share of each batch that may take a goal its episode achieves later (HER's "future")"""
    n_steps: int = BUFFER["n_steps"]
    """steps of the critic's return before bootstrapping"""
    random_gripper_prob: float = DDPG["random_gripper_prob"]
    """probability that an exploratory random action also redraws the gripper (0 keeps hold)"""
    held_supply_prob: float = ENV["held_supply_prob"]
    """probability that a training episode with a grow goal starts with its supply in hand (a curriculum)"""
    near_supply_prob: float = ENV["near_supply_prob"]
    """probability that a training grow episode not started with its supply in hand starts with the agent beside it
    (a curriculum for fetching the supply)"""


@dataclass
class Ablations:
    """variants that lost to the defaults (docs/defaults.md, "Goal embeddings that stay put"), kept to reproduce them"""

    goal_encoder: Literal["reward", "own"] = POLICY["goal_encoder"]
    """the actor and critic read R's language encoder (the paper), or train their own"""
    normalize_goals: bool = POLICY["normalize_goals"]
    """standardise R's goal embeddings before the actor and critic read them"""
    positive_choice: Literal["uniform", "rarest"] = BUFFER["positive_choice"]
    """which transitions get a positive hindsight goal: uniformly (the reference) or the rarest goals first"""


@dataclass
class Evaluation:
    """what is measured, with the env's oracle, and never fed back to the agent"""

    eval_freq: int = 6_000
    """episodes (all envs together, not env steps as SB3's *_freq) between periodic evaluations (0: none)"""
    eval_episodes: int = 5
    """episodes per goal in periodic evaluations"""
    final_eval_episodes: int = 30
    """episodes per goal in the final evaluation"""


@dataclass
class RunFolder:
    """the run's files (sb3_imagine.run_folder)"""

    output_dir: Path = Path("runs/imagine")
    """folder of the run's files; one that already holds a run is refused unless --overwrite or --resume"""
    overwrite: bool = False
    """replace the run already in --output-dir (its files are deleted first)"""
    resume: bool = False
    """continue the run in --output-dir from its latest checkpoint, with its settings; --total-episodes may extend it"""
    strict_resume: bool = False
    """with --resume, refuse a latest checkpoint that does not load, rather than resume from the newest one that does"""
    checkpoint_freq: int = 6_000
    """episodes (all envs together) between checkpoints (0: only at the end of training and on SIGTERM)"""
    tensorboard_log: Path | None = None
    """also log to tensorboard, in DIR/ImagineDDPG_<n> as SB3 does (needs tensorboard); x axis: env steps"""


@dataclass
class Args:
    """Train IMAGINE on the Playground: the core settings, then one group of flags per part of the agent and the run."""

    total_episodes: int | None = None
    """training episodes, all envs together (default 100,200, the paper's 167 epochs of 600; with --resume, the run's)"""
    n_envs: int = 6
    """parallel envs (the reference ran 6 MPI workers)"""
    vec_env: Literal["dummy", "subproc"] = "dummy"
    """run the envs in this process or in subprocesses"""
    seed: int = 0
    """seed of the envs, the networks, the exploration and the replay sampling"""
    architecture: Literal["modular", "flat"] = POLICY["architecture"]
    """modular attention (MA, the paper's) or the flat baseline (FA) for the actor and critic"""
    batch_size: int = DDPG["batch_size"]
    """transitions per gradient step (the reference: 6 workers x 256)"""
    gradient_steps: int = DDPG["gradient_steps"]
    """gradient steps per round of 2 episodes per env"""
    mixed_precision: Literal["auto", "bf16", "fp32"] = DDPG["mixed_precision"]
    """bf16 autocast of the updates where the hardware runs it fast (auto), always, or never"""
    device: str = "auto"
    """torch device: auto (a GPU if there is one), cpu or cuda"""
    torch_threads: int = 1
    """torch threads (0: one per core; docs/benchmarks.md, "Threads and a busy neighbour")"""
    progress_bar: bool = True
    """show SB3's progress bar (tqdm and rich)"""
    # Groups of flags (tyro's OmitArgPrefixes keeps their names flat: --reward-patience, not --reward-fit.reward-patience).
    imagination: tyro.conf.OmitArgPrefixes[Imagination] = field(default_factory=Imagination)
    social_partner: tyro.conf.OmitArgPrefixes[SocialPartner] = field(default_factory=SocialPartner)
    reward_fit: tyro.conf.OmitArgPrefixes[RewardFit] = field(default_factory=RewardFit)
    evaluation: tyro.conf.OmitArgPrefixes[Evaluation] = field(default_factory=Evaluation)
    run_folder: tyro.conf.OmitArgPrefixes[RunFolder] = field(default_factory=RunFolder)
    departures: tyro.conf.OmitArgPrefixes[Departures] = field(default_factory=Departures)
    ablations: tyro.conf.OmitArgPrefixes[Ablations] = field(default_factory=Ablations)


DEFAULT_TOTAL_EPISODES = 100_200
# What a resumed run may set anew (when the command line gives it); every other setting comes from args.json.
RESUME_OVERRIDES = ("total_episodes", "progress_bar", "device", "strict_resume")


def main(args: Args, given: Collection[str] | None = None) -> dict:
    """Train, evaluate and report; ``given`` names the flags the command line set (None: those unlike the defaults)."""
    folder = args.run_folder.output_dir
    if args.run_folder.tensorboard_log is not None and importlib.util.find_spec("tensorboard") is None:
        raise SystemExit('--tensorboard-log needs tensorboard: pip install tensorboard (or "sb3-imagine[examples]")')
    if args.run_folder.resume and args.run_folder.overwrite:
        raise SystemExit("--resume continues the run in --output-dir and --overwrite deletes it: pass one of them")
    if args.run_folder.resume and not folder.is_dir():
        raise SystemExit(f"{folder} holds no run to resume (no args.json)")
    # The folder is this process's until it ends: a second run, a resume or an overwrite meanwhile is refused.
    with running_in(folder):
        if args.run_folder.resume:
            args = resumed_args(args, given, RESUME_OVERRIDES)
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
            "held_supply_prob": args.departures.held_supply_prob,
            "near_supply_prob": args.departures.near_supply_prob,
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
    """The goal sets evaluated: train, test and the test families T1-T5, or with --goal-family the allowed goals only."""
    if args.imagination.goal_family == "all":
        return goal_sets(playground_env.TRAIN_GOALS, playground_env.TEST_GOALS, playground_env.TEST_FAMILIES)
    return {"train": [g for g in playground_env.TRAIN_GOALS if g.split()[0] == args.imagination.goal_family]}


def make_callbacks(args: Args, evaluated: dict[str, list[str]]) -> Callbacks:
    """The IMAGINE loop, the partner's schedule, the evaluations (oracle only, the paper's Section 4), the checkpoints."""
    full = "T5" in evaluated
    reward = LearnedRewardCallback(
        imagination=args.imagination.imagination,
        imagination_onset=args.imagination.imagination_onset,
        reward_update_freq=args.reward_fit.reward_update_freq,
        first_reward_update=args.reward_fit.first_reward_update,
        reward_fit=args.reward_fit.config(),
        allowed_goals=None if full else evaluated["train"],
        goal_selection=args.imagination.goal_selection,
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
        target_update_interval=args.departures.target_update_interval,
        tau=args.departures.tau,
        random_gripper_prob=args.departures.random_gripper_prob,
        replay_buffer_kwargs={
            "reward_source": args.reward_fit.reward_source,
            "positive_choice": args.ablations.positive_choice,
            "future_fraction": args.departures.future_fraction,
            "n_steps": args.departures.n_steps,
            "seed": args.seed,
        },
        policy_kwargs={
            "architecture": args.architecture,
            "goal_encoder": args.ablations.goal_encoder,
            "normalize_goals": args.ablations.normalize_goals and args.ablations.goal_encoder == "reward",
            "critic_layer_norm": args.departures.critic_layer_norm,
        },
        seed=args.seed,
        device=args.device,
    )
    model.set_logger(make_logger(args.run_folder.output_dir, args.run_folder.tensorboard_log))
    return model


def resumed_model(args: Args, env: VecEnv, callbacks: Callbacks) -> tuple[ImagineDDPG, Path]:
    """The model of the run's newest checkpoint that loads, with what the run wrote after it forgotten."""
    folder, checkpoints, total_episodes = args.run_folder.output_dir, callbacks.checkpoints, args.total_episodes
    assert total_episodes is not None
    model, checkpoint = load_resumable(checkpoints, env, callbacks.all, args.device, not args.run_folder.strict_resume)
    # A run stops at the first round of updates that reaches its budget.
    steps_per_round = model.train_freq.frequency * args.n_envs
    if model.num_timesteps > -(-total_episodes * 50 // steps_per_round) * steps_per_round:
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
        max(0, args.total_episodes * 50 - model.num_timesteps),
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
    write_json(folder / "final.json", summary)
    print_summary(summary)
    return summary


if __name__ == "__main__":
    main(tyro.cli(Args), given=fields_on_command_line(sys.argv[1:], list(flat_settings(Args()))))
