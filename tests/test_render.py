import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import pickle
import subprocess
import sys
import time

import numpy as np
import pygame
import pytest
from gymnasium.error import DependencyNotInstalled

from playground_env.objects import AGENT_BOUND, SceneObject
from playground_env.render import SP_LINES, Renderer, _font, _wrap, draw_scene, world_to_pixel

SIZE = 600
SCALE = world_to_pixel((1.0, 0.0), SIZE)[1] - world_to_pixel((0.0, 0.0), SIZE)[1]  # pixels per world unit
DARK_BLUE = (0.1, 0.1, 0.85)
LIGHT_RED = (0.95, 0.5, 0.52)
LIGHT_GREEN = (0.5, 0.9, 0.45)
DESCRIPTIONS = ["go bottom", "go right", "grasp any dog", "grasp any red thing", "grasp red dog"]


def make_object(object_type: str, rgb: tuple[float, float, float], x: float, y: float, size: float = 0.3, held: bool = False):
    return SceneObject(object_type, "red", np.array(rgb), np.array([x, y]), size, held=held)


def pixel_of(x: float, y: float) -> tuple[int, int]:
    """(row, column) of a world point."""
    return world_to_pixel((x, y), SIZE)


def scene(held: bool = False) -> list[SceneObject]:
    return [
        make_object("dog", LIGHT_RED, 0.5, -0.3, held=held),
        make_object("carnivorous", DARK_BLUE, -0.6, 0.6),
        make_object("water", LIGHT_GREEN, 0.3, 0.6, size=0.2),
    ]


def frame(objects=None, agent=(-1.0, -1.0), closed=False, goal="grasp red dog", descriptions=None) -> np.ndarray:
    return draw_scene(scene() if objects is None else objects, np.array(agent), closed, goal, descriptions, size=SIZE)


def test_frame_shape_and_dtype_fixed_over_an_episode():
    during, end = frame(), frame(descriptions=DESCRIPTIONS)
    assert during.dtype == np.uint8
    assert during.ndim == 3 and during.shape[1:] == (SIZE, 3)
    assert during.shape[0] > SIZE  # room for the text panel
    # Video recorders need every frame of an episode to have one shape.
    assert end.shape == during.shape
    assert during.flags.writeable


@pytest.mark.parametrize("index", [0, 1, 2], ids=["light-red", "dark-blue", "light-green"])
def test_disc_has_the_objects_rgb(index):
    objects = scene()
    image = frame(objects)
    obj = objects[index]
    expected = np.round(obj.rgb * 255)
    row, column = pixel_of(*obj.position)
    radius = obj.size / 2 * SCALE
    # Just inside the rim above and below the centre: the label runs horizontally through the centre.
    for dy in (-0.75 * radius, 0.75 * radius):
        np.testing.assert_allclose(image[round(row + dy), column], expected, atol=2)


def test_disc_has_its_true_diameter():
    obj = make_object("dog", DARK_BLUE, 0.0, -0.5, size=0.24)
    image = frame([obj], goal="")
    row, column = pixel_of(0.0, -0.5)
    blue = np.all(np.abs(image[:SIZE, column].astype(int) - np.round(obj.rgb * 255)) <= 2, axis=-1)
    first, last = np.flatnonzero(blue)[[0, -1]]
    # The fill and its 1-pixel rim above and below span the diameter (the label hides the middle).
    assert abs(last - first + 1 + 2 - 0.24 * SCALE) <= 2
    assert abs((first + last) / 2 - row) <= 1


def test_held_object_is_marked():
    def with_held(held: bool) -> np.ndarray:
        # A held object sits under the agent, as in the env.
        return frame(scene(held=held), agent=(0.5, -0.3), closed=True)

    held, unheld = with_held(True), with_held(False)
    assert not np.array_equal(held, unheld)
    row, column = pixel_of(0.5, -0.3)
    just_outside = round(row - 0.15 * SCALE - 2)  # 2 px above the disc's top edge
    assert held[just_outside, column].max() < 80  # a dark ring
    assert unheld[just_outside, column].min() > 200  # the floor


def test_gripper_state_is_visible():
    open_, closed = frame(agent=(-0.5, -0.5), closed=False), frame(agent=(-0.5, -0.5), closed=True)
    row, column = pixel_of(-0.5, -0.5)
    assert open_[row, column].min() > 200  # hollow ring
    assert closed[row, column].max() < 80  # filled disc
    assert np.array_equal(open_[SIZE:], closed[SIZE:])


