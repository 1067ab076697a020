"""Sentences <-> word ids <-> one-hot tensors, on the Playground's vocabulary and sentences."""

import inspect
import pickle

import numpy as np
import pytest
import torch as th

from playground_env import grammar
from playground_env.grammar import MAX_SENTENCE_LENGTH, TEST_GOALS, TRAIN_GOALS, VOCABULARY, encode_goal
from sb3_imagine import torch_layers
from sb3_imagine.language import PAD_ID, Vocabulary, split_words

GOALS = TRAIN_GOALS + TEST_GOALS


@pytest.fixture(scope="module")
def vocabulary() -> Vocabulary:
    return Vocabulary(VOCABULARY, max_length=MAX_SENTENCE_LENGTH)


def test_sizes(vocabulary):
    assert vocabulary.size == 51
    assert vocabulary.max_length == 4
    assert vocabulary.words == VOCABULARY
    assert len(GOALS) == 255


def test_round_trip_on_every_goal(vocabulary):
    ids = vocabulary.encode_batch(GOALS)
    assert ids.shape == (255, 4)
    assert ids.dtype == np.int64
    assert vocabulary.decode_batch(ids) == list(GOALS)
    for goal, row in zip(GOALS, ids, strict=True):
        assert vocabulary.decode(row) == goal
        assert goal in vocabulary


def test_ids_agree_with_the_environment(vocabulary):
    # The library never imports the env, but it must read the env's ids the same way.
    np.testing.assert_array_equal(vocabulary.encode_batch(GOALS), np.stack([encode_goal(g) for g in GOALS]))


def test_padding_has_one_id_per_package_and_both_agree():
    # Each package defines it once (the agent cannot import the env); the encoder reads the agent's.
    assert PAD_ID == grammar.PAD_ID and VOCABULARY[PAD_ID] == grammar.PAD_TOKEN
    assert "PAD_ID =" not in inspect.getsource(torch_layers) and torch_layers.PAD_ID == PAD_ID


def test_padding_goes_at_the_end(vocabulary):
    ids = vocabulary.encode("go left")
    assert ids[0] == VOCABULARY.index("go") and ids[1] == VOCABULARY.index("left")
    np.testing.assert_array_equal(ids[2:], [PAD_ID, PAD_ID])
    np.testing.assert_array_equal(vocabulary.encode(""), np.zeros(4, dtype=np.int64))
    assert vocabulary.decode(np.zeros(4, dtype=np.int64)) == ""
    assert vocabulary.encode_batch([]).shape == (0, 4)


@pytest.mark.parametrize(
    "ids",
    [
        pytest.param(lambda a: a.astype(np.float32), id="numpy-float32"),
        pytest.param(lambda a: th.as_tensor(a), id="torch-int64"),
        pytest.param(lambda a: th.as_tensor(a, dtype=th.float32), id="torch-float32"),
        pytest.param(lambda a: a.tolist(), id="lists"),
    ],
)
def test_decode_accepts_integral_arrays_of_any_kind(vocabulary, ids):
    array = vocabulary.encode_batch(GOALS[:10])
    assert vocabulary.decode_batch(ids(array)) == list(GOALS[:10])


def test_pickle_and_equality(vocabulary):
    copy = pickle.loads(pickle.dumps(vocabulary))
    assert copy == vocabulary and hash(copy) == hash(vocabulary)
    np.testing.assert_array_equal(copy.encode_batch(GOALS), vocabulary.encode_batch(GOALS))
    assert vocabulary != Vocabulary(VOCABULARY, max_length=5)
    assert vocabulary != Vocabulary((*VOCABULARY, "extra"))


@pytest.mark.parametrize(
    ("sentence", "message"),
    [
        pytest.param(
            "grasp red flowr", "unknown word 'flowr' in goal 'grasp red flowr'; known words: algae", id="unknown-word"
        ),
        pytest.param("go <pad>", "unknown word '<pad>'", id="padding-token-as-word"),
        pytest.param("grasp any red blue thing", "has 5 words; at most 4", id="too-long"),
        pytest.param(3, r"a goal must be a string, got 3 \(int\)", id="not-a-string"),
        pytest.param(None, r"a goal must be a string, got None \(NoneType\)", id="none"),
        pytest.param("grasp  red tree", "single spaces", id="double-space"),
        pytest.param(" go left", "single spaces", id="leading-space"),
        pytest.param("go left ", "single spaces", id="trailing-space"),
        pytest.param("go\tleft", "single spaces", id="tab"),
    ],
)
def test_encode_errors(vocabulary, sentence, message):
    with pytest.raises(ValueError, match=message):
        vocabulary.encode(sentence)
    assert not vocabulary.is_valid(sentence)
    assert sentence not in vocabulary


def test_encode_batch_refuses_a_single_string(vocabulary):
    with pytest.raises(ValueError, match="wrap the single sentence 'go left' in a list"):
        vocabulary.encode_batch("go left")


@pytest.mark.parametrize(
    ("ids", "message"),
    [
        pytest.param([1, 2, 3], r"shape \(4,\)", id="too-short"),
        pytest.param([[1, 2, 0, 0]], r"shape \(4,\)", id="batch-given"),
        pytest.param([1, 51, 0, 0], r"\[51\] are outside the vocabulary's ids \[0, 51\)", id="too-large"),
        pytest.param([-1, 2, 0, 0], r"\[-1\] are outside", id="negative"),
        pytest.param([1, 0, 2, 0], "padding goes at the end", id="padding-inside"),
        pytest.param([1.5, 2.0, 0.0, 0.0], "whole numbers", id="fractional"),
        pytest.param(["go", "left", "", ""], "must be integers", id="strings"),
    ],
)
def test_decode_errors(vocabulary, ids, message):
    with pytest.raises(ValueError, match=message):
        vocabulary.decode(np.array(ids))


def test_decode_batch_wants_rows(vocabulary):
    with pytest.raises(ValueError, match=r"shape \(n_sentences, 4\)"):
        vocabulary.decode_batch(np.zeros(4, dtype=np.int64))


@pytest.mark.parametrize(
    ("words", "kwargs", "message"),
    [
        pytest.param(["<pad>"], {}, "at least one word", id="no-word"),
        pytest.param("<pad> go", {}, "not the single string", id="string"),
        pytest.param(["<pad>", "go", "go"], {}, "repeated: go", id="duplicate"),
        pytest.param(["<pad>", "go left"], {}, "without whitespace, got 'go left'", id="whitespace"),
        pytest.param(["<pad>", ""], {}, "non-empty string", id="empty-word"),
        pytest.param(["<pad>", 7], {}, "got 7", id="not-a-string"),
        pytest.param(["<pad>", "go"], {"max_length": 0}, "max_length must be a positive integer, got 0", id="max-length"),
    ],
)
def test_vocabulary_errors(words, kwargs, message):
    with pytest.raises(ValueError, match=message):
        Vocabulary(words, **kwargs)


def test_split_words():
    assert split_words("grasp any red thing") == ["grasp", "any", "red", "thing"]
    assert split_words("") == []
