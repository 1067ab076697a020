"""The agent's language: sentences <-> word ids, and the language encoder Le that embeds them (Supp. Section 11.1-11.2).

The library learns its words from the environment it is given, never from the environment's code: a
:class:`Vocabulary` is built from a sequence of words whose index is the word id and whose entry 0 is
the padding token (the Playground exposes exactly this as ``env.vocabulary``). A sentence is words
separated by single spaces; it is encoded as ``max_length`` ids padded with :data:`PAD_ID` at the end,
and the empty string is the empty goal (all padding). The language encoder (:class:`LanguageEncoder`) turns ids
into one-hot words itself, padding as zero vectors; :func:`embed_goals` runs it once per distinct sentence of a batch.
The reward network owns the encoder (``reward/network.py``); the actor and the critic read it (``policies.py``).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

import numpy as np
import torch as th
import torch.nn.functional as F
from torch import nn

# The id of the padding token, entry 0 of every vocabulary the agent reads (the Playground's ``vocabulary`` puts it
# there, and pads ``desired_goal`` with it). The agent's one definition: the language encoder reads it from here.
PAD_ID = 0


def split_words(sentence: object) -> list[str]:
    """The words of a sentence, after checking that it is one.

    :param sentence: words separated by single spaces, with no leading or trailing space;
        ``""`` is the empty goal
    :return: its words, an empty list for the empty goal
    """
    if not isinstance(sentence, str):
        raise ValueError(f"a goal must be a string, got {sentence!r} ({type(sentence).__name__})")
    words = sentence.split()
    if " ".join(words) != sentence:
        raise ValueError(
            f"goal {sentence!r} must be words separated by single spaces (no leading, trailing or repeated whitespace)"
        )
    return words


def _as_int_array(ids: object, what: str) -> np.ndarray:
    """``ids`` (a NumPy array, a torch tensor or nested lists) as int64, refusing non-integral values."""
    array = ids.detach().cpu().numpy() if isinstance(ids, th.Tensor) else np.asarray(ids)
    if array.dtype.kind == "f":
        # SB3 hands observations over as floats: accept them when they hold whole numbers.
        whole = np.isfinite(array) & (array == np.round(array))
        if not np.all(whole):
            raise ValueError(f"{what} must be whole numbers, got {np.unique(array[~whole])[:10].tolist()}")
    elif array.dtype.kind not in "iu":
        raise ValueError(f"{what} must be integers, got an array of dtype {array.dtype}")
    return array.astype(np.int64)


def _check_range(ids: np.ndarray, vocab_size: int, what: str) -> None:
    if ids.size and (ids.min() < 0 or ids.max() >= vocab_size):
        bad = np.unique(ids[(ids < 0) | (ids >= vocab_size)])[:10].tolist()
        raise ValueError(f"{what} {bad} are outside the vocabulary's ids [0, {vocab_size})")


def check_word_ids(ids: object, vocab_size: int, what: str = "word ids") -> np.ndarray:
    """``ids`` as int64 word ids, refusing values that are not whole numbers or lie outside ``[0, vocab_size)``.

    :param ids: a NumPy array, a torch tensor or nested lists (floats holding whole numbers are accepted: SB3 hands
        observations over as floats)
    :param vocab_size: the vocabulary's size
    :param what: the name the error messages give them
    """
    array = _as_int_array(ids, what)
    _check_range(array, vocab_size, what)
    return array


class Vocabulary:
    """The words an agent can read, and the conversion of sentences to word ids and back.

    Equal vocabularies (same words in the same order, same ``max_length``) encode alike; instances pickle.

    :param words: the word of each id; entry 0 is the padding token, which is never a word of a sentence
        (for the Playground: ``env.vocabulary``, 51 entries)
    :param max_length: ids per encoded sentence; shorter sentences are padded with :data:`PAD_ID` at the end
    """

    def __init__(self, words: Sequence[str], max_length: int = 4) -> None:
        if isinstance(words, str):
            raise ValueError(f"words must be a sequence of words, not the single string {words!r}")
        words = tuple(words)
        if len(words) < 2:
            raise ValueError(f"words must hold the padding token (id 0) and at least one word, got {list(words)}")
        for word in words:
            if not isinstance(word, str) or not word or word.split() != [word]:
                raise ValueError(f"every vocabulary entry must be a non-empty string without whitespace, got {word!r}")
        duplicates = sorted(word for word, count in Counter(words).items() if count > 1)
        if duplicates:
            raise ValueError(f"vocabulary words must be unique; repeated: {', '.join(duplicates)}")
        if isinstance(max_length, bool) or not isinstance(max_length, (int, np.integer)) or max_length < 1:
            raise ValueError(f"max_length must be a positive integer, got {max_length!r}")
        self._words = words
        self._max_length = int(max_length)
        self._word_to_id = {word: i for i, word in enumerate(words) if i != PAD_ID}

    @property
    def words(self) -> tuple[str, ...]:
        """The word of each id, the padding token first."""
        return self._words

    @property
    def size(self) -> int:
        """Number of ids, padding included (the one-hot width)."""
        return len(self._words)

    @property
    def max_length(self) -> int:
        """Ids per encoded sentence."""
        return self._max_length

    def encode(self, sentence: str) -> np.ndarray:
        """Word ids of a sentence.

        :param sentence: at most ``max_length`` known words separated by single spaces; ``""`` is the empty goal
        :return: shape (max_length,), int64, padded with :data:`PAD_ID` at the end
        """
        words = split_words(sentence)
        if len(words) > self._max_length:
            raise ValueError(f"goal {sentence!r} has {len(words)} words; at most {self._max_length} are allowed")
        ids = np.full(self._max_length, PAD_ID, dtype=np.int64)
        for position, word in enumerate(words):
            if word not in self._word_to_id:
                raise ValueError(f"unknown word {word!r} in goal {sentence!r}; known words: {', '.join(self._words[1:])}")
            ids[position] = self._word_to_id[word]
        return ids

    def encode_batch(self, sentences: Sequence[str]) -> np.ndarray:
        """Word ids of several sentences.

        :param sentences: sentences as accepted by :meth:`encode`
        :return: shape (n_sentences, max_length), int64
        """
        if isinstance(sentences, str):
            raise ValueError(f"sentences must be a sequence of sentences; wrap the single sentence {sentences!r} in a list")
        rows = [self.encode(sentence) for sentence in sentences]
        return np.stack(rows) if rows else np.zeros((0, self._max_length), dtype=np.int64)

    def decode(self, ids: np.ndarray | th.Tensor | Sequence[int]) -> str:
        """The sentence of one row of word ids.

        :param ids: shape (max_length,), integers (or floats holding integers), padding only at the end
        :return: the sentence, ``""`` for all padding
        """
        array = _as_int_array(ids, "word ids")
        if array.shape != (self._max_length,):
            raise ValueError(f"word ids must have shape ({self._max_length},), got {array.shape}")
        return self._decode_row(array)

    def decode_batch(self, ids: np.ndarray | th.Tensor | Sequence[Sequence[int]]) -> list[str]:
        """The sentences of rows of word ids.

        :param ids: shape (n_sentences, max_length), as accepted by :meth:`decode`
        :return: one sentence per row
        """
        array = _as_int_array(ids, "word ids")
        if array.ndim != 2 or array.shape[1] != self._max_length:
            raise ValueError(f"word ids must have shape (n_sentences, {self._max_length}), got {array.shape}")
        return [self._decode_row(row) for row in array]

    def _decode_row(self, ids: np.ndarray) -> str:
        _check_range(ids, self.size, "word ids")
        n_words = int(np.count_nonzero(ids != PAD_ID))
        # Padding inside a sentence would decode to a sentence whose encoding differs from these ids.
        if np.any(ids[:n_words] == PAD_ID):
            raise ValueError(f"word ids {ids.tolist()} have padding ({PAD_ID}) before a word; padding goes at the end")
        return " ".join(self._words[i] for i in ids[:n_words])

    def is_valid(self, sentence: object) -> bool:
        """Whether :meth:`encode` accepts ``sentence`` (the empty goal included)."""
        try:
            self.encode(sentence)  # type: ignore[arg-type]
        except ValueError:
            return False
        return True

    def __contains__(self, sentence: object) -> bool:
        return self.is_valid(sentence)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Vocabulary):
            return NotImplemented
        return self._words == other._words and self._max_length == other._max_length

    def __hash__(self) -> int:
        return hash((self._words, self._max_length))

    def __repr__(self) -> str:
        return f"Vocabulary({self.size} ids, max_length={self._max_length})"


class LanguageEncoder(nn.Module):
    """The language encoder Le: an LSTM over one-hot words whose last output embeds the sentence.

    IMAGINE (Colas et al., 2020), Supp. Section 11.1. Sentences are padded at the end to ``max_length``
    words; padding is an all-zero input vector and the LSTM runs over every step (no packing), from
    a zero initial state. Weights are drawn from U(-0.1, 0.1) and biases are zero, as in the reference.

    :param vocab_size: number of word ids, padding (id 0) included
    :param embedding_dim: LSTM units, which is the size of the sentence embedding
    :param max_length: number of words (steps) of every sentence
    """

    not_padding: th.Tensor

    def __init__(self, vocab_size: int, embedding_dim: int = 100, max_length: int = 4) -> None:
        super().__init__()
        for name, value in (("vocab_size", vocab_size), ("embedding_dim", embedding_dim), ("max_length", max_length)):
            if value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value}")
        self.vocab_size = vocab_size
        self.embedding_dim = embedding_dim
        self.max_length = max_length
        self.lstm = nn.LSTM(vocab_size, embedding_dim, batch_first=True)
        for name, param in self.lstm.named_parameters():
            if name.startswith("weight"):
                nn.init.uniform_(param, -0.1, 0.1)
            else:
                nn.init.zeros_(param)
        # Multiplies one-hot words so that the padding word is the zero vector whatever its encoding.
        not_padding = th.ones(vocab_size)
        not_padding[PAD_ID] = 0.0
        self.register_buffer("not_padding", not_padding, persistent=False)

    def forward(self, goal_ids: th.Tensor) -> th.Tensor:
        """Embed sentences given as word ids.

        :param goal_ids: (batch, max_length) word ids, of an integer or float dtype (floats are rounded)
        :return: (batch, embedding_dim) sentence embeddings
        """
        # (batch, max_length) -> (batch, max_length, vocab_size)
        return self.forward_one_hot(F.one_hot(self.word_ids(goal_ids), self.vocab_size).float())

    def word_ids(self, goal_ids: th.Tensor) -> th.Tensor:
        """Check and convert goal ids: (batch, max_length) of an integer or float dtype -> long (floats rounded).

        The range check reads values back to the host; on a GPU it would sync every gradient step, so there
        an out-of-range id is left to one_hot's device-side assertion.
        """
        if goal_ids.dim() != 2 or goal_ids.shape[1] != self.max_length:
            raise ValueError(f"goal ids must have shape (batch, {self.max_length}), got {tuple(goal_ids.shape)}")
        ids = goal_ids.round().long() if goal_ids.is_floating_point() else goal_ids.long()
        if ids.numel() > 0 and ids.device.type == "cpu" and (ids.min() < 0 or ids.max() >= self.vocab_size):
            raise ValueError(f"goal ids must lie in [0, {self.vocab_size}), got values in [{ids.min()}, {ids.max()}]")
        return ids

    def forward_one_hot(self, words: th.Tensor) -> th.Tensor:
        """Embed sentences given as one-hot words (e.g. SB3's one-hot ``MultiDiscrete`` observation, reshaped).

        :param words: (batch, max_length, vocab_size) one-hot words; the padding column is ignored
        :return: (batch, embedding_dim) sentence embeddings
        """
        if words.dim() != 3 or words.shape[1:] != (self.max_length, self.vocab_size):
            raise ValueError(
                f"one-hot words must have shape (batch, {self.max_length}, {self.vocab_size}), got {tuple(words.shape)}"
            )
        # Always fp32, inside the updates' bf16 autocast too: the LSTM is tiny, and oneDNN has no bf16 LSTM on CPUs
        # without bf16 support (mixed_precision="bf16" forced on an AVX2-only CPU failed with "could not create a
        # primitive descriptor for the LSTM forward propagation primitive").
        with th.autocast(words.device.type, enabled=False):
            outputs, _ = self.lstm((words * self.not_padding).float())
        # (batch, max_length, embedding_dim) -> (batch, embedding_dim): the output after the last word slot
        return outputs[:, -1]


def embed_goals(encoder: LanguageEncoder, goal_ids: th.Tensor) -> th.Tensor:
    """Run ``encoder`` once per distinct goal of the batch and spread the embeddings back.

    A batch of 1,536 transitions holds at most a few hundred distinct goals, so on a CPU the LSTM runs
    on those only; gradients flow through the gather as through a direct call.

    :param encoder: the language encoder
    :param goal_ids: (batch, max_length) word ids
    :return: (batch, embedding_dim)
    """
    if goal_ids.device.type != "cpu":
        # On a GPU the whole batch is cheap, and unique's data-dependent size would sync with the host.
        return encoder(goal_ids)
    # Checked before the codes below, where an out-of-range id would alias another sentence.
    ids = encoder.word_ids(goal_ids)
    # One integer per sentence (its words in base vocab_size), then a 1-D unique: th.unique(dim=0) sorts
    # rows on a path about ten times slower. (batch, max_length) -> (batch,)
    codes = ids @ (encoder.vocab_size ** th.arange(ids.shape[1], device=ids.device))
    unique_codes, inverse = th.unique(codes, return_inverse=True)
    # A row holding each distinct sentence (any of its occurrences): (n_unique,)
    rows = th.empty_like(unique_codes).scatter_(0, inverse, th.arange(len(codes), device=ids.device))
    # (n_unique, max_length) -> (n_unique, embedding_dim) -> (batch, embedding_dim). index_select, not [inverse]: the
    # gradient of an indexing (index_put_ with accumulate) is nondeterministic on a CPU with several threads (torch's
    # use_deterministic_algorithms documents it; it made 2-thread reward fits differ), index_select's adds in order.
    return th.index_select(encoder(ids[rows]), 0, inverse)
