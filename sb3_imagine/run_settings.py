"""The settings of a training run, as the flags of ``examples/train_imagine.py``: :class:`Args` and its groups.

``--help`` shows the core settings, then one group of flags per part of the agent and the run; tyro's
``OmitArgPrefixes`` keeps their names flat (``--reward-fit``, not ``--reward-fit.reward-fit``), and ``args.json``
keeps one key per flag (:func:`sb3_imagine.run_folder.flat_settings`). Each default of the agent or the env is read
from the class that takes it, with :func:`sb3_imagine.defaults.defaults_of` (``ImagineDDPG``, ``ImaginePolicy``,
``ImagineReplayBuffer``, ``LearnedRewardCallback``, ``PlaygroundEnv``); the reward fit is one recipe of
:class:`~sb3_imagine.reward.trainer.RewardFitConfig` (:meth:`~sb3_imagine.reward.trainer.RewardFitConfig.of`), whose
defaults are the agent's. Only the script's own settings (the budget, the envs, the seed, the evaluations, the run
folder) are written here.

It needs tyro (``pip install "sb3-imagine[examples]"``). It is the one module of ``sb3_imagine`` that imports
``playground_env``, for the env's defaults; ``import sb3_imagine`` does not load it, and the agent never reads the
env's code (docs/architecture.md).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import tyro

from playground_env import PlaygroundEnv
from sb3_imagine.buffers import ImagineReplayBuffer
from sb3_imagine.callbacks import LearnedRewardCallback
from sb3_imagine.ddpg import ImagineDDPG
from sb3_imagine.defaults import defaults_of
from sb3_imagine.policies import ImaginePolicy
from sb3_imagine.reward.trainer import RewardFitConfig

_DDPG, _POLICY, _BUFFER = defaults_of(ImagineDDPG), defaults_of(ImaginePolicy), defaults_of(ImagineReplayBuffer)
_LOOP, _ENV = defaults_of(LearnedRewardCallback), defaults_of(PlaygroundEnv)

DEFAULT_TOTAL_EPISODES = 100_200
"""A fresh run's ``--total-episodes``: the paper's 167 epochs of 600 episodes."""
RESUME_OVERRIDES = ("total_episodes", "progress_bar", "device", "strict_resume")
"""What a resumed run may set anew (when the command line gives it); every other setting comes from its args.json."""
FOLDED_INTO_REWARD_FIT = {
    "reward_learning_rate": "learning_rate",
    "reward_weight_decay": "weight_decay",
    "reward_lr_drops": "lr_drops",
    "reward_batches_per_epoch": "n_batches_per_epoch",
    "reward_patience": "patience",
    "reward_max_epochs": "max_epochs",
    "reward_min_improvement": "min_improvement",
}
"""The flags that ``--reward-fit`` replaced, as a run's args.json may still hold them, and the fields they set."""


def as_flags_now(saved: Mapping[str, Any]) -> dict[str, Any]:
    """A run's settings (its args.json) in today's flags: the reward fit's former flags become the ``--reward-fit``
    recipe they make, the agent's with the fields that differ from it (``agent:learning_rate=0.001,...``)."""
    settings = {name: value for name, value in saved.items() if name not in FOLDED_INTO_REWARD_FIT}
    fields = {field: saved[name] for name, field in FOLDED_INTO_REWARD_FIT.items() if name in saved}
    if fields:
        agent = RewardFitConfig()
        changed = [f"{field}={value}" for field, value in fields.items() if value != getattr(agent, field)]
        settings["reward_fit"] = ":".join(["agent", ",".join(changed)]) if changed else "agent"
    return settings


@dataclass
class Imagination:
    """which goals the agent targets and imagines (the paper, Section 3.2)"""

    imagination: Literal["cgh", "low_coverage", "low_precision", "oracle", "random", "none"] = _LOOP["imagination"]
    """goal imagination: CGH (the paper), its low-coverage or low-precision variants, oracle (only the test goals among
    CGH's), random sentences, or none (the baseline)"""
    imagination_onset: int = _LOOP["imagination_onset"]
    """episodes (all envs together) before imagination starts (paper: 6,000 early, 48,000 half-way)"""
    goal_family: Literal["all", "go", "grasp", "grow"] = "all"
    """restrict the goals the agent can learn to one family (e.g. go, with the oracle, as a sanity check)"""
    target_family: Literal["all", "go", "grasp", "grow"] = "all"
    """draw the episodes' goals from one family only, every heard goal still known (the grow check with stones)"""


@dataclass
class SocialPartner:
    """what the social partner says (the paper, Supp. Section 10)"""

    sp_presence: float = _ENV["sp_presence"]
    """probability that the social partner speaks in an episode"""
    sp_mode: Literal["exhaustive", "one_pos_one_neg"] = _ENV["sp_mode"]
    """the partner describes everything true (exhaustive) or one true and one false sentence"""
    feedback_episodes: int | None = None
    """if set, the partner speaks only during the first this-many episodes"""


