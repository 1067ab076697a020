"""Goal imagination: the construction-grammar heuristic (CGH) and the paper's control variants.

CGH (paper Algorithm 2, Supp. Section 9.1) composes new goal sentences from the known ones: words
that fill the same slot of two otherwise identical sentences are equivalent, and swapping one word of a
template sentence for an equivalent word imagines a goal. The variants of the paper's Supp. Section 9.2 (Table 3)
change the coverage or the precision of the imagined set while imagining at CGH's pace.

Imagination works on the known goals of a :class:`sb3_imagine.goals.GoalRepertoire`. Everything here works on
sentences as strings and learns its words from the goals it is given.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from sb3_imagine.language import split_words

IMAGINATION_METHODS = ("cgh", "low_coverage", "low_precision", "oracle", "random")
_METHODS_NEEDING_TEST_GOALS = ("low_precision", "oracle")
# Rejection-sampling attempts for one random sentence; only tiny known sets (few words) run out.
_MAX_DRAWS = 1_000

Words = tuple[str, ...]


def _sentences(goals: Iterable[str], name: str) -> list[Words]:
    """The distinct sentences of ``goals`` as word tuples, in sorted sentence order."""
    if isinstance(goals, str):
        raise ValueError(f"{name} must be a collection of sentences; wrap the single sentence {goals!r} in a list")
    unique = set()
    for goal in goals:
        if not split_words(goal):
            raise ValueError(f"{name} cannot hold the empty goal ''; drop it")
        unique.add(goal)
    return [tuple(sentence.split()) for sentence in sorted(unique)]


class _UnionFind:
    """Disjoint sets of words: the word-equivalence classes, merged transitively."""

    def __init__(self) -> None:
        self._parent: dict[str, str] = {}

    def find(self, word: str) -> str:
        self._parent.setdefault(word, word)
        while self._parent[word] != word:
            # Path halving keeps the trees flat.
            self._parent[word] = self._parent[self._parent[word]]
            word = self._parent[word]
        return word

    def union(self, a: str, b: str) -> None:
        root_a, root_b = self.find(a), self.find(b)
        if root_a != root_b:
            self._parent[max(root_a, root_b)] = min(root_a, root_b)

    def classes(self) -> dict[str, list[str]]:
        """Each word's class, as a sorted list shared by all its members."""
        members: dict[str, list[str]] = {}
        for word in sorted(self._parent):
            members.setdefault(self.find(word), []).append(word)
        return {word: members[self.find(word)] for word in self._parent}


def _far_from_all(words: Words, templates: list[Words]) -> bool:
    """Whether ``words`` is at distance >= 2 from every template; sentences of different lengths are infinitely far."""
    return all(len(words) != len(t) or sum(a != b for a, b in zip(words, t, strict=True)) >= 2 for t in templates)


def _construction_grammar(sentences: list[Words]) -> list[str]:
    """CGH on distinct sentences given in sorted order (see :func:`construction_grammar_heuristic`)."""
    equivalent = _UnionFind()
    # Two sentences of one length that differ only at position i share the frame "the sentence without
    # its word i": bucket the sentences by (i, frame), and the words filling a bucket's slot are equivalent.
    slot_fillers: dict[tuple[int, Words], list[str]] = {}
    for words in sentences:
        for i in range(len(words)):
            slot_fillers.setdefault((i, words[:i] + words[i + 1 :]), []).append(words[i])
    for first, *others in slot_fillers.values():
        for other in others:
            equivalent.union(first, other)

    templates: list[Words] = []
    for words in sentences:
        if _far_from_all(words, templates):
            templates.append(words)

    known = set(sentences)
    classes = equivalent.classes()
    imagined = set()
    for template in templates:
        for i, word in enumerate(template):
            for substitute in classes.get(word, ()):
                candidate = (*template[:i], substitute, *template[i + 1 :])
                if len(set(candidate)) == len(candidate) and candidate not in known:
                    imagined.add(" ".join(candidate))
    return sorted(imagined)


