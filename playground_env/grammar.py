"""The Playground's language: sentences, the train/test split, the vocabulary, and when a sentence holds.

The paper, Supp. Section 7 and Table 1; docs/environment.md, "Language". Sentences are lower case, single-spaced, one token
per word (``living_thing`` is one word). The truth of a sentence is read from a 240-value state
``s_T = [o_T, o_T - o_0]`` alone, so the same code serves the social partner's descriptions, the
env's reward and ``compute_reward`` on batches of relabelled goals.
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import numpy as np

from playground_env.objects import (
    BODY_FEATURES,
    CATEGORIES,
    COLOURS,
    FURNITURE,
    GROWN_THRESHOLD,
    HELD_INDEX,
    LIVING_THINGS,
    N_TYPES,
    OBJECT_FEATURES,
    OBJECT_TYPES,
    OBS_FEATURES,
    PLANTS,
    POSITION_SLICE,
    RGB_SLICE,
    SIZE_INDEX,
    STATE_FEATURES,
    SUPPLIES,
    TYPE_SLICE,
    TYPE_TO_ID,
    colour_of_rgb,
    names_of,
)

PREDICATES = ("go", "grasp", "grow")
ZONES = ("left", "right", "top", "bottom", "top left", "top right", "bottom left", "bottom right", "center")
QUANTIFIERS = (*COLOURS, "any")
MAX_SENTENCE_LENGTH = 4
PAD_ID = 0
PAD_TOKEN = "<pad>"

_GROWABLE_NOUNS = (*LIVING_THINGS, "living_thing", "animal", "plant")
_ATTEMPTED_NOUNS = (*FURNITURE, *SUPPLIES, "furniture", "supply")


def _object_sentences(predicate: str, nouns: tuple[str, ...]) -> list[str]:
    """``<predicate> <colour|any> <noun>`` for every noun, and ``<predicate> any <colour> thing``."""
    sentences = [f"{predicate} {q} {noun}" for q, noun in itertools.product(QUANTIFIERS, nouns)]
    return sentences + [f"{predicate} any {colour} thing" for colour in COLOURS]


def is_test_sentence(sentence: str) -> bool:
    """The split rule: a test sentence contains one of the held-out compounds (the paper, Table 1)."""
    held_out = ["red tree", "green dog", "blue door", "flower"]
    for q in QUANTIFIERS:
        held_out += [f"grasp {q} animal", f"grasp {q} fly"]
        held_out += [f"grow {q} {plant}" for plant in (*PLANTS, "plant", "living_thing")]
    return any(part in sentence for part in held_out)


_ACHIEVABLE = [f"go {zone}" for zone in ZONES]
_ACHIEVABLE += _object_sentences("grasp", (*OBJECT_TYPES, *CATEGORIES))
_ACHIEVABLE += _object_sentences("grow", _GROWABLE_NOUNS)

TRAIN_GOALS: tuple[str, ...] = tuple(sorted(s for s in _ACHIEVABLE if not is_test_sentence(s)))
TEST_GOALS: tuple[str, ...] = tuple(sorted(s for s in _ACHIEVABLE if is_test_sentence(s)))
EXTRA_DESCRIPTIONS: tuple[str, ...] = tuple(sorted(_object_sentences("attempted grow", _ATTEMPTED_NOUNS)))
ALL_SENTENCES: tuple[str, ...] = tuple(sorted((*TRAIN_GOALS, *TEST_GOALS, *EXTRA_DESCRIPTIONS)))

# The paper's test families (Table 1), each asking for another kind of generalisation.
TEST_FAMILY_NAMES = ("T1", "T2", "T3", "T4", "T5")
_T1 = ("grasp red tree", "grasp blue door", "grasp green dog", "grow green dog")


def family_of(test_goal: str) -> str:
    """The paper's family (Table 1) of a test goal.

    T1: a known colour and a known type never heard together; T2: ``flower``, a word never heard;
    T3: ``grasp <q> animal``; T4: ``grasp <q> fly``; T5: growing plants (``flower`` goals are T2 only).
    """
    if test_goal not in _TEST_SET:
        raise ValueError(f"{test_goal!r} is not a test goal of the Playground; the families split TEST_GOALS")
    words = test_goal.split()
    if "flower" in words:
        return "T2"
    if test_goal in _T1:
        return "T1"
    if words[0] == "grasp":
        return "T3" if words[-1] == "animal" else "T4"
    return "T5"


_TEST_SET = frozenset(TEST_GOALS)
TEST_FAMILIES: dict[str, tuple[str, ...]] = {
    name: tuple(goal for goal in TEST_GOALS if family_of(goal) == name) for name in TEST_FAMILY_NAMES
}

# Every word of train and test (``flower`` included though never uttered), id 0 reserved for padding.
VOCABULARY: tuple[str, ...] = (PAD_TOKEN, *sorted({w for s in TRAIN_GOALS + TEST_GOALS for w in s.split()}))
WORD_TO_ID: dict[str, int] = {word: i for i, word in enumerate(VOCABULARY)}
VOCABULARY_SIZE = len(VOCABULARY)


# ---------------------------------------------------------------------------------------------------
# Sentences <-> word ids
# ---------------------------------------------------------------------------------------------------
def validate_goal(goal: object) -> str:
    """Return ``goal`` if it is a sentence of known words, at most four of them; else raise ValueError.

    The empty string is the empty goal.
    """
    if not isinstance(goal, str):
        raise ValueError(f"a goal must be a string, got {goal!r} of type {type(goal).__name__}")
    words = goal.split()
    if " ".join(words) != goal:
        raise ValueError(f"goal {goal!r} must be lower case words separated by single spaces")
    if len(words) > MAX_SENTENCE_LENGTH:
        raise ValueError(f"goal {goal!r} has {len(words)} words; at most {MAX_SENTENCE_LENGTH} are allowed")
    for word in words:
        if word not in WORD_TO_ID or word == PAD_TOKEN:
            raise ValueError(f"unknown word {word!r} in goal {goal!r}; known words: {', '.join(VOCABULARY[1:])}")
    return goal


def encode_goal(goal: str) -> np.ndarray:
    """Word ids of a goal, padded with :data:`PAD_ID` at the end: shape (MAX_SENTENCE_LENGTH,), int64."""
    ids = np.full(MAX_SENTENCE_LENGTH, PAD_ID, dtype=np.int64)
    words = validate_goal(goal).split()
    ids[: len(words)] = [WORD_TO_ID[w] for w in words]
    return ids


def decode_goal(ids: np.ndarray) -> str:
    """The sentence of a (MAX_SENTENCE_LENGTH,) id vector; padding ids are dropped."""
    ids = np.asarray(ids)
    if ids.shape != (MAX_SENTENCE_LENGTH,):
        raise ValueError(f"goal ids must have shape ({MAX_SENTENCE_LENGTH},), got {ids.shape}")
    if ids.min() < 0 or ids.max() >= VOCABULARY_SIZE:
        raise ValueError(f"goal ids {ids.tolist()} are outside [0, {VOCABULARY_SIZE})")
    return " ".join(VOCABULARY[i] for i in ids if i != PAD_ID)


class GoalWords(NamedTuple):
    """What the social partner reads in a goal: the words that constrain the scene."""

    predicate: str | None
    colour: str | None
    noun: str | None  # an object type, a category, or None ("thing" or no noun)


def parse_goal(goal: str) -> GoalWords:
    """The predicate, colour and noun of a goal (the first of each kind of word; None when absent)."""
    words = validate_goal(goal).split()
    predicate = next((w for w in words[:1] if w in PREDICATES), None)
    colour = next((w for w in words if w in COLOURS), None)
    noun = next((w for w in words if w in TYPE_TO_ID or w in CATEGORIES), None)
    return GoalWords(predicate, colour, noun)


# ---------------------------------------------------------------------------------------------------
# The oracle: when a sentence holds, from the 240-value state
# ---------------------------------------------------------------------------------------------------
_ZONE_ID = {zone: i for i, zone in enumerate(ZONES)}
_GO, _GRASP, _GROW, _ATTEMPTED, _NEVER = range(5)
_PREDICATE_CODE = {"go": _GO, "grasp": _GRASP, "grow": _GROW, "attempted grow": _ATTEMPTED}
_SENTENCE_INDEX = {s: i for i, s in enumerate(ALL_SENTENCES)}
NEVER_TRUE = len(ALL_SENTENCES)  # sentence index of anything the grammar cannot produce


def _compile(sentence: str) -> tuple[int, int, int, np.ndarray]:
    """A sentence as (predicate code, zone id, colour id or -1 for any, admissible types (N_TYPES,))."""
    types = np.zeros(N_TYPES, dtype=bool)
    if sentence.startswith("go "):
        return _GO, _ZONE_ID[sentence[3:]], -1, types
    *predicate_words, quantifier, noun = sentence.split()
    if predicate_words[-1] == "any":  # "<predicate> any <colour> thing"
        predicate_words = predicate_words[:-1]
    members = OBJECT_TYPES if noun == "thing" else CATEGORIES.get(noun, (noun,))
    types[[TYPE_TO_ID[t] for t in members]] = True
    colour = COLOURS.index(quantifier) if quantifier in COLOURS else -1
    return _PREDICATE_CODE[" ".join(predicate_words)], 0, colour, types


# One row per sentence of ALL_SENTENCES, plus a last row (NEVER_TRUE) that no state satisfies.
_compiled = [_compile(s) for s in ALL_SENTENCES] + [(_NEVER, 0, -1, np.zeros(N_TYPES, dtype=bool))]
_PREDICATES = np.array([c[0] for c in _compiled])
_ZONES = np.array([c[1] for c in _compiled])
_COLOURS = np.array([c[2] for c in _compiled])
_TYPES = np.stack([c[3] for c in _compiled])
# Word-id rows of the encodable sentences (train and test), keyed by their base-V integer code.
_ID_CODE_TO_INDEX = {
    int(np.dot(encode_goal(s), VOCABULARY_SIZE ** np.arange(MAX_SENTENCE_LENGTH))): _SENTENCE_INDEX[s]
    for s in TRAIN_GOALS + TEST_GOALS
}


class SceneFacts(NamedTuple):
    """What the oracle needs from a batch of states, per object where it applies."""

    zones: np.ndarray  # (batch, n_zones) bool
    types: np.ndarray  # (batch, n_objects) int
    colours: np.ndarray  # (batch, n_objects) int
    held: np.ndarray  # (batch, n_objects) bool
    grown: np.ndarray  # (batch, n_objects) bool
    attempted: np.ndarray  # (batch, n_objects) bool: furniture in contact with a supply


def scene_facts(states: np.ndarray) -> SceneFacts:
    """Read the oracle's facts from states of shape (batch, 240)."""
    states = np.asarray(states)
    if states.ndim != 2 or states.shape[1] != STATE_FEATURES:
        raise ValueError(f"states must have shape (batch, {STATE_FEATURES}), got {states.shape}")
    n_objects = (OBS_FEATURES - BODY_FEATURES) // OBJECT_FEATURES
    # (batch, 240) -> (batch, n_objects, 39), for o_T and for o_T - o_0
    objects = states[:, BODY_FEATURES:OBS_FEATURES].reshape(-1, n_objects, OBJECT_FEATURES)
    deltas = states[:, OBS_FEATURES + BODY_FEATURES :].reshape(-1, n_objects, OBJECT_FEATURES)
    x, y = states[:, 0], states[:, 1]
    far_left, far_right, far_bottom, far_top = x < -0.25, x > 0.25, y < -0.25, y > 0.25
    # (batch, n_zones), in the order of ZONES
    zones = np.stack(
        [
            x < -0.05,
            x > 0.05,
            y > 0.05,
            y < -0.05,
            far_left & far_top,
            far_right & far_top,
            far_left & far_bottom,
            far_right & far_bottom,
            (np.abs(x) < 0.25) & (np.abs(y) < 0.25),
        ],
        axis=1,
    )
    types = np.argmax(objects[:, :, TYPE_SLICE], axis=2)
    positions = objects[:, :, POSITION_SLICE]
    sizes = objects[:, :, SIZE_INDEX]
    # (batch, n, 1, 2) - (batch, 1, n, 2) -> (batch, n, n)
    distances = np.linalg.norm(positions[:, :, None, :] - positions[:, None, :, :], axis=-1)
    in_contact = distances < (sizes[:, :, None] + sizes[:, None, :]) / 2
    is_supply = np.isin(types, [TYPE_TO_ID[s] for s in SUPPLIES])
    is_furniture = np.isin(types, [TYPE_TO_ID[f] for f in FURNITURE])
    return SceneFacts(
        zones=zones,
        types=types,
        colours=colour_of_rgb(objects[:, :, RGB_SLICE]),
        held=objects[:, :, HELD_INDEX] > 0,
        grown=deltas[:, :, SIZE_INDEX] > GROWN_THRESHOLD,
        attempted=is_furniture & np.any(in_contact & is_supply[:, None, :], axis=2),
    )