@dataclass
class RewardFit:
    """how the learned reward R and its language encoder are fitted: the agent's recipe (RewardFitConfig; docs/defaults.md,
    "Learning the reward function"); docs/departures.md gives the paper's and the 2020 release's settings"""

    reward_source: Literal["learned", "oracle"] = _BUFFER["reward_source"]
    """hindsight rewards from the learned R, or from the env's oracle (a baseline)"""
    reward_update_freq: int = _LOOP["reward_update_freq"]
    """episodes between two fits of R"""
    first_reward_update: int = _LOOP["first_reward_update"]
    """episodes before the first fit; above --total-episodes, R keeps its initial weights"""
    reward_fit: str = "agent"
    """each fit's settings: agent (AdamW 3e-3, weight decay 0.5, one learning-rate drop), release (Adam 1e-3) or paper
    (the release's, epochs of 100 batches, patience 10), with fields of RewardFitConfig replaced after a colon, e.g.
    paper:max_epochs=30 or agent:n_batches_per_epoch=4,patience=5"""

    def config(self) -> RewardFitConfig:
        """The fit's settings that ``reward_fit`` names (:meth:`RewardFitConfig.of`)."""
        return RewardFitConfig.of(self.reward_fit)


@dataclass
class Departures:
    """departures from the paper and the reference (docs/departures.md); the defaults are the reference's, but for the
    critic's layer norm"""

    critic_layer_norm: bool = _POLICY["critic_layer_norm"]
    """a layer norm after every hidden layer of the critic (docs/defaults.md); --no-critic-layer-norm: the paper's"""
    tau: float = _DDPG["tau"]
    """polyak coefficient of the target-network updates"""
    action_l2: float = _DDPG["action_l2"]
    """weight of the actor loss's action penalty, mean(pi(s)^2) (1.0: the reference's)"""
    critic_warmup_steps: int = _DDPG["critic_warmup_steps"]
    """first gradient steps in which only the critic learns (for an --init-model whose critic is fresh)"""
    actor_learning_rate: float | None = _DDPG["actor_learning_rate"]
    """the actor's own learning rate (None: the critic's, the reference's 1e-3)"""
    stepping_stones: bool = False
    """learn by trial, judged by R, which known goal to reach first on the way to each goal, and act through it
    (sb3_imagine.goal_choice.SteppingStoneChooser; not in the paper); False: the paper's goal generator"""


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
    architecture: Literal["modular", "flat"] = _POLICY["architecture"]
    """modular attention (MA, the paper's) or the flat baseline (FA) for the actor and critic"""
    batch_size: int = _DDPG["batch_size"]
    """transitions per gradient step (the reference: 6 workers x 256)"""
    gradient_steps: int = _DDPG["gradient_steps"]
    """gradient steps per round of 2 episodes per env"""
    mixed_precision: Literal["auto", "bf16", "fp32"] = _DDPG["mixed_precision"]
    """bf16 autocast of the updates where the hardware runs it fast (auto), always, or never"""
    device: str = "auto"
    """torch device: auto (a GPU if there is one), cpu or cuda"""
    torch_threads: int = 1
    """torch threads (0: one per core; docs/benchmarks.md, "Threads and a busy neighbour")"""
    progress_bar: bool = True
    """show SB3's progress bar (tqdm and rich)"""
    init_model: Path | None = None
    """start from this saved model's actor, critic and R and its known and imagined goals, with a new episode count
    (e.g. pretrained/imagine_2020_release.zip); None: fresh weights"""
    imagination: tyro.conf.OmitArgPrefixes[Imagination] = field(default_factory=Imagination)
    social_partner: tyro.conf.OmitArgPrefixes[SocialPartner] = field(default_factory=SocialPartner)
    reward_fit: tyro.conf.OmitArgPrefixes[RewardFit] = field(default_factory=RewardFit)
    evaluation: tyro.conf.OmitArgPrefixes[Evaluation] = field(default_factory=Evaluation)
    run_folder: tyro.conf.OmitArgPrefixes[RunFolder] = field(default_factory=RunFolder)
    departures: tyro.conf.OmitArgPrefixes[Departures] = field(default_factory=Departures)
    # The groups above take no comment: tyro would show it as each group's description, in place of its docstring.


__all__ = [
    "DEFAULT_TOTAL_EPISODES",
    "FOLDED_INTO_REWARD_FIT",
    "RESUME_OVERRIDES",
    "Args",
    "Departures",
    "Evaluation",
    "Imagination",
    "RewardFit",
    "RunFolder",
    "SocialPartner",
    "as_flags_now",
]
