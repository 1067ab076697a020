"""CGH and its variants on the Playground's goals: the paper's figures (Table 3), stability and errors."""

import pickle
import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from playground_env.grammar import TEST_GOALS, TRAIN_GOALS
from sb3_imagine.imagination import (
    IMAGINATION_METHODS,
    GoalImagination,
    construction_grammar_heuristic,
    coverage,
    imagine_goals,
    precision,
)

ACHIEVABLE = set(TRAIN_GOALS) | set(TEST_GOALS)
FLOWER_GOALS = {goal for goal in TEST_GOALS if "flower" in goal}
SEEDS = range(5)


def make(method: str, seed: int | None = 0) -> GoalImagination:
    return GoalImagination(method, test_goals=TEST_GOALS, seed=seed, train_goals=TRAIN_GOALS)


def prefixes(goals, seed: int, n_steps: int = 12):
    """Growing known sets: the goals in a shuffled order, cut at ``n_steps`` points (the last is all of them)."""
    order = list(goals)
    random.Random(seed).shuffle(order)
    return [order[:n] for n in np.linspace(1, len(order), n_steps).astype(int)]


def test_cgh_figures_on_the_train_goals():
    imagined = construction_grammar_heuristic(TRAIN_GOALS)
    assert len(imagined) == 124
    assert len(set(imagined) & set(TEST_GOALS)) == 56
    assert coverage(imagined, TEST_GOALS) == 56 / 64
    assert precision(imagined, ACHIEVABLE) == pytest.approx(56 / 124)
    assert not any("flower" in goal for goal in imagined)
    assert set(TEST_GOALS) - set(imagined) == FLOWER_GOALS
    assert imagined == sorted(imagined)
    assert not set(imagined) & set(TRAIN_GOALS)
    assert all(len(set(goal.split())) == len(goal.split()) for goal in imagined)


def test_cgh_example_of_the_paper():
    # Paper section 3: from "grasp red lion" and "grow red lion", grasp ~ grow; "grasp green tree" gives "grow green tree".
    assert construction_grammar_heuristic(["grasp red lion", "grow red lion", "grasp green tree"]) == ["grow green tree"]


def test_equivalences_merge_transitively():
    # a ~ b (from "go a", "go b") and b ~ c (from "run b", "run c"): no sentence pairs a with c, yet the
    # template "go a" becomes "go c".
    known = ["go a", "go b", "jump a", "run b", "run c"]
    assert construction_grammar_heuristic(known) == ["go c", "jump b", "run a"]


def test_a_sentence_of_a_new_length_is_a_template():
    # "go bottom left" is one word-edit from "go bottom", but of another length, so it is a template and
    # imagines "go top left"; under an edit distance with insertions it would not be, and nothing would be imagined.
    assert construction_grammar_heuristic(["go bottom", "go top", "go bottom left", "go bottom right"]) == ["go top left"]


def test_repeated_words_are_never_imagined():
    # {any, blue, red} are equivalent: the template "grasp any blue thing" would give "grasp blue blue thing"
    # and "grasp any any thing", which repeat a word.
    known = ["grasp any red thing", "grasp any blue thing", "grasp red cat", "grasp any cat"]
    assert construction_grammar_heuristic(known) == ["grasp blue cat", "grasp red blue thing"]


@settings(max_examples=30, deadline=None)
@given(st.randoms(use_true_random=False), st.lists(st.sampled_from(TRAIN_GOALS), max_size=40))
def test_cgh_ignores_order_and_repeats(rand, repeats):
    goals = list(TRAIN_GOALS) + repeats
    rand.shuffle(goals)
    assert construction_grammar_heuristic(goals) == construction_grammar_heuristic(TRAIN_GOALS)


