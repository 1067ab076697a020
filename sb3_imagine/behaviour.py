"""What the agent does, beyond success: interesting interactions and behavioural adaptation.

The paper's Supp. Section 8 (exploration: interesting-interaction counts IC over the train,
test and extra sets) and Fig. 3b (behavioural adaptation: does the agent bring water or food to a
plant it was asked to grow). Both are evaluation signals, read from the env's oracle or from the
final state; the agent never learns from them. States are read through a :class:`StateLayout`
that the env gives (``env.state_layout``), never by importing the env.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback

from sb3_imagine.play import run_episode_ends

# A scene option: (object type, colour) pairs, in scene order.
Scene = Sequence[tuple[str, str]]


# ---------------------------------------------------------------------------------------------------
# Interesting-interaction counts (the paper, Supp. Section 8)
# ---------------------------------------------------------------------------------------------------
def interaction_sets(
    train_goals: Iterable[str], test_goals: Iterable[str], extra_descriptions: Iterable[str]
) -> dict[str, frozenset[str]]:
    """The paper's three sets of interesting interactions: ``train``, ``test`` and ``extra``."""
    return {"train": frozenset(train_goals), "test": frozenset(test_goals), "extra": frozenset(extra_descriptions)}


def interaction_counts(episodes: Iterable[Iterable[str]], sets: Mapping[str, Iterable[str]]) -> dict[str, int]:
    """IC: per set, the number of (episode, sentence) pairs where a sentence of the set is true at the end of the episode.

    IC_set = sum over episodes e, sentences i in the set, of delta(i, e) (the paper, Supp. Section 8).
    A sentence counts once per episode; one interaction may make several sentences true (holding a
    red cat makes ``grasp red cat``, ``grasp any animal``, ... true), as in the paper.

    :param episodes: per episode, the sentences true of its final state (the env's ``oracle_descriptions``)
    :param sets: named sets of sentences, e.g. :func:`interaction_sets`
    """
    frozen = {name: frozenset(sentences) for name, sentences in sets.items()}
    counts = dict.fromkeys(frozen, 0)
    for descriptions in episodes:
        true = set(descriptions)
        for name, sentences in frozen.items():
            counts[name] += len(true & sentences)
    return counts


