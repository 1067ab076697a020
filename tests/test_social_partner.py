import numpy as np
import pytest
from scenes import far_objects, make_object, make_state

from playground_env.grammar import TEST_GOALS, TRAIN_GOALS, parse_goal, true_sentences
from playground_env.objects import CATEGORIES, N_OBJECTS
from playground_env.physics import can_grow
from playground_env.social_partner import ADAPTATION_PLANTS, SocialPartner, grow_plant_scenes

ALL_GOALS = TRAIN_GOALS + TEST_GOALS


def designates(obj, colour, noun):
    colour_ok = colour is None or obj.colour == colour
    return colour_ok and (noun is None or obj.object_type == noun or obj.object_type in CATEGORIES.get(noun, ()))


@pytest.mark.parametrize("goal", ALL_GOALS)
def test_the_organised_scene_contains_what_the_goal_needs(goal):
    sp = SocialPartner()
    rng = np.random.default_rng(abs(hash(goal)) % 2**32)
    predicate, colour, noun = parse_goal(goal)
    for _ in range(20):
        scene = sp.organise_scene(goal, rng)
        assert len(scene) == N_OBJECTS
        positions = np.array([o.position for o in scene])
        assert np.all(np.abs(positions) <= 1.0)
        assert all(np.linalg.norm(a.position - b.position) >= 0.3 for i, a in enumerate(scene) for b in scene[i + 1 :])
        if predicate == "grasp":
            assert designates(scene[0], colour, noun)
        elif predicate == "grow":
            assert scene[0].category in ("animal", "plant") and designates(scene[0], colour, noun)
            assert can_grow(scene[0], scene[1])


def test_random_objects_follow_the_category_then_type_procedure():
    rng = np.random.default_rng(0)
    sp = SocialPartner()
    categories = [o.category for _ in range(3000) for o in sp.organise_scene("go left", rng)]
    shares = {c: categories.count(c) / len(categories) for c in ("animal", "plant", "furniture", "supply")}
    assert shares["animal"] == pytest.approx(0.3, abs=0.02)
    assert shares["plant"] == pytest.approx(0.3, abs=0.02)
    assert shares["furniture"] == pytest.approx(0.2, abs=0.02)
    assert shares["supply"] == pytest.approx(0.2, abs=0.02)


def test_shuffle_objects_moves_the_goal_object():
    rng = np.random.default_rng(0)
    slots = [
        next(
            i
            for i, o in enumerate(SocialPartner(shuffle_objects=True).organise_scene("grasp any door", rng))
            if o.object_type == "door"
        )
        for _ in range(300)
    ]
    assert set(slots) == {0, 1, 2}


def scene_with_held_cat():
    cat = make_object("cat", "red", position=(-0.5, 0.5), held=True)
    return make_state(agent=(-0.5, 0.5), gripper_closed=True, objects=[cat, *far_objects("door", "flower")][:3])


def test_exhaustive_descriptions_are_every_true_train_sentence():
    state = scene_with_held_cat()
    feedback = SocialPartner().describe(state, np.random.default_rng(0))
    assert feedback.present
    assert feedback.descriptions == [s for s in true_sentences(state) if s in TRAIN_GOALS]
    assert "grasp red cat" in feedback.descriptions and "go top left" in feedback.descriptions
    assert set(feedback.descriptions) <= set(TRAIN_GOALS)
    assert feedback.negatives == []


def test_test_sentences_are_never_uttered():
    flower = make_object("flower", "blue", position=(0.0, 0.0), held=True)
    state = make_state(gripper_closed=True, objects=[flower, *far_objects("door", "sofa")][:3])
    feedback = SocialPartner().describe(state, np.random.default_rng(0))
    assert "grasp any flower" in true_sentences(state)
    assert not any("flower" in s for s in feedback.descriptions)
    assert "grasp blue plant" in feedback.descriptions


def test_one_positive_one_negative_mode():
    state = scene_with_held_cat()
    true = set(true_sentences(state))
    rng = np.random.default_rng(0)
    sp = SocialPartner(mode="one_pos_one_neg")
    seen = set()
    for _ in range(200):
        feedback = sp.describe(state, rng)
        assert len(feedback.descriptions) == 1 and len(feedback.negatives) == 1
        assert feedback.descriptions[0] in true and feedback.descriptions[0] in TRAIN_GOALS
        assert feedback.negatives[0] not in true and feedback.negatives[0] in TRAIN_GOALS
        seen.add(feedback.descriptions[0])
    assert len(seen) > 3


@pytest.mark.parametrize("presence", [0.0, 0.1, 1.0])
def test_presence_is_the_probability_of_speaking(presence):
    state = scene_with_held_cat()
    rng = np.random.default_rng(0)
    sp = SocialPartner(presence=presence)
    spoke = [sp.describe(state, rng) for _ in range(2000)]
    assert np.mean([f.present for f in spoke]) == pytest.approx(presence, abs=0.02)
    assert all(f.descriptions == [] for f in spoke if not f.present)


def test_bad_arguments():
    with pytest.raises(ValueError, match="mode"):
        SocialPartner(mode="chatty")
    with pytest.raises(ValueError, match="sp_presence"):
        SocialPartner(presence=1.5)


def test_grow_plant_scenes():
    goals = ["grow red rose", "grow any plant", "grow blue living_thing", "grow any green thing"]
    scenes = grow_plant_scenes(goals, n_per_goal=2, seed=3)
    assert [goal for goal, _ in scenes] == [g for g in goals for _ in range(2)]
    assert scenes[0][1][0] == ("rose", "red")
    for goal, scene in scenes:
        (plant, colour), (water, _), (food, _) = scene
        assert plant in ADAPTATION_PLANTS and water == "water" and food == "food"
        assert colour == {"grow blue living_thing": "blue", "grow any green thing": "green"}.get(goal, colour)
    assert scenes == grow_plant_scenes(goals, n_per_goal=2, seed=3)
    assert "flower" not in ADAPTATION_PLANTS and len(ADAPTATION_PLANTS) == 9
    with pytest.raises(ValueError, match="grow goals"):
        grow_plant_scenes(["grasp red rose"])