def sentence_index(sentences: list[str] | tuple[str, ...]) -> np.ndarray:
    """Index of each sentence in :data:`ALL_SENTENCES`; :data:`NEVER_TRUE` for any other string."""
    return np.array([_SENTENCE_INDEX.get(s, NEVER_TRUE) for s in sentences], dtype=np.int64)


def goal_ids_index(goal_ids: np.ndarray) -> np.ndarray:
    """Index in :data:`ALL_SENTENCES` of word-id rows (batch, 4); :data:`NEVER_TRUE` for the rest."""
    raw = np.asarray(goal_ids)
    if raw.ndim != 2 or raw.shape[1] != MAX_SENTENCE_LENGTH:
        raise ValueError(f"goal ids must have shape (batch, {MAX_SENTENCE_LENGTH}), got {raw.shape}")
    if raw.dtype.kind == "f" and not np.array_equal(raw, np.round(raw)):
        raise ValueError("goal ids must be whole numbers (word ids); got fractional values")
    goal_ids = raw.astype(np.int64)
    if goal_ids.size and (goal_ids.min() < 0 or goal_ids.max() >= VOCABULARY_SIZE):
        # Out-of-range ids would alias real sentences through the base-V code below.
        raise ValueError(
            f"goal ids must lie in [0, {VOCABULARY_SIZE}) (the vocabulary), got values in [{goal_ids.min()}, {goal_ids.max()}]"
        )
    codes = goal_ids @ (VOCABULARY_SIZE ** np.arange(MAX_SENTENCE_LENGTH))
    unique, inverse = np.unique(codes, return_inverse=True)
    return np.array([_ID_CODE_TO_INDEX.get(int(c), NEVER_TRUE) for c in unique], dtype=np.int64)[inverse]


