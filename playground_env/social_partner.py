"""The social partner (SP): it organises the scene for the agent's goal and describes what happened.

The paper, Section 2 and Supp. Sections 7 and 10; docs/environment.md. The SP knows only the train
sentences: test and extra sentences are never uttered, so whatever the agent learns about them it
learns by imagination and generalisation.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from playground_env.grammar import TRAIN_GOALS, parse_goal, true_sentences
from playground_env.objects import (
    CATEGORIES,
    COLOURS,
    N_OBJECTS,
    PLANTS,
    SceneObject,
    category_of,
    place_objects,
    sample_object,
)

SP_MODES = ("exhaustive", "one_pos_one_neg")
_TRAIN_SET = frozenset(TRAIN_GOALS)
# The plants of the behavioural-adaptation scenes: ``flower`` is left out, a word the social partner never says.
ADAPTATION_PLANTS = tuple(plant for plant in PLANTS if plant != "flower")


class Feedback(NamedTuple):
    """What the SP says at the end of an episode."""

    present: bool
    descriptions: list[str]  # true train sentences, sorted
    negatives: list[str]  # false train sentences named as such (``one_pos_one_neg`` mode only)


class SocialPartner:
    """The hard-coded social partner of the Playground.

    :param presence: probability that the SP speaks at the end of an episode (the paper, Supp. Section 10)
    :param mode: ``"exhaustive"`` (every true train sentence: the agent can infer negatives from
        silence) or ``"one_pos_one_neg"`` (one true train sentence and one false one named as a negative)
    :param shuffle_objects: shuffle the scene order instead of the reference's
        (goal object, its supply, random objects), so that a flat policy cannot exploit the slot
    """

    def __init__(self, presence: float = 1.0, mode: str = "exhaustive", shuffle_objects: bool = False) -> None:
        if mode not in SP_MODES:
            raise ValueError(f"unknown social partner mode {mode!r}; choose one of {SP_MODES}")
        self.presence = check_presence(presence)
        self.mode = mode
        self.shuffle_objects = shuffle_objects

    def organise_scene(self, goal: str, rng: np.random.Generator) -> list[SceneObject]:
        """The objects of a scene that makes ``goal`` achievable, positions drawn (the paper, Supp. Section 7).

        ``grow`` goals get an object matching the goal's words and a supply that makes it grow;
        other goals naming an object get that object; ``go`` goals and the empty goal get nothing.
        The remaining slots are random objects.
        """
        objects = self._goal_objects(goal, rng)
        objects += [sample_object(rng) for _ in range(N_OBJECTS - len(objects))]
        if self.shuffle_objects:
            objects = [objects[i] for i in rng.permutation(len(objects))]
        place_objects(objects, rng)
        return objects

    def _goal_objects(self, goal: str, rng: np.random.Generator) -> list[SceneObject]:
        predicate, colour, noun = parse_goal(goal) if goal else (None, None, None)
        if predicate == "grow":
            # With neither a type nor a category named, a random animal or plant.
            target = _matching_object(noun or "living_thing", colour, rng)
            # Water grows every living thing, food only animals. The reference gives water for plant and
            # living_thing goals; we also give it whenever the drawn target is a plant, so that a goal like
            # "grow any red thing" is always achievable.
            needs_water = noun in PLANTS or noun in ("plant", "living_thing") or target.category == "plant"
            supply = sample_object(rng, object_type="water") if needs_water else sample_object(rng, category="supply")
            return [target, supply]
        if noun is not None or colour is not None:
            return [_matching_object(noun, colour, rng)]
        return []

    def describe(self, final_state: np.ndarray, rng: np.random.Generator) -> Feedback:
        """The SP's feedback on the final 240-value state of an episode."""
        if rng.random() >= self.presence:
            return Feedback(present=False, descriptions=[], negatives=[])
        true_train = [s for s in true_sentences(final_state) if s in _TRAIN_SET]
        if self.mode == "exhaustive":
            return Feedback(present=True, descriptions=true_train, negatives=[])
        true_set = set(true_train)
        false_train = [s for s in TRAIN_GOALS if s not in true_set]
        positive = [true_train[int(rng.integers(len(true_train)))]] if true_train else []
        negative = [false_train[int(rng.integers(len(false_train)))]]
        return Feedback(present=True, descriptions=positive, negatives=negative)


def custom_scene(scene: object, rng: np.random.Generator) -> list[SceneObject]:
    """Objects named as (type, colour) pairs, e.g. ``[("rose", "red"), ("water", "blue"), ("food", "green")]``.

    Sizes and positions are drawn as for any scene; exactly :data:`N_OBJECTS` objects are needed.
    """
    pairs = list(scene) if isinstance(scene, list | tuple) else None
    if pairs is None or len(pairs) != N_OBJECTS or not all(isinstance(p, list | tuple) and len(p) == 2 for p in pairs):
        raise ValueError(f"a scene must be {N_OBJECTS} (type, colour) pairs, got {scene!r}")
    objects = []
    for object_type, colour in pairs:
        category_of(object_type)  # validates the type
        if colour not in COLOURS:
            raise ValueError(f"unknown colour {colour!r} in scene; choose one of {COLOURS}")
        objects.append(sample_object(rng, object_type=object_type, colour=colour))
    place_objects(objects, rng)
    return objects


def grow_plant_scenes(
    goals: Sequence[str], n_per_goal: int = 1, seed: int = 0, plant_types: Sequence[str] = ADAPTATION_PLANTS
) -> list[tuple[str, list[tuple[str, str]]]]:
    """(goal, scene) pairs for the paper's behavioural-adaptation test (Figure 3b): the target plant, water, then food.

    With both supplies in the scene, does an agent asked to grow a plant bring it water (which makes
    plants grow) rather than food (which does not)? Pass each scene as ``reset(options={"scene": scene})``.
    The target is the goal's last word when it is one of ``plant_types``, otherwise (``plant``,
    ``living_thing``, ``thing``) a random plant type; its colour is the goal's colour word, or
    random for ``any``. The supplies get random colours.

    :param goals: grow goals, e.g. ``TEST_FAMILIES["T5"]``
    :param n_per_goal: scenes per goal
    :param seed: seed of the random draws
    :param plant_types: the plants a target is drawn from (default: every plant but ``flower``)
    """
    rng = np.random.default_rng(seed)
    scenes = []
    for goal in goals:
        words = goal.split()
        if not words or words[0] != "grow":
            raise ValueError(f"behavioural adaptation needs grow goals, got {goal!r}")
        for _ in range(n_per_goal):
            plant = words[-1] if words[-1] in plant_types else str(rng.choice(plant_types))
            colour = next((w for w in words if w in COLOURS), None) or str(rng.choice(COLOURS))
            scene = [(plant, colour), ("water", str(rng.choice(COLOURS))), ("food", str(rng.choice(COLOURS)))]
            scenes.append((goal, scene))
    return scenes


def check_presence(presence: float) -> float:
    """Validate an SP presence probability."""
    if not 0.0 <= presence <= 1.0:
        raise ValueError(f"sp_presence must be a probability in [0, 1], got {presence!r}")
    return float(presence)


def _matching_object(noun: str | None, colour: str | None, rng: np.random.Generator) -> SceneObject:
    """An object designated by ``noun`` (a type, a category, or None for any thing) of ``colour`` (None: any)."""
    if noun is None:
        return sample_object(rng, colour=colour)
    if noun in CATEGORIES:
        return sample_object(rng, colour=colour, category=noun)
    category_of(noun)  # validates the type
    return sample_object(rng, object_type=noun, colour=colour)
