import numpy as np
import pytest
from scenes import make_object

from playground_env.objects import AGENT_SIZE, MAX_GROWN_SIZE, place_objects, sample_object
from playground_env.physics import PlaygroundWorld


def world_with(*objects):
    world = PlaygroundWorld()
    world.reset(list(objects))
    return world


def act(world, dx=0.0, dy=0.0, close=False, times=1):
    for _ in range(times):
        world.step(np.array([dx, dy, 1.0 if close else -1.0]))


def test_move_scales_clips_the_action_and_clips_the_agent_to_the_arena():
    world = world_with(make_object("door", position=(0.9, 0.9)))
    act(world, 1.0, -0.5)
    np.testing.assert_allclose(world.agent_position, [0.15, -0.075])
    act(world, 5.0, 0.0)  # clipped to 1
    np.testing.assert_allclose(world.agent_position, [0.30, -0.075])
    act(world, 1.0, 1.0, times=20)
    np.testing.assert_allclose(world.agent_position, [1.2, 1.2])
    assert world.gripper_closed is False
    act(world, close=True)
    assert world.gripper_closed is True


def test_grasp_needs_touch_and_a_closed_gripper():
    touch = (0.25 + AGENT_SIZE) / 2
    cat = make_object("cat", position=(touch - 0.001 + 0.15, 0.0), size=0.25)
    world = world_with(cat)
    act(world, 1.0, 0.0, close=False)  # touching, gripper open
    assert not cat.held
    act(world, 0.0, 0.0, close=True)
    assert cat.held
    far = make_object("cat", position=(touch + 0.001 + 0.15, 0.0), size=0.25)
    world = world_with(far)
    act(world, 1.0, 0.0, close=True)
    assert not far.held


def test_a_held_object_carried_past_the_object_area_stays_on_the_agent():
    # Objects are placed in [-1, 1]^2, but a carried one is clipped to the agent's [-1.2, 1.2]^2, as in the release.
    cat = make_object("cat", position=(0.0, 0.0))
    world = world_with(cat)
    act(world, close=True)
    assert cat.held
    act(world, 1.0, 0.5, close=True)
    np.testing.assert_allclose(cat.position, [0.15, 0.075])
    act(world, 1.0, 0.0, close=True, times=10)
    np.testing.assert_allclose(world.agent_position, [1.2, 0.075])
    np.testing.assert_allclose(cat.position, world.agent_position)
    # Still within touch: opening the gripper there releases it where the agent stands.
    act(world, close=False)
    assert not cat.held
    np.testing.assert_allclose(cat.position, [1.2, 0.075])


def test_release_needs_touch_so_a_long_move_keeps_the_object():
    cat = make_object("cat", position=(0.0, 0.0), size=0.2)
    world = world_with(cat)
    act(world, close=True)
    # Opening while moving 0.15 * sqrt(2) > touch distance 0.125: the object is not within reach, stays held.
    act(world, 1.0, 1.0, close=False)
    assert cat.held
    np.testing.assert_allclose(cat.position, world.agent_position)
    act(world, 0.0, 0.0, close=False)
    assert not cat.held
    act(world, 1.0, 0.0, close=False)
    np.testing.assert_allclose(cat.position, [0.15, 0.15])


def test_at_most_one_object_is_held_and_scene_order_decides():
    first = make_object("cat", position=(0.05, 0.0), size=0.25)
    second = make_object("dog", position=(-0.05, 0.0), size=0.25)
    world = world_with(first, second)
    act(world, close=True)
    assert first.held and not second.held
    act(world, close=True, times=3)
    assert first.held and not second.held


@pytest.mark.parametrize(
    "living, supply, grows",
    [
        ("cat", "food", True),
        ("cat", "water", True),
        ("rose", "water", True),
        ("rose", "food", False),
        ("door", "water", False),
        ("door", "food", False),
        ("water", "food", False),
        ("cat", "dog", False),
    ],
)
def test_growth_rules(living, supply, grows):
    thing = make_object(living, position=(0.5, 0.5), size=0.2)
    other = make_object(supply, position=(0.5, 0.69), size=0.2)  # in contact: 0.19 < 0.2
    world = world_with(thing, other, make_object("sofa", position=(-0.8, -0.8)))
    act(world)
    assert thing.size == pytest.approx(0.24 if grows else 0.2)
    assert other.size == pytest.approx(0.2)


def test_growth_is_by_0_04_per_step_up_to_0_34():
    cat = make_object("cat", position=(0.5, 0.5), size=0.2)
    food = make_object("food", position=(0.5, 0.5), size=0.2)
    world = world_with(cat, food)
    sizes = []
    for _ in range(6):
        act(world)
        sizes.append(cat.size)
    np.testing.assert_allclose(sizes, [0.24, 0.28, 0.32, MAX_GROWN_SIZE, MAX_GROWN_SIZE, MAX_GROWN_SIZE])


def test_two_supplies_in_contact_grow_a_living_thing_twice_in_one_step():
    cat = make_object("cat", position=(0.5, 0.5), size=0.2)
    world = world_with(cat, make_object("food", position=(0.5, 0.69), size=0.2), make_object("water", position=(0.5, 0.31)))
    act(world)
    assert cat.size == pytest.approx(0.28)
    act(world, times=2)
    assert cat.size == pytest.approx(MAX_GROWN_SIZE)


@pytest.mark.parametrize("far_first, grown", [(False, 0.28), (True, 0.24)], ids=["near-water-first", "far-water-first"])
def test_a_supply_the_first_growth_brings_into_contact_counts_when_checked_after_it(far_first, grown):
    # Water 0.21 from the rose: out of contact at first (0.21 > (0.2 + 0.2) / 2), in contact once the rose grew (0.22).
    near, far = make_object("water", position=(0.0, 0.79), size=0.2), make_object("water", position=(0.21, 0.6), size=0.2)
    rose = make_object("rose", position=(0.0, 0.6), size=0.2)
    world = world_with(rose, *((far, near) if far_first else (near, far)))
    act(world)
    assert rose.size == pytest.approx(grown)


def test_carrying_water_to_a_plant_grows_it():
    water = make_object("water", position=(0.0, 0.0), size=0.2)
    tree = make_object("tree", position=(0.6, 0.0), size=0.2)
    world = world_with(water, tree)
    act(world, close=True)
    act(world, 1.0, 0.0, close=True, times=4)
    assert tree.size > 0.2


def test_pymunk_contacts_agree_with_the_distance_rules():
    rng = np.random.default_rng(0)
    world = PlaygroundWorld()
    n_checked = 0
    for _ in range(2000):
        objects = [sample_object(rng) for _ in range(3)]
        place_objects(objects, rng)
        for obj in objects:
            # Crowd the scene so that contacts are frequent.
            obj.position = rng.uniform(-0.3, 0.3, 2)
        world.reset(objects)
        world.agent_position = rng.uniform(-0.4, 0.4, 2)
        world._sync_agent()
        expected_agent = {
            i for i, o in enumerate(objects) if np.linalg.norm(o.position - world.agent_position) < (o.size + AGENT_SIZE) / 2
        }
        assert world.touched_by_agent() == expected_agent
        for i, o in enumerate(objects):
            expected = {
                j for j, p in enumerate(objects) if j != i and np.linalg.norm(o.position - p.position) < (o.size + p.size) / 2
            }
            assert world.touching(i) == expected
            n_checked += len(expected)
    assert n_checked > 1000