def holds_index(states: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Whether sentence ``ALL_SENTENCES[index[i]]`` is true of ``states[i]``: (batch,) bool."""
    facts = scene_facts(states)
    index = np.asarray(index, dtype=np.int64)
    if index.shape != (len(facts.types),):
        raise ValueError(f"got {len(facts.types)} states but sentence indices of shape {index.shape}")
    predicate, colour = _PREDICATES[index][:, None], _COLOURS[index][:, None]
    rows = np.arange(len(index))
    # (batch, n_objects): the object is of an admissible type and colour
    matches = _TYPES[index[:, None], facts.types] & ((colour < 0) | (colour == facts.colours))
    flags = np.select(
        [predicate == _GRASP, predicate == _GROW, predicate == _ATTEMPTED],
        [facts.held, facts.grown, facts.attempted],
        default=False,
    )
    object_true = np.any(matches & flags, axis=1)
    return np.where(predicate[:, 0] == _GO, facts.zones[rows, _ZONES[index]], object_true)


def holds_one(state: np.ndarray, index: int) -> bool:
    """Whether sentence ``ALL_SENTENCES[index]`` is true of one 240-value state: the env's per-step test.

    Same semantics as :func:`holds_index` (and the same float32 comparisons, since NumPy compares a
    float32 scalar with a Python float in float32), without the fixed cost of the batched path.
    """
    predicate = _PREDICATES[index]
    if predicate == _NEVER:
        return False
    if predicate == _ATTEMPTED:  # needs pairwise contacts: use the batched path
        return bool(holds_index(np.asarray(state)[None], np.array([index]))[0])
    x, y = state[0], state[1]
    if predicate == _GO:
        zone = ZONES[_ZONES[index]]
        return {
            "left": x < -0.05,
            "right": x > 0.05,
            "top": y > 0.05,
            "bottom": y < -0.05,
            "top left": x < -0.25 and y > 0.25,
            "top right": x > 0.25 and y > 0.25,
            "bottom left": x < -0.25 and y < -0.25,
            "bottom right": x > 0.25 and y < -0.25,
            "center": abs(x) < 0.25 and abs(y) < 0.25,
        }[zone]
    colour = _COLOURS[index]
    for start in range(BODY_FEATURES, OBS_FEATURES, OBJECT_FEATURES):
        obj = state[start : start + OBJECT_FEATURES]
        flag = obj[HELD_INDEX] > 0 if predicate == _GRASP else state[OBS_FEATURES + start + SIZE_INDEX] > GROWN_THRESHOLD
        if flag and _TYPES[index, np.argmax(obj[TYPE_SLICE])] and (colour < 0 or colour_of_rgb(obj[RGB_SLICE]) == colour):
            return True
    return False


def holds(states: np.ndarray, sentences: list[str] | tuple[str, ...]) -> np.ndarray:
    """Whether ``sentences[i]`` is true of ``states[i]``: (batch, 240) and (batch,) -> (batch,) bool.

    A sentence outside train, test and extra (the empty goal, an imagined sentence that the
    grammar cannot produce) is never true.
    """
    return holds_index(states, sentence_index(sentences))


def true_sentences(state: np.ndarray) -> list[str]:
    """Every sentence of train, test and extra that holds in one 240-value state, sorted."""
    facts = scene_facts(np.asarray(state)[None])
    true = {f"go {zone}" for zone, inside in zip(ZONES, facts.zones[0], strict=True) if inside}
    for predicate, flags in (("grasp", facts.held[0]), ("grow", facts.grown[0]), ("attempted grow", facts.attempted[0])):
        for type_id, colour_id, flag in zip(facts.types[0], facts.colours[0], flags, strict=True):
            if flag:
                colour = COLOURS[colour_id]
                for name in names_of(OBJECT_TYPES[type_id]):
                    true |= {f"{predicate} {colour} {name}", f"{predicate} any {name}"}
                true.add(f"{predicate} any {colour} thing")
    return sorted(true & _SENTENCE_SET)


_SENTENCE_SET = frozenset(ALL_SENTENCES)
