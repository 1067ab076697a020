"""Sentences <-> word ids <-> one-hot tensors <-> embeddings, on the Playground's vocabulary and sentences."""

import pickle

import numpy as np
import pytest
import torch as th
from torch import nn

from playground_env import grammar
from playground_env.grammar import MAX_SENTENCE_LENGTH, TEST_GOALS, TRAIN_GOALS, VOCABULARY, VOCABULARY_SIZE, encode_goal
from sb3_imagine.language import PAD_ID, LanguageEncoder, Vocabulary, embed_goals, split_words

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
    not_padding = LanguageEncoder(len(VOCABULARY)).not_padding
    assert not_padding[PAD_ID] == 0 and not_padding.sum() == len(VOCABULARY) - 1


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


def goal_ids(*goals: str) -> th.Tensor:
    return th.as_tensor(np.stack([encode_goal(goal) for goal in goals]))


# ---------------------------------------------------------------------------------------------------
# Language encoder
# ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("batch", [1, 7, 64])
def test_encoder_embeds_each_sentence_into_100_values(batch: int) -> None:
    th.manual_seed(0)
    encoder = LanguageEncoder(VOCABULARY_SIZE)
    ids = th.randint(0, VOCABULARY_SIZE, (batch, 4))
    assert encoder(ids).shape == (batch, 100)


@pytest.mark.parametrize("dtype", [th.int32, th.int64, th.float32, th.float64], ids=str)
def test_encoder_accepts_integer_and_float_ids(dtype: th.dtype) -> None:
    th.manual_seed(0)
    encoder = LanguageEncoder(VOCABULARY_SIZE)
    ids = goal_ids("grasp red cat", "go bottom left", "grow any living_thing")
    th.testing.assert_close(encoder(ids.to(dtype)), encoder(ids), rtol=0, atol=0)


def test_padding_is_a_zero_input_and_the_lstm_runs_over_every_step() -> None:
    th.manual_seed(0)
    encoder = LanguageEncoder(VOCABULARY_SIZE)
    ids = goal_ids("go left", "grasp any red thing")
    inputs: list[th.Tensor] = []
    encoder.lstm.register_forward_hook(lambda module, args, output: inputs.append(args[0]))
    embedding = encoder(ids)
    words = inputs[0]  # (batch, 4, vocab_size)
    assert words.shape == (2, 4, VOCABULARY_SIZE)
    assert th.all(words[0, 2:] == 0), "padding steps must be all-zero vectors"
    assert th.all(words[0, :2].sum(dim=-1) == 1) and th.all(words[1].sum(dim=-1) == 1)
    assert th.all(words[th.arange(2)[:, None], th.arange(4), ids] == (ids != 0).float())
    # No packing: the embedding is the output after step 4, not after the sentence's last word.
    outputs, _ = encoder.lstm(words)
    th.testing.assert_close(embedding, outputs[:, -1])
    assert not th.allclose(embedding[0], outputs[0, 1])


def test_one_hot_input_ignores_the_padding_column() -> None:
    th.manual_seed(0)
    encoder = LanguageEncoder(VOCABULARY_SIZE)
    ids = goal_ids("go left", "grasp blue door")
    # SB3's one-hot of a MultiDiscrete observation marks padding with a 1 at index 0.
    sb3_one_hot = nn.functional.one_hot(ids, VOCABULARY_SIZE).float()
    th.testing.assert_close(encoder.forward_one_hot(sb3_one_hot), encoder(ids))


def test_encoder_initialisation() -> None:
    th.manual_seed(0)
    encoder = LanguageEncoder(VOCABULARY_SIZE)
    for name, param in encoder.lstm.named_parameters():
        if name.startswith("weight"):
            assert param.abs().max() <= 0.1 and param.abs().max() > 0.09, name
            assert abs(param.mean().item()) < 0.01
        else:
            assert th.all(param == 0), name


@pytest.mark.parametrize(
    "ids",
    [th.zeros(3, 5, dtype=th.long), th.zeros(3, dtype=th.long), th.full((2, 4), VOCABULARY_SIZE), th.full((2, 4), -1)],
    ids=["5-words", "1-d", "id-too-large", "negative-id"],
)
def test_encoder_rejects_bad_ids(ids: th.Tensor) -> None:
    encoder = LanguageEncoder(VOCABULARY_SIZE)
    with pytest.raises(ValueError, match="goal ids"):
        encoder(ids)


def test_goals_are_embedded_once_per_distinct_sentence_with_the_same_result():
    th.manual_seed(0)
    encoder = LanguageEncoder(VOCABULARY_SIZE)
    rng = np.random.default_rng(0)
    distinct = rng.integers(0, 51, size=(7, 4))
    ids = th.as_tensor(distinct[rng.integers(0, 7, size=300)])
    with th.no_grad():
        th.testing.assert_close(embed_goals(encoder, ids), encoder(ids))
        th.testing.assert_close(embed_goals(encoder, ids.float()), encoder(ids))
    with pytest.raises(ValueError, match=r"must lie in \[0, 51\)"):
        embed_goals(encoder, th.tensor([[51 * 2, 0, 0, 0]]))
