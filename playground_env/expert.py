"""A scripted expert: from the observation and the goal sentence, the action that achieves the goal.

Plain numpy, reading only what an agent sees (the 240-value state and the goal). In a scene the
social partner organised for the goal it succeeds within 50 steps: it goes to a zone; or walks onto
the right object and closes the gripper; or fetches the right supply and carries it onto the right
living thing. It is the env's strongest test and a baseline for learned policies.
"""

from __future__ import annotations

import numpy as np

from playground_env.grammar import decode_goal, parse_goal
from playground_env.objects import (
    BODY_FEATURES,
    CATEGORIES,
    COLOURS,
    HELD_INDEX,
    MOVE_SCALE,
    N_OBJECTS,
    OBJECT_FEATURES,
    OBJECT_TYPES,
    POSITION_SLICE,
    RGB_SLICE,
    SIZE_INDEX,
    TYPE_SLICE,
    category_of,
    colour_of_rgb,
)

# Where the expert stands for each go goal: well inside the zone, away from every boundary.
ZONE_TARGETS = {
    "left": (-0.6, 0.0),
    "right": (0.6, 0.0),
    "top": (0.0, 0.6),
    "bottom": (0.0, -0.6),
    "top left": (-0.6, 0.6),
    "top right": (0.6, 0.6),
    "bottom left": (-0.6, -0.6),
    "bottom right": (0.6, -0.6),
    "center": (0.0, 0.0),
}


class ExpertPolicy:
    """The expert behind a ``predict`` like SB3's, on a batch of Playground observations (their ``observation`` and
    ``desired_goal`` word ids), so that whatever plays a model plays the expert (e.g. ``sb3_imagine.play``)."""

    def predict(self, observation: dict[str, np.ndarray], deterministic: bool = True) -> tuple[np.ndarray, None]:
        goals = [decode_goal(ids) for ids in observation["desired_goal"]]
        states = observation["observation"]
        return np.stack([expert_action(state, goal) for state, goal in zip(states, goals, strict=True)]), None


def expert_action(state: np.ndarray, goal: str) -> np.ndarray:
    """The expert's action (3,) for a 240-value (or 120-value) state and a goal sentence.

    Goals it cannot act on (the empty goal, a sentence naming no object present) give a still,
    open-handed action.
    """
    state = np.asarray(state, dtype=np.float64)
    position = state[:2]
    if goal.startswith("go "):
        # An imagined sentence such as "go bottom center" names no zone: nothing to act on.
        if goal[3:] not in ZONE_TARGETS:
            return _still()
        return _move_towards(position, np.array(ZONE_TARGETS[goal[3:]]), close=False)
    predicate, colour, noun = parse_goal(goal) if goal else (None, None, None)
    objects = _read_objects(state)
    if predicate == "grasp":
        target = _find(objects, colour, noun)
        if target is None:
            return _still()
        return _fetch(position, objects, target)
    if predicate == "grow":
        pair = _grow_pair(objects, colour, noun)
        if pair is None:
            return _still()
        living, supply = pair
        if not objects[supply]["held"]:
            return _fetch(position, objects, supply)
        return _move_towards(position, objects[living]["position"], close=True)
    return _still()


def _still() -> np.ndarray:
    """No move, hand open: the action for a goal the expert cannot act on."""
    return np.array([0.0, 0.0, -1.0])


def _read_objects(state: np.ndarray) -> list[dict]:
    objects = []
    for i in range(N_OBJECTS):
        features = state[BODY_FEATURES + i * OBJECT_FEATURES : BODY_FEATURES + (i + 1) * OBJECT_FEATURES]
        object_type = OBJECT_TYPES[int(np.argmax(features[TYPE_SLICE]))]
        objects.append(
            {
                "type": object_type,
                "category": category_of(object_type),
                "colour": COLOURS[int(colour_of_rgb(features[RGB_SLICE]))],
                "position": features[POSITION_SLICE].copy(),
                "size": float(features[SIZE_INDEX]),
                "held": bool(features[HELD_INDEX] > 0),
            }
        )
    return objects


def _designates(obj: dict, colour: str | None, noun: str | None) -> bool:
    if colour is not None and obj["colour"] != colour:
        return False
    return noun is None or obj["type"] == noun or obj["type"] in CATEGORIES.get(noun, ())


def _find(objects: list[dict], colour: str | None, noun: str | None) -> int | None:
    """The object the goal designates, preferring one already held."""
    matching = [i for i, obj in enumerate(objects) if _designates(obj, colour, noun)]
    held = [i for i in matching if objects[i]["held"]]
    return (held + matching)[0] if matching else None


def _grow_pair(objects: list[dict], colour: str | None, noun: str | None) -> tuple[int, int] | None:
    """A living thing the goal designates and a supply that grows it, preferring a supply already held."""
    pairs = []
    for living, obj in enumerate(objects):
        if obj["category"] not in ("animal", "plant") or not _designates(obj, colour, noun):
            continue
        for supply, other in enumerate(objects):
            if other["category"] == "supply" and (obj["category"] == "animal" or other["type"] == "water"):
                pairs.append((living, supply))
    pairs.sort(key=lambda pair: not objects[pair[1]]["held"])
    return pairs[0] if pairs else None


def _fetch(position: np.ndarray, objects: list[dict], target: int) -> np.ndarray:
    """Walk onto ``target`` with the gripper open and close it on arrival; drop anything else held first."""
    if objects[target]["held"]:
        return np.array([0.0, 0.0, 1.0])
    if any(obj["held"] for obj in objects):
        return _still()
    action = _move_towards(position, objects[target]["position"], close=False)
    # Close only on arrival at the centre: there the agent touches nothing else, since centres start
    # at least 0.3 apart and touch distance is at most (0.34 + 0.05) / 2.
    if np.linalg.norm(position + MOVE_SCALE * action[:2] - objects[target]["position"]) < 1e-6:
        action[2] = 1.0
    return action


def _move_towards(position: np.ndarray, target: np.ndarray, close: bool) -> np.ndarray:
    step = np.clip((target - position) / MOVE_SCALE, -1.0, 1.0)
    return np.array([step[0], step[1], 1.0 if close else -1.0])