def test_world_y_up_is_image_up_and_x_right_is_image_right():
    objects = [make_object("dog", DARK_BLUE, 0.7, 0.8), make_object("cat", LIGHT_GREEN, -0.7, -0.8)]
    image = frame(objects, goal="").astype(int)

    def centroid(rgb) -> np.ndarray:
        mask = np.all(np.abs(image - np.round(np.array(rgb) * 255)) <= 2, axis=-1)
        return np.argwhere(mask).mean(axis=0)  # (row, column)

    top_right, bottom_left = centroid(DARK_BLUE), centroid(LIGHT_GREEN)
    assert top_right[0] < bottom_left[0]
    assert top_right[1] > bottom_left[1]
    np.testing.assert_allclose(top_right, pixel_of(0.7, 0.8), atol=1.5)


def test_descriptions_only_in_the_panel_and_only_at_the_end():
    during, end, silent = frame(), frame(descriptions=DESCRIPTIONS), frame(descriptions=[])
    np.testing.assert_array_equal(during[:SIZE], end[:SIZE])  # the arena is untouched
    assert not np.array_equal(during, end)
    assert not np.array_equal(during, silent)  # "SP: (nothing)" is drawn
    assert not np.array_equal(end, silent)
    assert not np.array_equal(frame(goal="go left"), frame(goal="go right"))


def test_long_feedback_wraps_and_counts_what_does_not_fit():
    pygame.font.init()
    font = _font(18)
    items = [f"grasp any red thing {i}" for i in range(60)]
    lines = _wrap(items, font, 500, SP_LINES)
    assert len(lines) == SP_LINES
    assert all(font.size(line)[0] <= 500 for line in lines)
    shown = sum(line.count("grasp") for line in lines)
    assert lines[-1].endswith(f"... (+{len(items) - shown} more)")
    assert _wrap(items[:2], font, 500, SP_LINES) == ["grasp any red thing 0, grasp any red thing 1"]


def test_too_small_a_frame_is_refused():
    with pytest.raises(ValueError, match="size >= "):
        draw_scene(scene(), np.zeros(2), False, "", size=16)


def test_import_does_not_import_pygame():
    code = "import sys, playground_env.render; assert 'pygame' not in sys.modules, 'pygame was imported'"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_missing_pygame_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)  # makes `import pygame` raise ImportError
    with pytest.raises(DependencyNotInstalled, match=r"sb3-imagine\[render\]"):
        frame()


def test_human_renderer_shows_frames_and_closes():
    renderer = Renderer(fps=1000)
    image = frame()
    renderer.show(image)
    window = pygame.display.get_surface()
    assert window.get_size() == (SIZE, image.shape[0])
    np.testing.assert_array_equal(pygame.surfarray.array3d(window).transpose(1, 0, 2), image)
    renderer.show(frame(closed=True))
    # An env in human mode must still pickle (vectorised envs, deepcopy).
    assert pickle.loads(pickle.dumps(renderer)).fps == 1000
    renderer.close()
    assert not pygame.display.get_init()
    renderer.close()  # closing twice is harmless
    renderer.show(image)  # and a closed renderer reopens
    assert pygame.display.get_init()
    renderer.close()


def test_human_renderer_without_a_display_warns_once_and_does_not_wait():
    renderer = Renderer(fps=2)  # 4 frames held to 2 per second would take 1.5 s
    image = frame()
    start = time.perf_counter()
    with pytest.warns(UserWarning, match="no display") as warned:
        for _ in range(4):
            renderer.show(image)
    assert time.perf_counter() - start < 1.0
    assert len([w for w in warned if "no display" in str(w.message)]) == 1
    renderer.close()


def test_renderer_rejects_a_bad_frame_rate():
    with pytest.raises(ValueError, match="fps"):
        Renderer(fps=0)


def test_world_to_pixel_maps_the_arena_into_the_square():
    top_left, bottom_right = (
        world_to_pixel((-AGENT_BOUND, AGENT_BOUND), SIZE),
        world_to_pixel((AGENT_BOUND, -AGENT_BOUND), SIZE),
    )
    assert 0 < top_left[0] == top_left[1] < 0.05 * SIZE
    assert 0.95 * SIZE < bottom_right[0] == bottom_right[1] < SIZE
    assert world_to_pixel((0.0, 0.0), SIZE) == (SIZE // 2, SIZE // 2)


def test_agent_on_the_edge_is_drawn_whole():
    image = frame(agent=(AGENT_BOUND, AGENT_BOUND), closed=True)
    row, column = pixel_of(AGENT_BOUND, AGENT_BOUND)
    radius = round(0.018 * SIZE)
    # The filled disc is dark on all four sides, wall included.
    for dr, dc in ((-radius + 2, 0), (radius - 2, 0), (0, -radius + 2), (0, radius - 2)):
        assert image[row + dr, column + dc].max() < 80