def construction_grammar_heuristic(known_goals: Iterable[str]) -> list[str]:
    """The goals that the construction-grammar heuristic imagines from the known goals (paper Algorithm 2).

    - Two sentences of the same length (in words) that differ in exactly one position make their two
      words equivalent, templates or not (Algorithm 2 only pairs a sentence with the templates; on the
      Playground's goals both readings give the same classes); equivalence classes merge transitively (a
      proper union-find, where the 2020 reference dropped some merges by accident).
    - Going through the sentences in sorted order, a sentence at distance >= 2 from every template so
      far becomes a template. The distance is the number of positions at which two sentences of the same
      length differ; sentences of different lengths are infinitely far, so the first sentence of each
      length is a template. (Reading the distance as a word-level edit distance, with insertions and
      deletions, makes ``go bottom left`` a neighbour of ``go bottom`` and gives 120 goals, not the
      reference's 124.)
    - Imagined: every template with one word replaced by an equivalent word, keeping only sentences with
      no repeated word that are not known.

    On the 191 Playground train goals this imagines 124 goals, 56 of them test goals (coverage 0.875,
    precision 0.45, paper Table 3); ``flower`` is never heard, hence never imagined. The paper's text
    says 136. The result depends only on the set of known goals, not on their order or repeats (on these
    goals, 200 random processing orders instead of the sorted one all gave the same 124).

    :param known_goals: the known goal sentences
    :return: the imagined goals, none of them known, sorted
    """
    return _construction_grammar(_sentences(known_goals, "known_goals"))