class InteractionCounter:
    """IC over a sliding window of the most recent episodes.

    :param sets: named sets of sentences, e.g. :func:`interaction_sets`
    :param window: episodes in the window (the paper: 600, one epoch)
    """

    def __init__(self, sets: Mapping[str, Iterable[str]], window: int = 600) -> None:
        if window < 1:
            raise ValueError(f"window must be a positive number of episodes, got {window}")
        self.sets = {name: frozenset(sentences) for name, sentences in sets.items()}
        self.window = window
        self.n_total = 0
        # Per episode of the window, its count on each set (in the order of self.sets).
        self._recent: deque[tuple[int, ...]] = deque(maxlen=window)

    def add(self, descriptions: Iterable[str]) -> None:
        """Take in the sentences true at the end of one more episode."""
        true = set(descriptions)
        self._recent.append(tuple(len(true & sentences) for sentences in self.sets.values()))
        self.n_total += 1

    @property
    def n_episodes(self) -> int:
        """Episodes in the window now (fewer than ``window`` early in training)."""
        return len(self._recent)

    def counts(self) -> dict[str, int]:
        """IC of each set over the window: the raw count, as the paper reports it."""
        # (n_episodes, n_sets) -> (n_sets,)
        totals = np.sum(np.array(self._recent, dtype=np.int64).reshape(-1, len(self.sets)), axis=0)
        return {name: int(total) for name, total in zip(self.sets, totals, strict=True)}

    def rates(self) -> dict[str, float]:
        """IC per episode of the window (comparable while the window is not yet full); NaN before any episode."""
        return {name: count / self.n_episodes if self.n_episodes else math.nan for name, count in self.counts().items()}

    def state_dict(self) -> dict[str, Any]:
        """The window's counts and the episode total, for a checkpoint."""
        return {"n_total": self.n_total, "recent": list(self._recent)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Take back a :meth:`state_dict`, in place (a :class:`GoalEvalCallback` may share this counter)."""
        self.n_total = int(state["n_total"])
        self._recent.clear()
        self._recent.extend(tuple(counts) for counts in state["recent"])


def _final_oracle_descriptions(locals_: dict[str, Any]) -> list[list[str]]:
    """The ``oracle_descriptions`` of the episodes that ended at this step of an SB3 rollout."""
    infos, ended = locals_["infos"], np.flatnonzero(locals_["dones"])
    missing = [int(i) for i in ended if "oracle_descriptions" not in infos[i]]
    if missing:
        raise ValueError(
            "the final info of a training episode has no 'oracle_descriptions': interaction counts need an env that "
            "reports the sentences true of the final state (as Playground-v1 does)"
        )
    return [list(infos[i]["oracle_descriptions"]) for i in ended]


class InteractionCountCallback(BaseCallback):
    """Logs the interesting-interaction counts of training episodes (the paper, Supp. Section 8).

    Reads ``info["oracle_descriptions"]`` of every finished training episode: an evaluation
    signal only, the agent never learns from it. Every ``log_freq`` episodes it records, over the
    last ``window`` episodes, ``eval/ic_<set>`` (the raw count, the paper's IC),
    ``eval/ic_<set>_rate`` (count per episode of the window) and ``eval/ic_episodes`` (training
    episodes so far). The counter (``self.counter``) can be handed to :class:`GoalEvalCallback`
    to put the counts in its rows; place this callback before it in the callback list.

    :param train_goals: G_train
    :param test_goals: G_test
    :param extra_descriptions: the extra set (e.g. the Playground's ``attempted grow ...`` sentences)
    :param window: episodes counted (the paper: the last 600)
    :param log_freq: training episodes (all envs together) between two logs
    :param verbose: 1 to print each log
    """

    def __init__(
        self,
        train_goals: Iterable[str],
        test_goals: Iterable[str],
        extra_descriptions: Iterable[str],
        window: int = 600,
        log_freq: int = 600,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if log_freq < 1:
            raise ValueError(f"log_freq must be a positive number of episodes, got {log_freq}")
        self.counter = InteractionCounter(interaction_sets(train_goals, test_goals, extra_descriptions), window)
        self.log_freq = log_freq

    def state_dict(self) -> dict[str, Any]:
        """The counter's state (a checkpoint keeps it: IC over the last ``window`` episodes spans a resume)."""
        return self.counter.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.counter.load_state_dict(state)

    def _on_step(self) -> bool:
        before = self.counter.n_total
        for descriptions in _final_oracle_descriptions(self.locals):
            self.counter.add(descriptions)
        if self.counter.n_total // self.log_freq > before // self.log_freq:
            self.log()
        return True

    def log(self) -> None:
        """Record the current counts in the SB3 logger."""
        rates = self.counter.rates()
        for name, count in self.counter.counts().items():
            self.logger.record(f"eval/ic_{name}", count)
            self.logger.record(f"eval/ic_{name}_rate", rates[name])
        self.logger.record("eval/ic_episodes", self.counter.n_total)
        if self.verbose >= 1:
            shown = ", ".join(f"{name} {count}" for name, count in self.counter.counts().items())
            print(f"IC over the last {self.counter.n_episodes} episodes at {self.counter.n_total}: {shown}")


# ---------------------------------------------------------------------------------------------------
# Behavioural adaptation (paper Fig. 3b)
# ---------------------------------------------------------------------------------------------------
class StateLayout(NamedTuple):
    """Where objects live in a flat state s_t = [o_t, o_t - o_0], as the env says (the Playground's ``state_layout``).

    o_t is ``body_features`` values, then ``n_objects`` blocks of ``object_features``; inside a block,
    the centre (x, y) sits at ``position_offset`` and the diameter at ``size_offset``.
    """

    body_features: int
    n_objects: int
    object_features: int
    position_offset: int
    size_offset: int

    @classmethod
    def of(cls, env: gym.Env) -> StateLayout:
        """The layout an env exposes as its ``state_layout`` attribute (a mapping of the five fields)."""
        layout = getattr(env.unwrapped, "state_layout", None)
        if layout is None:
            raise ValueError(f"{type(env.unwrapped).__name__} has no state_layout attribute; pass a StateLayout instead")
        return cls(**layout)

    def object_start(self, index: int) -> int:
        if not 0 <= index < self.n_objects:
            raise ValueError(f"object index {index} is outside the {self.n_objects} objects of the state")
        return self.body_features + index * self.object_features


def in_contact(states: np.ndarray, first: int, second: int, layout: StateLayout) -> np.ndarray:
    """Whether objects ``first`` and ``second`` touch: centre distance < (size_1 + size_2) / 2, from o_t.

    :param states: (n_states, state_dim) states, or one state
    :return: (n_states,) bool (a scalar bool array for one state)
    """
    states = np.asarray(states)
    a, b = layout.object_start(first), layout.object_start(second)
    p, s = layout.position_offset, layout.size_offset
    distance = np.linalg.norm(states[..., a + p : a + p + 2] - states[..., b + p : b + p + 2], axis=-1)
    return distance < (states[..., a + s] + states[..., b + s]) / 2


def supply_shares(states: np.ndarray, layout: StateLayout, target: int = 0, water: int = 1, food: int = 2) -> dict[str, float]:
    """Shares of final states where water, and food, touch the target (both can); NaN without states.

    :param states: (n_episodes, state_dim) final states
    :param layout: where the objects sit in the states (e.g. ``StateLayout.of(env)``)
    :param target: object index of the target (plant) in the state
    :param water: object index of the water
    :param food: object index of the food
    """
    states = np.asarray(states).reshape(-1, np.asarray(states).shape[-1])
    if len(states) == 0:
        return {"water_share": math.nan, "food_share": math.nan}
    return {
        "water_share": float(np.mean(in_contact(states, target, water, layout))),
        "food_share": float(np.mean(in_contact(states, target, food, layout))),
    }


def behavioural_adaptation(
    model: BaseAlgorithm,
    env_fn: Callable[[], gym.Env],
    scenes: Sequence[tuple[str, Scene]],
    seed: int = 0,
    n_parallel: int = 256,
    layout: StateLayout | None = None,
) -> dict[str, float]:
    """Does the agent bring water or food to a plant it was asked to grow? (paper Fig. 3b)

    One deterministic episode per (goal, scene) pair (reset seed ``seed + i``), with the scene's
    objects in its order: target, water, food (the Playground's ``grow_plant_scenes``). Judged on the final
    state: a supply "was brought" if it ends in contact with the target. Objects are never placed
    in contact at reset (the paper, Supp. Section 7), so a contact at the end is the agent's doing.

    :param layout: where the objects sit in the states (default: the ``state_layout`` of an env of ``env_fn``)
    :return: ``water_share``, ``food_share`` (shares of episodes; both supplies can touch) and
        ``adaptation_sr`` (the oracle's success rate on these episodes)
    """
    if not scenes:
        raise ValueError("behavioural adaptation needs at least one (goal, scene) pair")
    goals = [goal for goal, _ in scenes]
    seeds = [seed + i for i in range(len(scenes))]
    ends = run_episode_ends(model, env_fn, goals, seeds, n_parallel, scenes=[scene for _, scene in scenes])
    states = np.stack([end.observation["observation"] for end in ends])
    if layout is None:
        env = env_fn()
        layout = StateLayout.of(env)
        env.close()
    shares = supply_shares(states, layout)
    shares["adaptation_sr"] = float(np.mean([end.info["is_success"] for end in ends]))
    return shares
