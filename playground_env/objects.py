"""The Playground catalogue: object types, categories, colours and the feature layout.

Objects are data: a :class:`SceneObject` is a record, and every behaviour that differs between
objects is keyed on its category (see ``physics.py`` for growth).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ANIMALS = ("dog", "cat", "chameleon", "human", "fly", "parrot", "mouse", "lion", "pig", "cow")
PLANTS = ("cactus", "carnivorous", "flower", "tree", "bush", "grass", "algae", "tea", "rose", "bonsai")
FURNITURE = ("door", "chair", "desk", "lamp", "table", "cupboard", "sink", "window", "sofa", "carpet")
SUPPLIES = ("water", "food")

# The observation's one-hot order (fixed): animals, plants, furniture, supplies.
OBJECT_TYPES = ANIMALS + PLANTS + FURNITURE + SUPPLIES
TYPE_TO_ID = {name: i for i, name in enumerate(OBJECT_TYPES)}
N_TYPES = len(OBJECT_TYPES)

LIVING_THINGS = ANIMALS + PLANTS
CATEGORIES: dict[str, tuple[str, ...]] = {
    "animal": ANIMALS,
    "plant": PLANTS,
    "furniture": FURNITURE,
    "supply": SUPPLIES,
    "living_thing": LIVING_THINGS,
}
COLOURS = ("red", "blue", "green")

# Two shade boxes (light, dark) per colour: (low, high) RGB corners (the paper, Supp. Section 7).
SHADE_BOXES: dict[str, tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...]] = {
    "red": (((0.9, 0.4, 0.35), (1.0, 0.6, 0.65)), ((0.5, 0.0, 0.0), (0.7, 0.1, 0.1))),
    "blue": (((0.3, 0.7, 0.9), (0.5, 0.8, 1.0)), ((0.0, 0.0, 0.8), (0.2, 0.2, 0.9))),
    "green": (((0.4, 0.8, 0.4), (0.6, 1.0, 0.5)), ((0.0, 0.4, 0.0), (0.1, 0.6, 0.1))),
}


_EXCLUSIVE_CATEGORY = {t: c for c in ("animal", "plant", "furniture", "supply") for t in CATEGORIES[c]}


def category_of(object_type: str) -> str:
    """The exclusive category of a type: ``animal``, ``plant``, ``furniture`` or ``supply``."""
    if object_type not in _EXCLUSIVE_CATEGORY:
        raise ValueError(f"unknown object type {object_type!r}; known types: {', '.join(OBJECT_TYPES)}")
    return _EXCLUSIVE_CATEGORY[object_type]


def names_of(object_type: str) -> tuple[str, ...]:
    """Every noun that designates this type: the type itself and each category containing it."""
    category_of(object_type)  # validates
    return (object_type, *(name for name, members in CATEGORIES.items() if object_type in members))


def colour_of_rgb(rgb: np.ndarray) -> np.ndarray:
    """Colour attribute ids (index into :data:`COLOURS`) of RGB codes, shape (..., 3) -> (...).

    The six shade boxes are separated by their dominant channel (light red: r >= 0.9 > g, b; light
    blue: b >= 0.9 > g; light green: g >= 0.8 > r, b; each dark shade has one channel far above the
    others), so the attribute is recoverable from the observation alone.
    """
    return _CHANNEL_TO_COLOUR[np.argmax(rgb, axis=-1)]


# Dominant channel (r, g, b) -> index in COLOURS (red, blue, green).
_CHANNEL_TO_COLOUR = np.array([COLOURS.index("red"), COLOURS.index("green"), COLOURS.index("blue")])


# ---------------------------------------------------------------------------------------------------
# World constants (the paper, Supp. Section 7; docs/environment.md)
# ---------------------------------------------------------------------------------------------------
N_OBJECTS = 3
AGENT_SIZE = 0.05
AGENT_BOUND = 1.2
OBJECT_BOUND = 1.0  # objects are placed in [-1, 1]^2; a carried one follows the agent up to AGENT_BOUND
MIN_OBJECT_SIZE = 0.2
MAX_OBJECT_SIZE = 0.3
MIN_INITIAL_DISTANCE = 0.3
GROWTH = 0.04
MAX_GROWN_SIZE = 0.34
GROWN_THRESHOLD = 0.001
MOVE_SCALE = 0.15
EPISODE_LENGTH = 50

# ---------------------------------------------------------------------------------------------------
# Feature layout (docs/environment.md, "Observations"). o_t = body (3) + N_OBJECTS x 39; s_t = [o_t, o_t - o_0].
# ---------------------------------------------------------------------------------------------------
BODY_FEATURES = 3  # agent x, agent y, gripper (+1 closed, -1 open)
TYPE_SLICE = slice(0, N_TYPES)  # type one-hot
POSITION_SLICE = slice(N_TYPES, N_TYPES + 2)  # x, y
SIZE_INDEX = N_TYPES + 2
RGB_SLICE = slice(N_TYPES + 3, N_TYPES + 6)
HELD_INDEX = N_TYPES + 6  # +1 held, -1 not held
OBJECT_FEATURES = N_TYPES + 7  # 39
OBS_FEATURES = BODY_FEATURES + N_OBJECTS * OBJECT_FEATURES  # 120
STATE_FEATURES = 2 * OBS_FEATURES  # 240
# What one object slot of a modular network reads: [body, delta body, object_i, delta object_i].
OBJECT_INPUT_FEATURES = 2 * (BODY_FEATURES + OBJECT_FEATURES)  # 84
# The layout as plain numbers, what the env tells an agent (``PlaygroundEnv.state_layout``): o_t is ``body_features``
# values then ``n_objects`` blocks of ``object_features``; inside a block the centre (x, y) starts at
# ``position_offset`` and the diameter sits at ``size_offset``.
STATE_LAYOUT: dict[str, int] = {
    "body_features": BODY_FEATURES,
    "n_objects": N_OBJECTS,
    "object_features": OBJECT_FEATURES,
    "position_offset": POSITION_SLICE.start,  # 32, after the type one-hot
    "size_offset": SIZE_INDEX,  # 34
}


def object_slice(index: int) -> slice:
    """Where object ``index`` lives in o_t (add :data:`OBS_FEATURES` for its change since reset)."""
    start = BODY_FEATURES + index * OBJECT_FEATURES
    return slice(start, start + OBJECT_FEATURES)


def _episode_constant_features() -> tuple[int, ...]:
    # An object's type and colour never change: in o_t they keep their reset values, in o_t - o_0 they are 0.
    per_object = [*range(TYPE_SLICE.start, TYPE_SLICE.stop), *range(RGB_SLICE.start, RGB_SLICE.stop)]
    in_obs = [object_slice(i).start + offset for i in range(N_OBJECTS) for offset in per_object]
    return tuple(in_obs + [OBS_FEATURES + index for index in in_obs])


# Indices of s_t that hold the same value at every step of an episode (210 of 240): a replay buffer may
# store them once per episode.
EPISODE_CONSTANT_FEATURES = _episode_constant_features()


@dataclass
class SceneObject:
    """One object of a scene: what it is and where it is.

    :param object_type: one of :data:`OBJECT_TYPES`
    :param colour: one of :data:`COLOURS`
    :param rgb: its precise colour, drawn from one of the colour's shade boxes
    :param position: centre (x, y), inside [-1, 1]^2
    :param size: diameter
    :param held: whether the agent holds it
    """

    object_type: str
    colour: str
    rgb: np.ndarray
    position: np.ndarray
    size: float
    held: bool = False

    @property
    def category(self) -> str:
        return category_of(self.object_type)

    @property
    def names(self) -> tuple[str, ...]:
        return names_of(self.object_type)

    def features(self) -> np.ndarray:
        """Its 39 observation features: type one-hot, x, y, size, r, g, b, held."""
        out = np.zeros(OBJECT_FEATURES)
        out[TYPE_TO_ID[self.object_type]] = 1.0
        out[POSITION_SLICE] = self.position
        out[SIZE_INDEX] = self.size
        out[RGB_SLICE] = self.rgb
        out[HELD_INDEX] = 1.0 if self.held else -1.0
        return out


def sample_rgb(colour: str, rng: np.random.Generator) -> np.ndarray:
    """An RGB code of ``colour``: a shade box (light or dark) uniformly, then a point in it."""
    shade = int(rng.integers(2))  # 0 light, 1 dark
    low, high = SHADE_BOXES[colour][shade]
    rgb = rng.uniform(low, high)
    if colour == "red" and shade == 0:
        # The reference's light red keeps blue close to green (pinkish reds).
        rgb[2] = rgb[1] + rng.uniform(-0.05, 0.05)
    return rgb


def sample_object_type(rng: np.random.Generator, category: str | None = None) -> str:
    """A type inside ``category``; with none, a category uniformly among the five, then a type."""
    if category is None:
        category = tuple(CATEGORIES)[int(rng.integers(len(CATEGORIES)))]
    members = CATEGORIES[category]
    return members[int(rng.integers(len(members)))]


def sample_object(
    rng: np.random.Generator,
    object_type: str | None = None,
    colour: str | None = None,
    category: str | None = None,
) -> SceneObject:
    """A procedurally generated object; unconstrained attributes are random (position set later)."""
    if object_type is None:
        object_type = sample_object_type(rng, category)
    if colour is None:
        colour = COLOURS[int(rng.integers(len(COLOURS)))]
    return SceneObject(
        object_type=object_type,
        colour=colour,
        rgb=sample_rgb(colour, rng),
        position=np.zeros(2),
        size=float(rng.uniform(MIN_OBJECT_SIZE, MAX_OBJECT_SIZE)),
    )


def place_objects(objects: list[SceneObject], rng: np.random.Generator) -> None:
    """Draw positions uniformly in [-1, 1]^2, each resampled until it is far enough from the others."""
    placed: list[np.ndarray] = []
    for obj in objects:
        while True:
            position = rng.uniform(-OBJECT_BOUND, OBJECT_BOUND, size=2)
            if all(np.linalg.norm(position - other) >= MIN_INITIAL_DISTANCE for other in placed):
                break
        obj.position = position
        placed.append(position)


def observe(agent_position: np.ndarray, gripper_closed: bool, objects: list[SceneObject]) -> np.ndarray:
    """o_t, shape (120,): the body (x, y, gripper +1 closed / -1 open), then each object's 39 features."""
    body = [agent_position[0], agent_position[1], 1.0 if gripper_closed else -1.0]
    return np.concatenate([body, *(obj.features() for obj in objects)])