class GoalImagination:
    """Goal imagination as a training run uses it: CGH or a control variant of the paper's Supp. Section 9.2 (Table 3).

    Call :meth:`update` whenever the known goals grow; the variants imagine at CGH's pace and keep their
    random decisions across calls:

    - ``"cgh"``: the construction-grammar heuristic (:func:`construction_grammar_heuristic`).
    - ``"low_coverage"``: each CGH goal kept with probability 0.5, decided once per goal (coverage about
      0.44, precision 0.45 on the Playground train goals).
    - ``"low_precision"``: CGH's goals, plus one random sentence for each CGH goal outside ``test_goals``
      (coverage 0.875, precision about 56/192 = 0.29; the paper reports 0.30).
    - ``"oracle"``: only the CGH goals in ``test_goals``; once CGH has imagined all the test goals it
      imagines from ``train_goals`` (the 56), every test goal is imagined from then on, the 8 ``flower``
      goals included (coverage and precision 1 at the end). Knowing which test goals CGH can reach takes
      G_train: the words of the known goals alone cannot tell a word not heard yet from one never uttered.
    - ``"random"``: a random sentence standing for each CGH goal (coverage and precision near 0).

    A random sentence has the length of a uniformly drawn known goal and distinct words drawn uniformly
    from the known goals' words; it is never a known goal, a CGH goal of that call or a sentence drawn
    before. Each stands for one CGH goal and stays as long as that goal is imagined; it is only redrawn if
    it becomes a known goal or a CGH goal. Instances pickle, random state included.

    :param method: one of :data:`IMAGINATION_METHODS`
    :param test_goals: the test goals G_test, required by ``"low_precision"`` and ``"oracle"`` (unused otherwise)
    :param train_goals: the train goals G_train, required by ``"oracle"`` (unused otherwise)
    :param seed: seed of the random draws of ``"low_coverage"``, ``"low_precision"`` and ``"random"``,
        or a ``np.random.Generator`` to draw from
    """

    def __init__(
        self,
        method: str = "cgh",
        test_goals: Iterable[str] | None = None,
        seed: int | np.random.Generator | None = None,
        train_goals: Iterable[str] | None = None,
    ) -> None:
        if method not in IMAGINATION_METHODS:
            raise ValueError(f"unknown imagination method {method!r}; choose one of {', '.join(IMAGINATION_METHODS)}")
        if test_goals is None:
            if method in _METHODS_NEEDING_TEST_GOALS:
                raise ValueError(f"imagination method {method!r} needs test_goals (G_test)")
            self.test_goals: frozenset[str] = frozenset()
        else:
            self.test_goals = frozenset(" ".join(words) for words in _sentences(test_goals, "test_goals"))
            if not self.test_goals and method in _METHODS_NEEDING_TEST_GOALS:
                raise ValueError(f"imagination method {method!r} needs test_goals (G_test), got an empty collection")
        self.method = method
        # oracle: the test goals CGH can imagine, after which it adds the rest of G_test
        self._reachable_test_goals: frozenset[str] = frozenset()
        if method == "oracle":
            if train_goals is None:
                raise ValueError(
                    "imagination method 'oracle' needs train_goals (G_train) to know which test goals CGH can reach"
                )
            self._reachable_test_goals = frozenset(construction_grammar_heuristic(train_goals)) & self.test_goals
        self._rng = np.random.default_rng(seed)
        self._kept: dict[str, bool] = {}  # low_coverage: the fate of each CGH goal, drawn once
        self._stand_ins: dict[str, str] = {}  # low_precision, random: the random sentence standing for a CGH goal
        self._drawn: set[str] = set()  # every random sentence drawn so far
        self._oracle_complete = False  # oracle: CGH has imagined every test goal it can reach
        self._imagined: list[str] = []

    @property
    def imagined_goals(self) -> list[str]:
        """The goals imagined by the last :meth:`update`, sorted (empty before the first)."""
        return list(self._imagined)

    def update(self, known_goals: Iterable[str]) -> list[str]:
        """Imagine from the goals known now.

        :param known_goals: every goal known so far (not only the new ones)
        :return: the imagined goals, none of them known, sorted
        """
        sentences = _sentences(known_goals, "known_goals")
        known = {" ".join(words) for words in sentences}
        cgh = _construction_grammar(sentences)
        if self.method == "cgh":
            imagined = cgh
        elif self.method == "low_coverage":
            for goal in cgh:
                if goal not in self._kept:
                    self._kept[goal] = bool(self._rng.random() < 0.5)
            imagined = [goal for goal in cgh if self._kept[goal]]
        elif self.method == "oracle":
            found = [goal for goal in cgh if goal in self.test_goals]
            self._oracle_complete = self._oracle_complete or self._reachable_test_goals <= set(found)
            imagined = sorted(self.test_goals) if self._oracle_complete else found
        elif self.method == "low_precision":
            imagined = cgh + self._random_stand_ins([goal for goal in cgh if goal not in self.test_goals], sentences, cgh)
        else:
            imagined = self._random_stand_ins(cgh, sentences, cgh)
        self._imagined = sorted(set(imagined) - known)
        return list(self._imagined)

    def _random_stand_ins(self, goals: list[str], sentences: list[Words], cgh: list[str]) -> list[str]:
        """The random sentence standing for each of ``goals``, drawing one where it is missing, known or a CGH goal."""
        known = {" ".join(words) for words in sentences}
        excluded = known | set(cgh)
        lengths = [len(words) for words in sentences]
        words = sorted({word for words in sentences for word in words})
        for goal in goals:
            if goal not in self._stand_ins or self._stand_ins[goal] in excluded:
                sentence = self._draw_sentence(lengths, words, excluded)
                if sentence is not None:
                    self._stand_ins[goal] = sentence
        return [self._stand_ins[goal] for goal in goals if goal in self._stand_ins and self._stand_ins[goal] not in excluded]

    def _draw_sentence(self, lengths: list[int], words: list[str], excluded: set[str]) -> str | None:
        """A new random sentence, or None when ``_MAX_DRAWS`` attempts only found excluded or drawn ones."""
        for _ in range(_MAX_DRAWS):
            length = lengths[self._rng.integers(len(lengths))]
            if length > len(words):
                continue
            sentence = " ".join(self._rng.choice(words, size=length, replace=False))
            if sentence not in excluded and sentence not in self._drawn:
                self._drawn.add(sentence)
                return sentence
        return None

    def __repr__(self) -> str:
        return f"GoalImagination(method={self.method!r}, {len(self._imagined)} imagined goals)"


def imagine_goals(
    known_goals: Iterable[str],
    method: str = "cgh",
    rng: np.random.Generator | None = None,
    test_goals: Iterable[str] | None = None,
    train_goals: Iterable[str] | None = None,
) -> list[str]:
    """One-shot goal imagination: what a fresh :class:`GoalImagination` imagines from ``known_goals``.

    :param known_goals: the known goal sentences
    :param method: one of :data:`IMAGINATION_METHODS`
    :param rng: the random generator of ``"low_coverage"``, ``"low_precision"`` and ``"random"``
        (fresh entropy if None)
    :param test_goals: the test goals G_test, required by ``"low_precision"`` and ``"oracle"``
    :param train_goals: the train goals G_train, required by ``"oracle"``
    :return: the imagined goals, none of them known, sorted
    """
    return GoalImagination(method, test_goals=test_goals, seed=rng, train_goals=train_goals).update(known_goals)