@settings(max_examples=30, deadline=None)
@given(st.randoms(use_true_random=False), st.integers(1, len(TRAIN_GOALS)))
def test_cgh_on_any_subset_is_order_invariant(rand, size):
    subset = rand.sample(TRAIN_GOALS, size)
    shuffled = subset + subset[: size // 3]
    rand.shuffle(shuffled)
    imagined = construction_grammar_heuristic(shuffled)
    assert imagined == construction_grammar_heuristic(sorted(subset))
    assert not set(imagined) & set(subset)


@pytest.mark.parametrize(
    ("method", "coverage_range", "precision_range"),
    [
        pytest.param("cgh", (0.875, 0.875), (56 / 124, 56 / 124), id="cgh"),
        pytest.param("low_coverage", (0.2, 0.7), (0.3, 0.6), id="low_coverage"),
        pytest.param("low_precision", (0.875, 0.9), (0.28, 0.31), id="low_precision"),
        pytest.param("oracle", (1.0, 1.0), (1.0, 1.0), id="oracle"),
        pytest.param("random", (0.0, 0.05), (0.0, 0.05), id="random"),
    ],
)
def test_variant_figures_on_the_train_goals(method, coverage_range, precision_range):
    for seed in SEEDS:
        imagined = make(method, seed).update(TRAIN_GOALS)
        assert coverage_range[0] <= coverage(imagined, TEST_GOALS) <= coverage_range[1]
        assert precision_range[0] - 1e-12 <= precision(imagined, ACHIEVABLE) <= precision_range[1] + 1e-12
        assert not set(imagined) & set(TRAIN_GOALS)


def test_variants_imagine_at_the_pace_of_cgh():
    cgh = construction_grammar_heuristic(TRAIN_GOALS)
    for seed in SEEDS:
        assert len(make("random", seed).update(TRAIN_GOALS)) == len(cgh)
        low_precision = make("low_precision", seed).update(TRAIN_GOALS)
        assert set(cgh) < set(low_precision)
        assert len(low_precision) == len(cgh) + len(set(cgh) - set(TEST_GOALS)) == 192
        assert set(make("low_coverage", seed).update(TRAIN_GOALS)) <= set(cgh)


def test_low_coverage_keeps_about_half():
    sizes = [len(make("low_coverage", seed).update(TRAIN_GOALS)) for seed in range(20)]
    # Binomial(124, 0.5): mean 62, standard deviation 5.6; the mean of 20 runs is within 3 of 62.
    assert abs(np.mean(sizes) - 62) < 3


@pytest.mark.parametrize("seed", SEEDS)
def test_low_coverage_decides_once_per_goal(seed):
    imagination = make("low_coverage", seed)
    fates: dict[str, bool] = {}
    for known in prefixes(TRAIN_GOALS, seed):
        kept = set(imagination.update(known))
        for goal in construction_grammar_heuristic(known):
            assert fates.setdefault(goal, goal in kept) == (goal in kept), goal
        assert kept <= set(construction_grammar_heuristic(known))
    # Asking again with the same known goals changes nothing.
    assert imagination.update(TRAIN_GOALS) == imagination.update(TRAIN_GOALS)


@pytest.mark.parametrize("method", ["random", "low_precision"])
@pytest.mark.parametrize("seed", SEEDS)
def test_random_sentences_are_new_and_stable(method, seed):
    imagination = make(method, seed)
    previous: set[str] = set()
    previous_stood_for: set[str] = set()
    for known in prefixes(TRAIN_GOALS, seed):
        cgh = set(construction_grammar_heuristic(known))
        stood_for = cgh if method == "random" else cgh - set(TEST_GOALS)
        random_goals = set(imagination.update(known)) - cgh
        assert len(random_goals) == len(stood_for)
        assert not random_goals & set(known)
        words = {word for goal in known for word in goal.split()}
        lengths = {len(goal.split()) for goal in known}
        for goal in random_goals:
            assert set(goal.split()) <= words and len(set(goal.split())) == len(goal.split())
            assert len(goal.split()) in lengths
        # A random sentence stays while the CGH goal it stands for is imagined, unless it became known or a CGH goal.
        dropped = previous - random_goals
        assert len(dropped) <= len(previous_stood_for - stood_for) + len(previous & (set(known) | cgh))
        previous, previous_stood_for = random_goals, stood_for
    assert imagination.update(TRAIN_GOALS) == imagination.update(TRAIN_GOALS)


@pytest.mark.parametrize("seed", SEEDS)
def test_random_matches_the_count_of_cgh_on_growing_known_sets(seed):
    imagination = make("random", seed)
    for known in prefixes(TRAIN_GOALS, seed):
        assert len(imagination.update(known)) == len(construction_grammar_heuristic(known))


@pytest.mark.parametrize("seed", SEEDS)
def test_oracle_adds_the_flower_goals_only_once_cgh_found_its_56(seed):
    imagination = make("oracle")
    for known in prefixes(TRAIN_GOALS, seed, n_steps=40):
        imagined = set(imagination.update(known))
        found = set(construction_grammar_heuristic(known)) & set(TEST_GOALS)
        if len(found) < 56:
            assert imagined == found
        else:
            assert imagined == set(TEST_GOALS)
    assert imagined == set(TEST_GOALS)


@pytest.mark.parametrize("method", IMAGINATION_METHODS)
def test_update_only_uses_what_is_known(method):
    # Each imagined set is what a fresh instance imagines from the same known goals, except for
    # decisions drawn earlier (random variants) and the oracle's completion, which only grow with knowledge.
    imagination = make(method, seed=3)
    for known in prefixes(TRAIN_GOALS, seed=3):
        imagined = imagination.update(known)
        assert imagined == sorted(imagined)
        assert not set(imagined) & set(known)
        if method == "cgh":
            assert imagined == construction_grammar_heuristic(known)
        if method in ("cgh", "low_coverage"):
            assert set(imagined) <= set(construction_grammar_heuristic(known))
        if method == "oracle":
            assert set(imagined) <= set(TEST_GOALS)
        assert imagination.imagined_goals == imagined


@pytest.mark.parametrize("method", IMAGINATION_METHODS)
def test_same_seed_same_goals(method):
    runs = []
    for _ in range(2):
        imagination = make(method, seed=7)
        runs.append([imagination.update(known) for known in prefixes(TRAIN_GOALS, seed=7)])
    assert runs[0] == runs[1]
    one_shot = [imagine_goals(TRAIN_GOALS, method, np.random.default_rng(7), TEST_GOALS, TRAIN_GOALS) for _ in range(2)]
    assert one_shot[0] == one_shot[1]


def test_different_seeds_differ():
    assert make("random", 0).update(TRAIN_GOALS) != make("random", 1).update(TRAIN_GOALS)
    assert make("low_coverage", 0).update(TRAIN_GOALS) != make("low_coverage", 1).update(TRAIN_GOALS)


@pytest.mark.parametrize("method", IMAGINATION_METHODS)
def test_pickled_instances_carry_on_identically(method):
    imagination = make(method, seed=11)
    imagination.update(TRAIN_GOALS[:100])
    copy = pickle.loads(pickle.dumps(imagination))
    assert copy.update(TRAIN_GOALS) == imagination.update(TRAIN_GOALS)


def test_one_shot_cgh_matches_the_heuristic():
    assert imagine_goals(TRAIN_GOALS) == construction_grammar_heuristic(TRAIN_GOALS)


def test_tiny_known_sets():
    assert construction_grammar_heuristic([]) == []
    for method in IMAGINATION_METHODS:
        assert make(method).update([]) == []
        assert make(method).update(["go left"]) == []


def test_metrics():
    assert coverage(["a b", "c d"], ["a b", "e f"]) == 0.5
    assert precision(["a b", "c d", "c d"], ["a b"]) == 0.5
    assert precision([], ["a b"]) == 0.0


@pytest.mark.parametrize(
    ("call", "message"),
    [
        pytest.param(
            lambda: GoalImagination("magic"),
            "unknown imagination method 'magic'; choose one of cgh, low_coverage",
            id="method",
        ),
        pytest.param(
            lambda: GoalImagination("oracle", train_goals=TRAIN_GOALS), "'oracle' needs test_goals", id="oracle-test"
        ),
        pytest.param(
            lambda: GoalImagination("oracle", test_goals=TEST_GOALS), "'oracle' needs train_goals", id="oracle-train"
        ),
        pytest.param(lambda: GoalImagination("low_precision"), "'low_precision' needs test_goals", id="low-precision"),
        pytest.param(lambda: GoalImagination("low_precision", test_goals=[]), "got an empty collection", id="empty-test"),
        pytest.param(lambda: imagine_goals(TRAIN_GOALS, "oracle"), "'oracle' needs test_goals", id="one-shot"),
        pytest.param(lambda: construction_grammar_heuristic("go left"), "wrap the single sentence 'go left'", id="string"),
        pytest.param(lambda: construction_grammar_heuristic(["go left", 3]), r"got 3 \(int\)", id="not-a-string"),
        pytest.param(lambda: construction_grammar_heuristic(["go  left"]), "single spaces", id="double-space"),
        pytest.param(lambda: construction_grammar_heuristic(["go left", ""]), "empty goal", id="empty-goal"),
        pytest.param(lambda: GoalImagination().update(["go left", None]), "got None", id="update"),
        pytest.param(lambda: coverage(["go left"], []), "at least one test goal", id="coverage"),
    ],
)
def test_errors(call, message):
    with pytest.raises(ValueError, match=message):
        call()
