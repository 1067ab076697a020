import json
from pathlib import Path

import numpy as np
import pytest
from scenes import far_objects, make_object, make_state

from playground_env.grammar import (
    ALL_SENTENCES,
    EXTRA_DESCRIPTIONS,
    TEST_FAMILIES,
    TEST_GOALS,
    TRAIN_GOALS,
    VOCABULARY,
    decode_goal,
    encode_goal,
    family_of,
    holds,
    holds_one,
    is_test_sentence,
    sentence_index,
    true_sentences,
    validate_goal,
)
from playground_env.objects import COLOURS, OBJECT_TYPES, place_objects, sample_object

REFERENCE = json.loads((Path(__file__).parent / "data" / "goals.json").read_text())


def test_counts_and_reference_split():
    assert (len(TRAIN_GOALS), len(TEST_GOALS), len(EXTRA_DESCRIPTIONS)) == (191, 64, 59)
    assert list(TRAIN_GOALS) == REFERENCE["train"]
    assert list(TEST_GOALS) == REFERENCE["test"]
    assert list(EXTRA_DESCRIPTIONS) == REFERENCE["extra"]
    families = [sum(s.startswith(p + " ") for s in TRAIN_GOALS) for p in ("go", "grasp", "grow")]
    assert families == [9, 136, 46]
    assert sum("flower" in s for s in TEST_GOALS) == 8
    for sentences in (TRAIN_GOALS, TEST_GOALS, EXTRA_DESCRIPTIONS):
        assert list(sentences) == sorted(set(sentences))
        assert all(s == s.lower() and "  " not in s for s in sentences)


@pytest.mark.parametrize(
    "sentence, is_test",
    [
        ("grasp any tree", False),
        ("grasp any red thing", False),
        ("grasp red tree", True),
        ("grow green dog", True),
        ("grasp blue door", True),
        ("grasp any flower", True),
        ("grasp green animal", True),
        ("grasp any fly", True),
        ("grow red plant", True),
        ("grow any living_thing", True),
        ("grow any animal", False),
        ("grow red cat", False),
        ("grasp red plant", False),
        ("go top left", False),
    ],
)
def test_split_rule(sentence, is_test):
    assert is_test_sentence(sentence) is is_test


def test_the_test_families_split_the_test_goals():
    assert list(TEST_FAMILIES) == ["T1", "T2", "T3", "T4", "T5"]
    assert sorted(g for family in TEST_FAMILIES.values() for g in family) == sorted(TEST_GOALS)
    assert {name: len(goals) for name, goals in TEST_FAMILIES.items()} == {"T1": 4, "T2": 8, "T3": 4, "T4": 4, "T5": 44}
    assert TEST_FAMILIES["T1"] == ("grasp blue door", "grasp green dog", "grasp red tree", "grow green dog")
    assert all("flower" in g.split() for g in TEST_FAMILIES["T2"])
    assert all(g.startswith("grasp") and g.endswith(" animal") for g in TEST_FAMILIES["T3"])
    assert all(g.startswith("grasp") and g.endswith(" fly") for g in TEST_FAMILIES["T4"])
    assert all(g.startswith("grow ") and "flower" not in g for g in TEST_FAMILIES["T5"])
    assert family_of("grow any plant") == "T5" and family_of("grasp blue flower") == "T2"
    with pytest.raises(ValueError, match="not a test goal"):
        family_of("grasp red cat")


def test_vocabulary():
    assert len(VOCABULARY) == 51
    assert VOCABULARY[0] == "<pad>"
    words = {w for s in TRAIN_GOALS + TEST_GOALS for w in s.split()}
    assert set(VOCABULARY[1:]) == words and len(VOCABULARY[1:]) == len(words) == 50
    assert "flower" in VOCABULARY and "attempted" not in VOCABULARY


def test_encode_decode_round_trip():
    for sentence in TRAIN_GOALS + TEST_GOALS + ("",):
        ids = encode_goal(sentence)
        assert ids.shape == (4,) and ids.dtype == np.int64
        assert decode_goal(ids) == sentence
    assert encode_goal("go left").tolist()[2:] == [0, 0]


@pytest.mark.parametrize(
    "goal, message",
    [
        ("grasp red flowr", "unknown word 'flowr'"),
        ("grasp any red red thing", "at most 4"),
        (3, "must be a string"),
        (None, "must be a string"),
        ("grasp  red cat", "single spaces"),
        ("Grasp red cat", "unknown word 'Grasp'"),
    ],
    ids=["unknown-word", "too-long", "int", "none", "double-space", "upper-case"],
)
def test_bad_goals_are_rejected(goal, message):
    with pytest.raises(ValueError, match=message):
        validate_goal(goal)


def test_decode_rejects_bad_ids():
    with pytest.raises(ValueError, match="shape"):
        decode_goal(np.zeros(5, dtype=int))
    with pytest.raises(ValueError, match="outside"):
        decode_goal(np.array([1, 2, 99, 0]))


