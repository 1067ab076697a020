"""Evaluating an IMAGINE agent: what the paper reports, judged by the env's oracle and never learned from.

The paper, Section 4 and Supp. Sections 8-10:

- success rates (SR) per goal: deterministic episodes per goal with the social partner organising
  the scene, success = the oracle on the final state; means over the train, test and T1-T5 sets;
- interesting-interaction counts (IC) on the train, test and extra sets over the last 600 training
  episodes, from the env's ``oracle_descriptions``;
- behavioural adaptation (paper Fig. 3b): on grow-plant test goals with both supplies in the scene,
  the share of episodes ending with water, and with food, in contact with the target;
- the learned reward function R against the oracle: macro F1, precision and recall per goal set;
- coverage and precision of the imagined goals.

IC and behavioural adaptation live in :mod:`sb3_imagine.behaviour`; this module runs them. The
library never imports the env: sentences and goal sets come from the caller (e.g. the env's
``train_goals``, ``test_goals`` and ``test_families``), and states are read through the
:class:`StateLayout` the env gives.
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback

from sb3_imagine.behaviour import InteractionCounter, Scene, behavioural_adaptation
from sb3_imagine.clock import TrainingClock
from sb3_imagine.goals import GoalRepertoire
from sb3_imagine.imagination import coverage, precision
from sb3_imagine.language import Vocabulary
from sb3_imagine.metrics import ClassificationMetrics, macro_f1
from sb3_imagine.play import EpisodeEnd, run_episode_ends
from sb3_imagine.reward.network import RewardNetwork

__all__ = [
    "Evaluation",
    "GoalEvalCallback",
    "append_csv_row",
    "evaluate_agent",
    "goal_episodes",
    "goal_sets",
    "imagination_scores",
    "mean_success",
    "oracle_labels",
    "reward_function_scores",
    "reward_predictions",
    "success_rates",
    "success_rates_of",
]


# ---------------------------------------------------------------------------------------------------
# Success rates
# ---------------------------------------------------------------------------------------------------
def goal_sets(
    train_goals: Sequence[str], test_goals: Sequence[str], test_families: Mapping[str, Sequence[str]]
) -> dict[str, list[str]]:
    """The goal sets the paper reports: train, test, test without flower (T2), and the families T1-T5.

    :param train_goals: the goals evaluated as train goals (e.g. the env's ``train_goals``)
    :param test_goals: the goals evaluated as test goals (e.g. the env's ``test_goals``)
    :param test_families: the env's families of test goals (the Playground's ``test_families``); each set
        keeps those of ``test_goals``, in their order. T2 holds the goals with a word never heard (``flower``).
    """
    families = {name: frozenset(goals) for name, goals in test_families.items()}
    sets = {"train": list(train_goals), "test": list(test_goals)}
    sets["test_no_flower"] = [g for g in test_goals if g not in families.get("T2", frozenset())]
    sets.update({name: [g for g in test_goals if g in family] for name, family in families.items()})
    return sets


def goal_episodes(
    model: BaseAlgorithm,
    env_fn: Callable[[], gym.Env],
    goals: Sequence[str],
    n_episodes: int = 30,
    seed: int = 0,
    n_parallel: int = 256,
) -> list[EpisodeEnd]:
    """``n_episodes`` deterministic episodes per goal, goal by goal (the order :func:`success_rates_of` reads).

    Episode k of goal i has reset seed ``seed + i * n_episodes + k``: the same seeds give the same
    scenes, so two models are compared on the same episodes.
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be positive, got {n_episodes}")
    episode_goals = [goal for goal in goals for _ in range(n_episodes)]
    seeds = [seed + i for i in range(len(episode_goals))]
    return run_episode_ends(model, env_fn, episode_goals, seeds, n_parallel=n_parallel)


def success_rates_of(goals: Sequence[str], episodes: Sequence[EpisodeEnd]) -> dict[str, float]:
    """Success rate per goal of episodes laid out as :func:`goal_episodes` returns them."""
    if not goals and not episodes:
        return {}
    if not goals or len(episodes) % len(goals):
        raise ValueError(f"got {len(episodes)} episodes for {len(goals)} goals: expected the same number per goal")
    # (n_goals * n_episodes,) -> (n_goals, n_episodes)
    successes = np.array([end.info["is_success"] for end in episodes], dtype=float).reshape(len(goals), -1)
    return {goal: float(rate) for goal, rate in zip(goals, successes.mean(axis=1), strict=True)}


def success_rates(
    model: BaseAlgorithm,
    env_fn: Callable[[], gym.Env],
    goals: Sequence[str],
    n_episodes: int = 30,
    seed: int = 0,
    n_parallel: int = 256,
) -> dict[str, float]:
    """Success rate of ``model`` on each goal over ``n_episodes`` deterministic episodes.

    Episode k of goal i is reset with seed ``seed + i * n_episodes + k``, so two models are
    compared on the same scenes.

    :param model: the agent
    :param env_fn: builds one evaluation env (e.g. ``lambda: gym.make("Playground-v1")``)
    :param goals: the goals to evaluate
    :param n_episodes: episodes per goal
    :param seed: base seed of the scenes
    :param n_parallel: episodes run in lockstep
    """
    goals = list(goals)
    return success_rates_of(goals, goal_episodes(model, env_fn, goals, n_episodes, seed, n_parallel))


def mean_success(rates: dict[str, float], goals: Sequence[str] | None = None) -> float:
    """Mean success rate over ``goals`` (default: all evaluated goals)."""
    selected = list(rates) if goals is None else list(goals)
    return float(np.mean([rates[goal] for goal in selected])) if selected else float("nan")


# ---------------------------------------------------------------------------------------------------
# The learned reward function against the oracle, and the imagined set
# ---------------------------------------------------------------------------------------------------
def oracle_labels(descriptions: Sequence[Iterable[str]], goals: Sequence[str]) -> np.ndarray:
    """(n_states, n_goals) labels, +1 where the goal is among the state's true sentences, else -1.

    :param descriptions: per state, the sentences true of it (e.g. the env's ``oracle_descriptions``)
    :param goals: the goals to label
    """
    column = {goal: j for j, goal in enumerate(goals)}
    labels = -np.ones((len(descriptions), len(goals)), dtype=np.int64)
    for i, true in enumerate(descriptions):
        labels[i, [column[g] for g in set(true) if g in column]] = 1
    return labels


def reward_predictions(
    reward_network: RewardNetwork,
    encode: Callable[[Sequence[str]], np.ndarray],
    states: np.ndarray,
    goals: Sequence[str],
    batch_size: int = 256,
) -> np.ndarray:
    """(n_states, n_goals) bool: R(s, g) > 0.5 for every (state, goal) pair, states in batches.

    :param reward_network: R, e.g. ``model.policy.reward_network``
    :param encode: goal sentences -> (n_goals, max_length) word ids, e.g. ``Vocabulary(env.vocabulary).encode_batch``
    :param states: (n_states, state_dim)
    :param goals: goal sentences
    :param batch_size: states per forward pass
    """
    device = next(reward_network.parameters()).device
    states = np.asarray(states, dtype=np.float32)
    if len(states) == 0 or len(goals) == 0:
        return np.zeros((len(states), len(goals)), dtype=bool)
    goal_ids = th.as_tensor(np.asarray(encode(goals)), dtype=th.long, device=device)
    return (reward_network.predict(th.as_tensor(states, device=device), goal_ids, batch_size) > 0.5).cpu().numpy()


def reward_function_scores(
    reward_network: RewardNetwork,
    encode: Callable[[Sequence[str]], np.ndarray],
    states: np.ndarray,
    goals: Sequence[str],
    labels: np.ndarray,
    subsets: Mapping[str, Sequence[str]] | None = None,
) -> dict[str, ClassificationMetrics]:
    """Macro F1, precision and recall of R against oracle labels (the paper, Section 4), per subset of goals.

    Scores follow :func:`sb3_imagine.metrics.macro_f1`: per goal, then averaged over the goals that
    have a labelled positive among ``states`` (NaN when none has).

    :param reward_network: R, e.g. ``model.policy.reward_network``
    :param encode: goal sentences -> word ids
    :param states: (n_states, state_dim)
    :param goals: the goals of the columns of ``labels``
    :param labels: (n_states, n_goals), bool (holds or not) or int in {+1, -1, 0} (0: unknown, ignored), e.g.
        :func:`oracle_labels` or ``playground_env.grammar.holds``
    :param subsets: named subsets of ``goals`` (default: ``{"all": goals}``)
    """
    goals = list(goals)
    labels = np.asarray(labels)
    if labels.shape != (len(states), len(goals)):
        raise ValueError(f"labels must have shape ({len(states)}, {len(goals)}) (states, goals), got {labels.shape}")
    if labels.dtype == bool:
        labels = np.where(labels, 1, -1)
    predictions = reward_predictions(reward_network, encode, states, goals)
    column = {goal: j for j, goal in enumerate(goals)}
    scores = {}
    for name, subset in (subsets or {"all": goals}).items():
        unknown = [g for g in subset if g not in column]
        if unknown:
            raise ValueError(f"goals {unknown[:5]} of subset {name!r} are not among the scored goals")
        selected = [column[g] for g in subset]
        scores[name] = macro_f1(predictions[:, selected], labels[:, selected])
    return scores


def imagination_scores(
    imagined: Iterable[str], test_goals: Iterable[str], achievable_goals: Iterable[str]
) -> dict[str, float]:
    """Coverage (share of G_test imagined) and precision (share of imagined goals achievable), paper Table 3."""
    imagined = list(imagined)
    return {
        "coverage": coverage(imagined, test_goals),
        "precision": precision(imagined, achievable_goals),
        "n_imagined": float(len(set(imagined))),
    }


# ---------------------------------------------------------------------------------------------------
# One evaluation, and the periodic one
# ---------------------------------------------------------------------------------------------------
@dataclass
class Evaluation:
    """What :func:`evaluate_agent` measured."""

    success_rates: dict[str, float]  # per goal
    sr: dict[str, float]  # mean per goal set
    reward: dict[str, ClassificationMetrics] = field(default_factory=dict)  # R vs the oracle, per goal set
    behaviour: dict[str, float] | None = None  # water_share, food_share, adaptation_sr
    imagination: dict[str, float] | None = None  # coverage, precision, n_imagined

    def row(self) -> dict[str, float]:
        """Flat columns: ``sr_<set>``, ``reward_{f1,precision,recall}_<set>``, ``water_share``..., ``coverage``..."""
        row = {f"sr_{name}": value for name, value in self.sr.items()}
        for name, metrics in self.reward.items():
            row.update({f"reward_{metric}_{name}": value for metric, value in metrics._asdict().items()})
        row.update(self.behaviour or {})
        row.update(self.imagination or {})
        return row


def evaluate_agent(
    model: BaseAlgorithm,
    env_fn: Callable[[], gym.Env],
    goal_sets: Mapping[str, Sequence[str]],
    n_episodes: int = 30,
    seed: int = 0,
    adaptation_scenes: Sequence[tuple[str, Scene]] | None = None,
    reward_sets: Sequence[str] = (),
    vocabulary: Sequence[str] | None = None,
    imagined_goals: Sequence[str] | None = None,
    n_parallel: int = 256,
) -> Evaluation:
    """Success rates on ``goal_sets`` and, on request, the paper's other measures (Section 4, Supp. Section 8).

    R is scored on the final states of the success-rate episodes, labelled by their
    ``oracle_descriptions``.

    :param model: the agent (an ``ImaginePolicy`` model when ``reward_sets`` is given)
    :param env_fn: builds one evaluation env
    :param goal_sets: named goal sets, e.g. :func:`goal_sets`
    :param n_episodes: episodes per goal
    :param seed: base seed of the scenes
    :param adaptation_scenes: (goal, scene) pairs for :func:`behavioural_adaptation`
    :param reward_sets: names of the goal sets on which to score R against the oracle
    :param vocabulary: the env's words (``env.vocabulary``), needed with ``reward_sets``
    :param imagined_goals: imagined goals whose coverage of ``goal_sets["test"]`` and precision
        (against ``goal_sets["train"]`` and ``["test"]``) to report
    :param n_parallel: episodes run in lockstep
    """
    reward_network = getattr(getattr(model, "policy", None), "reward_network", None)
    if reward_sets and (not isinstance(reward_network, RewardNetwork) or vocabulary is None):
        raise ValueError("scoring the reward function needs a model with ImaginePolicy and the env's vocabulary")
    goals = sorted({goal for selected in goal_sets.values() for goal in selected})
    episodes = goal_episodes(model, env_fn, goals, n_episodes, seed, n_parallel)
    rates = success_rates_of(goals, episodes)
    evaluation = Evaluation(rates, {name: mean_success(rates, selected) for name, selected in goal_sets.items()})
    if reward_sets:
        assert isinstance(reward_network, RewardNetwork) and vocabulary is not None
        states = np.stack([end.observation["observation"] for end in episodes])
        labels = oracle_labels([end.info["oracle_descriptions"] for end in episodes], goals)
        subsets = {name: goal_sets[name] for name in reward_sets}
        encode = Vocabulary(vocabulary).encode_batch
        evaluation.reward = reward_function_scores(reward_network, encode, states, goals, labels, subsets)
    if adaptation_scenes:
        evaluation.behaviour = behavioural_adaptation(model, env_fn, adaptation_scenes, seed, n_parallel)
    if imagined_goals is not None:
        achievable = [*goal_sets["train"], *goal_sets["test"]]
        evaluation.imagination = imagination_scores(imagined_goals, goal_sets["test"], achievable)
    return evaluation


def append_csv_row(path: str | Path, row: Mapping[str, float]) -> None:
    """Append ``row`` to a CSV file; a file with other columns is rewritten with the union of both (blank cells)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    columns = list(row)
    if path.exists():
        with path.open(newline="") as file:
            reader = csv.DictReader(file)
            old_columns = list(reader.fieldnames or [])
            if old_columns != columns:
                rows = list(reader)
                columns = old_columns + [c for c in columns if c not in old_columns]
    if rows or not path.exists():
        with path.open("w", newline="") as file:
            writer = csv.DictWriter(file, fieldnames=columns)
            writer.writeheader()
            writer.writerows(rows)
    with path.open("a", newline="") as file:
        csv.DictWriter(file, fieldnames=columns).writerow(row)


class GoalEvalCallback(BaseCallback):
    """Evaluates the agent every ``eval_freq`` episodes; logs ``eval/sr_<set>`` and the other measures asked for.

    Each evaluation also appends a row (episodes, env steps, wall-clock and CPU seconds of this process since
    training start, evaluations included, one ``sr_<set>`` column per set, then the optional columns) to
    ``csv_path`` when given:

    - ``ic_<set>`` and ``ic_n_episodes``: the counts of ``interaction_counter`` (fed by an
      :class:`sb3_imagine.behaviour.InteractionCountCallback` placed before this one);
    - ``water_share``, ``food_share``, ``adaptation_sr``: behavioural adaptation on ``adaptation_scenes``;
    - ``reward_{f1,precision,recall}_<set>``: R against the oracle on the goal sets ``reward_sets``;
    - ``coverage``, ``precision``, ``n_imagined``: of the imagined goals, with ``score_imagination``
      (needs ``"train"`` and ``"test"`` sets).

    Every column goes to the logger as ``eval/<column>``.

    :param env_fn: builds one evaluation env
    :param goal_sets: named goal sets, e.g. :func:`goal_sets` of the env's train and test goals
    :param eval_freq: training episodes (all envs together) between two evaluations
    :param n_episodes: episodes per goal
    :param seed: base seed of the evaluation scenes (the same at every evaluation)
    :param csv_path: file to append rows to
    :param interaction_counter: counts of interesting interactions to report
    :param adaptation_scenes: (goal, scene) pairs (the Playground's ``grow_plant_scenes``), one episode each (the same
        at every evaluation)
    :param reward_sets: goal sets on which to score R against the oracle (the vocabulary is read
        from the training env's ``vocabulary`` attribute)
    :param score_imagination: report coverage and precision of the model's imagined goals
    :param verbose: 1 to print each evaluation
    """

    def __init__(
        self,
        env_fn: Callable[[], gym.Env],
        goal_sets: dict[str, list[str]],
        eval_freq: int,
        n_episodes: int = 5,
        seed: int = 10_000,
        csv_path: str | Path | None = None,
        interaction_counter: InteractionCounter | None = None,
        adaptation_scenes: Sequence[tuple[str, Scene]] | None = None,
        reward_sets: Sequence[str] = (),
        score_imagination: bool = False,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if eval_freq < 1:
            raise ValueError(f"eval_freq must be a positive number of episodes, got {eval_freq}")
        missing = [name for name in (*reward_sets, *(("train", "test") if score_imagination else ())) if name not in goal_sets]
        if missing:
            raise ValueError(f"goal sets {missing} are needed but goal_sets has only {list(goal_sets)}")
        self.env_fn = env_fn
        self.goal_sets = goal_sets
        self.eval_freq = eval_freq
        self.n_episodes = n_episodes
        self.seed = seed
        self.csv_path = None if csv_path is None else Path(csv_path)
        self.interaction_counter = interaction_counter
        self.adaptation_scenes = list(adaptation_scenes or [])
        self.reward_sets = tuple(reward_sets)
        self.score_imagination = score_imagination
        self.vocabulary: Sequence[str] | None = None
        self.n_training_episodes = 0
        self.history: list[dict[str, float]] = []
        self.clock = TrainingClock()  # training seconds of the run, the stretches before a resume included

    def _init_callback(self) -> None:
        if self.reward_sets:
            self.vocabulary = self.training_env.get_attr("vocabulary", indices=[0])[0]

    def _on_training_start(self) -> None:
        self.clock.start()

    def state_dict(self) -> dict[str, Any]:
        """The episode count, the rows so far and the seconds of training, for a checkpoint."""
        return {
            "n_training_episodes": self.n_training_episodes,
            "history": [dict(row) for row in self.history],
            **self._clock_reading(),
        }

    def _clock_reading(self) -> dict[str, float]:
        seconds, cpu_seconds = self.clock.seconds, self.clock.cpu_seconds
        assert seconds is not None and cpu_seconds is not None  # resumed from a state that always has them
        return {"seconds": seconds, "cpu_seconds": cpu_seconds}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Take back a :meth:`state_dict`; ``csv_path`` is rewritten with its rows, dropping any written after it."""
        self.n_training_episodes = int(state["n_training_episodes"])
        self.history = [dict(row) for row in state["history"]]
        # cpu_seconds is absent in checkpoints written before it
        self.clock.resume_from(float(state["seconds"]), float(state.get("cpu_seconds", 0.0)))
        if self.csv_path is not None:
            self.csv_path.unlink(missing_ok=True)
            for row in self.history:
                append_csv_row(self.csv_path, row)

    def _on_step(self) -> bool:
        n_done = int(np.sum(self.locals["dones"]))
        before = self.n_training_episodes
        self.n_training_episodes += n_done
        if n_done and self.n_training_episodes // self.eval_freq > before // self.eval_freq:
            self.evaluate()
        return True

    def evaluate(self) -> dict[str, float]:
        """Run one evaluation now, log it and return its row."""
        imagined = None
        if self.score_imagination:
            imagined = GoalRepertoire.of(self.model).imagined_goals
        evaluation = evaluate_agent(
            self.model,
            self.env_fn,
            self.goal_sets,
            self.n_episodes,
            seed=self.seed,
            adaptation_scenes=self.adaptation_scenes,
            reward_sets=self.reward_sets,
            vocabulary=self.vocabulary,
            imagined_goals=imagined,
        )
        row = {
            "episodes": float(self.n_training_episodes),
            "timesteps": float(self.num_timesteps),
            **self._clock_reading(),
        }
        row.update(evaluation.row())
        if self.interaction_counter is not None:
            row.update({f"ic_{name}": float(count) for name, count in self.interaction_counter.counts().items()})
            row["ic_n_episodes"] = float(self.interaction_counter.n_episodes)
        for name, value in row.items():
            if name not in ("episodes", "timesteps", "seconds", "cpu_seconds"):
                self.logger.record(f"eval/{name}", value)
        # Written now, as SB3's EvalCallback does: each evaluation is its own point in progress.csv and tensorboard.
        self.logger.dump(self.num_timesteps)
        self.history.append(row)
        if self.csv_path is not None:
            append_csv_row(self.csv_path, row)
        if self.verbose >= 1:
            shown = ", ".join(
                f"{k} {v:.2f}" for k, v in row.items() if k.startswith(("sr_", "ic_", "water", "food", "reward_f1"))
            )
            print(f"eval at {self.n_training_episodes} episodes: {shown}")
        return row