def coverage(imagined: Iterable[str], test_goals: Iterable[str]) -> float:
    """The fraction of the test goals that were imagined (paper Table 3).

    :param imagined: the imagined goals
    :param test_goals: the test goals G_test, at least one
    :return: a value in [0, 1]
    """
    test = set(test_goals)
    if not test:
        raise ValueError("coverage needs at least one test goal, got none")
    return len(test & set(imagined)) / len(test)


def precision(imagined: Iterable[str], achievable_goals: Iterable[str]) -> float:
    """The fraction of the imagined goals that are achievable, i.e. in G_train or G_test (paper Table 3).

    :param imagined: the imagined goals
    :param achievable_goals: every achievable goal (G_train and G_test)
    :return: a value in [0, 1], 0 when nothing is imagined
    """
    imagined_set = set(imagined)
    if not imagined_set:
        return 0.0
    return len(imagined_set & set(achievable_goals)) / len(imagined_set)


class ImaginationSchedule:
    """When a training run imagines: after ``onset`` episodes, and then whenever the known goals grow (the paper,
    Algorithm 1). :class:`~sb3_imagine.callbacks.LearnedRewardCallback` keeps one.

    :param method: one of :data:`IMAGINATION_METHODS`, or None / ``"none"`` for no imagination
    :param onset: episodes (all envs together) before imagination starts
    :param test_goals: G_test for ``"oracle"`` and ``"low_precision"`` (default: what :meth:`start` is given)
    :param train_goals: G_train for ``"oracle"`` (default: what :meth:`start` is given)
    """

    def __init__(
        self,
        method: str | None,
        onset: int,
        test_goals: list[str] | None = None,
        train_goals: list[str] | None = None,
    ) -> None:
        method = None if method == "none" else method
        if method is not None and method not in IMAGINATION_METHODS:
            raise ValueError(f"unknown imagination {method!r}; choose one of {IMAGINATION_METHODS} or None")
        if isinstance(onset, bool) or not isinstance(onset, int | np.integer) or onset < 0:
            raise ValueError(f"imagination_onset must be an integer >= 0 (a number of episodes), got {onset!r}")
        self.method, self.onset = method, onset
        self.test_goals, self.train_goals = test_goals, train_goals
        self.imaginer: GoalImagination | None = None
        self._resumed_state: dict[str, Any] | None = None  # a checkpoint's state, applied by start

    def start(self, seed: int, env_goals: Callable[[str], list[str]]) -> None:
        """Build the imagination, seeded with ``seed`` (or, after :meth:`load_state_dict`, take back the checkpoint's);
        ``env_goals("test_goals")`` and ``env_goals("train_goals")`` give the env's goal sets where the method needs
        them and none was given."""
        self.imaginer = None
        if self._resumed_state is not None:
            self.imaginer, self._resumed_state = self._resumed_state["imaginer"], None
        elif self.method is not None:
            split = self.method in _METHODS_NEEDING_TEST_GOALS
            test_goals = self.test_goals or (env_goals("test_goals") if split else None)
            train_goals = self.train_goals or (env_goals("train_goals") if split else None)
            self.imaginer = GoalImagination(self.method, test_goals=test_goals, seed=seed, train_goals=train_goals)

    def imagining(self, n_episodes: int) -> bool:
        """Whether imagination has started after ``n_episodes`` episodes."""
        return self.imaginer is not None and n_episodes >= self.onset

    def imagine(self, known_goals: list[str]) -> list[str]:
        """G_imagined for ``known_goals`` (:meth:`GoalImagination.update`)."""
        assert self.imaginer is not None, "start the schedule of a method first"
        return self.imaginer.update(known_goals)

    def state_dict(self) -> dict[str, Any]:
        """The imagination and its random state (a live object: pickle it at once)."""
        return {"imaginer": self.imaginer}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Take back a :meth:`state_dict` (at :meth:`start`), refused if it was made with another method."""
        saved_method = None if state["imaginer"] is None else state["imaginer"].method
        if saved_method != self.method:
            raise ValueError(
                f"the checkpoint was made with imagination={saved_method!r} but this callback has {self.method!r}: "
                "build it with the run's settings"
            )
        self._resumed_state = state