@pytest.mark.parametrize(
    "agent, zones",
    [
        ((0.0, 0.0), ["center"]),
        ((-0.051, 0.0), ["center", "left"]),
        ((-0.049, 0.0), ["center"]),
        ((0.06, 0.06), ["center", "right", "top"]),
        ((-0.26, 0.0), ["left"]),
        ((-0.24, 0.0), ["center", "left"]),
        ((-0.26, 0.26), ["left", "top", "top left"]),
        ((-0.26, 0.24), ["left", "top"]),
        ((0.3, -0.3), ["bottom", "bottom right", "right"]),
        ((-1.2, -1.2), ["bottom", "bottom left", "left"]),
        ((1.0, 1.0), ["right", "top", "top right"]),
        ((0.0, 0.251), ["top"]),
    ],
)
def test_go_zones(agent, zones):
    state = make_state(agent=agent, objects=far_objects("door", "sofa", "lamp"))
    assert true_sentences(state) == [f"go {z}" for z in zones]


def test_grasp_sentences_name_every_category_and_colour():
    cat = make_object("cat", "red", position=(0.0, 0.0), held=True)
    state = make_state(gripper_closed=True, objects=[cat, *far_objects("door", "sofa")])
    grasp = [s for s in true_sentences(state) if s.startswith("grasp")]
    expected = [f"grasp {q} {n}" for q in ("red", "any") for n in ("cat", "animal", "living_thing")]
    assert grasp == sorted([*expected, "grasp any red thing"])


def test_grow_needs_size_increase_above_threshold():
    dog = make_object("dog", "green", size=0.2 + 0.04)
    initial = [make_object("dog", "green", size=0.2), *far_objects("door", "sofa")]
    state = make_state(objects=[dog, *far_objects("door", "sofa")], initial_objects=initial)
    grow = [s for s in true_sentences(state) if s.startswith("grow")]
    assert grow == sorted(
        [f"grow {q} {n}" for q in ("green", "any") for n in ("dog", "animal", "living_thing")] + ["grow any green thing"]
    )
    initial[0].size = dog.size - 0.0005  # grew by less than 0.001: not grown
    state = make_state(objects=[dog, *far_objects("door", "sofa")], initial_objects=initial)
    assert not any(s.startswith("grow") for s in true_sentences(state))


def test_attempted_grow_is_furniture_touching_a_supply():
    lamp = make_object("lamp", "blue", position=(0.5, 0.5), size=0.2)
    water = make_object("water", "red", position=(0.5, 0.5 + 0.199), size=0.2)  # distance < (0.2 + 0.2) / 2
    state = make_state(objects=[lamp, water, make_object("cat", "red", position=(-0.8, -0.8))])
    attempted = [s for s in true_sentences(state) if s.startswith("attempted")]
    names = ["any blue thing", "any furniture", "any lamp", "blue furniture", "blue lamp"]
    assert attempted == [f"attempted grow {n}" for n in names]
    water.position = np.array([0.5, 0.5 + 0.201])
    state = make_state(objects=[lamp, water, make_object("cat", "red", position=(-0.8, -0.8))])
    assert not any(s.startswith("attempted") for s in true_sentences(state))


def test_batched_single_and_listed_oracles_agree_on_random_states():
    rng = np.random.default_rng(1)
    states, sentences = [], []
    for _ in range(400):
        objects = [sample_object(rng) for _ in range(3)]
        place_objects(objects, rng)
        initial = [make_object(o.object_type, o.colour, o.position, o.size) for o in objects]
        for obj, init in zip(objects, initial, strict=True):
            init.rgb = obj.rgb
            obj.size += rng.choice([0.0, 0.04])
            obj.position = np.clip(obj.position + rng.normal(0, 0.3, 2), -1, 1)
        held = int(rng.integers(-1, 3))
        if held >= 0:
            objects[held].held = True
        state = make_state(agent=rng.uniform(-1.2, 1.2, 2), objects=objects, initial_objects=initial)
        states.append(state)
        sentences.append(set(true_sentences(state)))
    states = np.array(states)
    for sentence in ALL_SENTENCES:
        batched = holds(states, [sentence] * len(states))
        listed = np.array([sentence in s for s in sentences])
        single = np.array([holds_one(state, int(sentence_index([sentence])[0])) for state in states])
        np.testing.assert_array_equal(batched, listed, err_msg=sentence)
        np.testing.assert_array_equal(single, listed, err_msg=sentence)
    assert np.mean([len(s) for s in sentences]) > 0


def test_sentences_outside_the_grammar_never_hold():
    cat = make_object("cat", "red", position=(0.0, 0.0), held=True)
    state = make_state(gripper_closed=True, objects=[cat, *far_objects("door", "sofa")])
    assert not holds(state[None], ["grow red red"])[0]
    assert not holds(state[None], [""])[0]
    assert holds(state[None], ["grasp red cat"])[0]


def test_colour_is_read_back_from_every_shade():
    from playground_env.objects import colour_of_rgb, sample_rgb

    rng = np.random.default_rng(2)
    for colour in COLOURS:
        rgbs = np.array([sample_rgb(colour, rng) for _ in range(5000)])
        assert np.all(np.array(COLOURS)[colour_of_rgb(rgbs)] == colour)
        assert np.all((rgbs >= 0) & (rgbs <= 1))
    assert len(OBJECT_TYPES) == 32
