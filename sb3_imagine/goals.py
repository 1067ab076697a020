"""The goals of an agent and what it hears of them: the goal repertoire and the social partner's feedback.

The paper, Section 3.2 and Algorithm 1. :class:`GoalRepertoire` holds the goals heard from the social partner
(G_known), those imagined from them (G_imagined, :mod:`sb3_imagine.imagination`) and the episode count, which the
goal generator (:mod:`sb3_imagine.goal_choice`) draws from; :func:`read_feedback` is the one place where the
partner's words at the end of an episode are read, by the repertoire's keeper
(:class:`~sb3_imagine.callbacks.LearnedRewardCallback`) and by the replay buffer alike.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any, NamedTuple

FAMILIES = ("go", "grasp", "grow")
"""The goal families: a goal sentence's first word, its predicate."""
OTHER = "other"  # sentences of no family (random imagination makes some)


def family_of(goal: str) -> str:
    """The family of a goal sentence: its first word if that is a predicate, else ``"other"``."""
    first = goal.split(" ", 1)[0]
    return first if first in FAMILIES else OTHER


class Feedback(NamedTuple):
    """What the social partner said at the end of one episode, as an agent reads it."""

    present: bool  # whether the partner spoke at all
    positives: list[str]  # the sentences it said hold in the final state
    negatives: list[str] | None  # the sentences it named as false; None when it names none (the exhaustive partner)


def read_feedback(info: Mapping[str, Any]) -> Feedback:
    """The social partner's feedback in the last ``info`` of an episode.

    ``info["descriptions"]`` holds the sentences true of the final state, ``info["sp_present"]`` says
    whether the partner spoke (True when absent), and ``info["negative_descriptions"]``, present only
    with a partner that names negatives, the false ones. A silent partner says nothing, whatever the
    info holds. The agent reads nothing else of the info (never the reward, ``is_success`` or
    ``oracle_descriptions``): the repertoire, the reward memory and the replay buffer all read this.
    """
    if not info.get("sp_present", True):
        return Feedback(False, [], None)
    negatives = info.get("negative_descriptions")
    return Feedback(True, list(info.get("descriptions", [])), None if negatives is None else list(negatives))


class GoalRepertoire:
    """The goals an agent knows and imagines, and the episodes it has lived: G_known, G_imagined and a count.

    The paper, Section 3.2: every sentence the social partner utters becomes a known goal, in the order
    first heard; imagination (:class:`~sb3_imagine.imagination.GoalImagination`) adds imagined goals; the goal
    generator (:class:`~sb3_imagine.goal_choice.GoalChooser`) draws each episode's goal from them.
    ``LearnedRewardCallback`` keeps one; evaluation reads the one kept on a model (:meth:`of`).

    :param allowed_goals: if given, only these sentences can become known goals (e.g. the 9 ``go`` goals
        for a sanity check)
    """

    #: The model attribute that keeps the repertoire (as :meth:`to_dict`), so that ``model.save`` / ``load`` keep it.
    ATTRIBUTE = "imagine_state"

    def __init__(self, allowed_goals: Iterable[str] | None = None) -> None:
        if isinstance(allowed_goals, str):
            raise ValueError(f"allowed_goals must be a list of sentences, got the string {allowed_goals!r}; wrap it in a list")
        self.allowed_goals = None if allowed_goals is None else frozenset(allowed_goals)
        self.known_goals: list[str] = []
        self._known_set: set[str] = set()
        self.imagined_goals: list[str] = []
        self.n_episodes = 0

    def allows(self, goal: str) -> bool:
        """Whether ``goal`` may become a known goal."""
        return self.allowed_goals is None or goal in self.allowed_goals

    def hear(self, sentences: Iterable[str]) -> list[str]:
        """Add the sentences heard that are new (and allowed) to the known goals; returns them, in order."""
        new = [goal for goal in dict.fromkeys(sentences) if goal not in self._known_set and self.allows(goal)]
        self.known_goals += new
        self._known_set.update(new)
        return new

    def to_dict(self) -> dict[str, Any]:
        """The repertoire as plain data (``known_goals``, ``imagined_goals``, ``n_episodes``), as a model keeps it."""
        return {
            "known_goals": list(self.known_goals),
            "imagined_goals": list(self.imagined_goals),
            "n_episodes": self.n_episodes,
        }

    def load_dict(self, state: Mapping[str, Any]) -> None:
        """Take back a :meth:`to_dict` (``allowed_goals`` stays this repertoire's)."""
        self.known_goals = list(state["known_goals"])
        self._known_set = set(self.known_goals)
        self.imagined_goals = list(state["imagined_goals"])
        self.n_episodes = int(state["n_episodes"])

    @classmethod
    def of(cls, model: object) -> GoalRepertoire:
        """The repertoire kept on ``model`` (an empty one if it keeps none, e.g. a model trained without imagination)."""
        repertoire = cls()
        saved = getattr(model, cls.ATTRIBUTE, None)
        if saved:
            repertoire.load_dict(saved)
        return repertoire

    def __repr__(self) -> str:
        return (
            f"GoalRepertoire({len(self.known_goals)} known, {len(self.imagined_goals)} imagined, {self.n_episodes} episodes)"
        )


__all__ = ["FAMILIES", "OTHER", "Feedback", "GoalRepertoire", "family_of", "read_feedback"]
