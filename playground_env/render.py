"""Drawing the Playground: frames for ``render_mode="rgb_array"`` and a window for ``render_mode="human"``.

pygame is an optional extra (``sb3-imagine[render]``) imported only when something is drawn, so the env
works and pickles without it (docs/environment.md). Frames are drawn on an off-screen
``pygame.Surface``, so ``rgb_array`` needs no display; only :class:`Renderer` opens a window.

A frame is the arena seen from above (world y up is image up) with a text panel under it: the goal
sentence, and at the end of an episode what the social partner said. The panel has a fixed height, so
every frame of an episode has the same shape (video recorders need that).
"""

from __future__ import annotations

import functools
import os
import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from gymnasium.error import DependencyNotInstalled

from playground_env.objects import AGENT_BOUND, OBJECT_BOUND, SceneObject

if TYPE_CHECKING:
    import pygame

Colour = tuple[int, int, int]

WALL_COLOUR: Colour = (170, 170, 166)  # a margin around the arena, where nothing can be
ARENA_COLOUR: Colour = (214, 214, 210)  # where only the agent can go, [-1.2, 1.2]^2 outside [-1, 1]^2
OBJECT_AREA_COLOUR: Colour = (250, 250, 246)  # [-1, 1]^2, where objects are placed
GUIDE_COLOUR: Colour = (226, 226, 222)  # the x = 0 and y = 0 lines that the go-zones are read from
BORDER_COLOUR: Colour = (150, 150, 146)
PANEL_COLOUR: Colour = (255, 255, 255)
INK: Colour = (25, 25, 25)
PAPER: Colour = (255, 255, 255)
SP_INK: Colour = (20, 60, 150)
MIN_SIZE = 64
# SDL's video drivers that show nothing: the one SDL falls back to on a machine without a display, and the one asked
# for with SDL_VIDEODRIVER=dummy (tests, CI).
HEADLESS_DRIVERS = ("offscreen", "dummy")
SP_LINES = 6  # lines reserved for the social partner's words; longer feedback ends in "... (+n more)"


def require_pygame() -> None:
    """Raise :class:`gymnasium.error.DependencyNotInstalled`, saying how to install pygame, unless it imports.

    The env calls it when it is made with a render mode, so the error comes before anything else is loaded.
    """
    _import_pygame()


def _import_pygame() -> Any:
    """Import pygame (and its font module), or tell the user how to install it."""
    # pygame prints a banner on import unless told not to; a library must not print.
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError as e:
        raise DependencyNotInstalled(
            'pygame is not installed, and rendering the Playground needs it: run `pip install "sb3-imagine[render]"`'
        ) from e
    if not pygame.font.get_init():
        pygame.font.init()
        # Fonts and surfaces made before a pygame.quit() are dead; start the caches afresh.
        _font.cache_clear()
        _text.cache_clear()
        _background.cache_clear()
        _canvas.cache_clear()
    return pygame


class _Layout:
    """Pixel geometry of a frame whose arena (with its wall) is ``size`` x ``size`` pixels.

    :param size: width of the frame and side of the square arena, in pixels
    """

    def __init__(self, size: int) -> None:
        self.size = size
        self.label_px = max(10, round(size * 0.036))
        self.caption_px = max(10, round(size * 0.04))
        self.sp_px = max(9, round(size * 0.03))
        self.margin = max(3, round(size * 0.015))
        self.sp_line_height = round(self.sp_px * 0.95)
        self.panel_height = 3 * self.margin + self.caption_px + SP_LINES * self.sp_line_height
        self.height = size + self.panel_height
        self.outline = max(1, round(size / 300))
        self.held_outline = max(3, round(size / 120))
        # The agent is 0.05 wide (6 px at 600): drawn about twice that, so that its gripper reads.
        self.agent_radius = max(4, round(size * 0.018))
        self.jaw_width = max(2, round(size / 200))
        # A wall as thick as the drawn agent, so that an agent on the arena's edge is seen whole.
        self.wall = self.agent_radius + 3 * self.jaw_width
        self.scale = (size - 2 * self.wall) / (2 * AGENT_BOUND)  # pixels per world unit

    def to_pixels(self, position: Sequence[float] | np.ndarray) -> tuple[int, int]:
        """World (x, y) to pixel (column, row); the row grows downwards, so world y is negated."""
        x, y = float(position[0]), float(position[1])
        return self.wall + round((x + AGENT_BOUND) * self.scale), self.wall + round((AGENT_BOUND - y) * self.scale)


@functools.lru_cache(maxsize=8)
def _layout(size: int) -> _Layout:
    return _Layout(size)


def world_to_pixel(position: Sequence[float] | np.ndarray, size: int = 600) -> tuple[int, int]:
    """Where a world point lands in a frame of :func:`draw_scene`, to overlay drawings on it.

    :param position: world (x, y)
    :param size: the ``size`` the frame was drawn with
    :return: (row, column) of the pixel, the order in which the frame is indexed
    """
    column, row = _layout(size).to_pixels(position)
    return row, column


@functools.lru_cache(maxsize=16)
def _font(px: int) -> pygame.font.Font:
    # pygame's default font, so no font file has to ship with the package.
    return _import_pygame().font.Font(None, px)


@functools.lru_cache(maxsize=1024)
def _text(text: str, px: int, colour: Colour, halo: Colour | None = None) -> pygame.Surface:
    """Rendered text, with a 1-pixel halo of another colour where it must read on any background."""
    pygame = _import_pygame()
    font = _font(px)
    core = font.render(text, True, colour)
    if halo is None:
        return core
    ring = font.render(text, True, halo)
    out = pygame.Surface((core.get_width() + 2, core.get_height() + 2), pygame.SRCALPHA)
    for dx in (0, 1, 2):
        for dy in (0, 1, 2):
            out.blit(ring, (dx, dy))
    out.blit(core, (1, 1))
    return out


@functools.lru_cache(maxsize=8)
def _canvas(size: int) -> pygame.Surface:
    """The surface that frames of this size are drawn on, reused: blitting onto it beats a fresh copy."""
    return _import_pygame().Surface((size, _layout(size).height))


@functools.lru_cache(maxsize=8)
def _background(size: int) -> pygame.Surface:
    """The empty arena and the blank text panel, drawn once per size and copied into every frame."""
    pygame = _import_pygame()
    layout = _layout(size)
    surface = pygame.Surface((size, layout.height))
    surface.fill(PANEL_COLOUR)
    surface.fill(WALL_COLOUR, pygame.Rect(0, 0, size, size))
    surface.fill(ARENA_COLOUR, pygame.Rect(layout.wall, layout.wall, size - 2 * layout.wall, size - 2 * layout.wall))
    left, top = layout.to_pixels((-OBJECT_BOUND, OBJECT_BOUND))
    right, bottom = layout.to_pixels((OBJECT_BOUND, -OBJECT_BOUND))
    object_area = pygame.Rect(left, top, right - left, bottom - top)
    surface.fill(OBJECT_AREA_COLOUR, object_area)
    centre_x, centre_y = layout.to_pixels((0.0, 0.0))
    pygame.draw.line(surface, GUIDE_COLOUR, (centre_x, top), (centre_x, bottom), layout.outline)
    pygame.draw.line(surface, GUIDE_COLOUR, (left, centre_y), (right, centre_y), layout.outline)
    pygame.draw.rect(surface, BORDER_COLOUR, object_area, layout.outline)
    return surface


def _rgb255(rgb: Sequence[float] | np.ndarray) -> Colour:
    r, g, b = (round(float(np.clip(c, 0.0, 1.0)) * 255) for c in rgb)
    return r, g, b


def _draw_object(surface: pygame.Surface, obj: SceneObject, layout: _Layout) -> None:
    """A disc of the object's true diameter in its RGB colour; a thick dark ring when it is held."""
    pygame = _import_pygame()
    centre = layout.to_pixels(obj.position)
    radius = max(1, round(obj.size / 2 * layout.scale))
    colour = _rgb255(obj.rgb)
    pygame.draw.circle(surface, colour, centre, radius)
    if obj.held:
        pygame.draw.circle(surface, INK, centre, radius + layout.held_outline, layout.held_outline)
    else:
        # A rim darker than the fill, so light shades stand out on the light floor.
        rim = (colour[0] * 3 // 5, colour[1] * 3 // 5, colour[2] * 3 // 5)
        pygame.draw.circle(surface, rim, centre, radius, layout.outline)


def _draw_label(surface: pygame.Surface, obj: SceneObject, layout: _Layout) -> None:
    """The type name centred on the disc, light ink on dark shades and dark ink on light ones, haloed."""
    column, row = layout.to_pixels(obj.position)
    if obj.held:
        # The agent sits on a held object's centre: name it just under its ring, on the floor.
        label = _text(obj.object_type, layout.label_px, INK, PAPER)
        radius = round(obj.size / 2 * layout.scale) + layout.held_outline
        surface.blit(label, label.get_rect(midtop=(column, row + radius)))
        return
    r, g, b = (float(c) for c in obj.rgb)
    dark_shade = 0.299 * r + 0.587 * g + 0.114 * b < 0.5  # perceived luminance (ITU-R BT.601)
    ink, halo = (PAPER, INK) if dark_shade else (INK, PAPER)
    label = _text(obj.object_type, layout.label_px, ink, halo)
    surface.blit(label, label.get_rect(center=(column, row)))


def _draw_agent(
    surface: pygame.Surface, position: Sequence[float] | np.ndarray, gripper_closed: bool, layout: _Layout
) -> None:
    """The agent, larger than scale: open gripper = hollow ring with jaws apart, closed = filled disc with jaws shut."""
    pygame = _import_pygame()
    column, row = layout.to_pixels(position)
    radius = layout.agent_radius
    if gripper_closed:
        pygame.draw.circle(surface, INK, (column, row), radius)
        jaw_offset = radius
    else:
        pygame.draw.circle(surface, PAPER, (column, row), radius)
        pygame.draw.circle(surface, INK, (column, row), radius, max(2, layout.held_outline - 1))
        jaw_offset = radius + 2 * layout.jaw_width
    jaw_height = round(radius * 1.6)
    # Two jaws outside the disc, left and right of it.
    for jaw_column in (column - jaw_offset - layout.jaw_width, column + jaw_offset):
        jaw = pygame.Rect(jaw_column, row - jaw_height // 2, layout.jaw_width, jaw_height)
        pygame.draw.rect(surface, INK, jaw)


def _wrap(items: list[str], font: pygame.font.Font, width: int, max_lines: int) -> list[str]:
    """Pack comma-separated items greedily into lines of at most ``width`` pixels, never splitting one.

    What does not fit in ``max_lines`` is counted at the end of the last line: "... (+n more)".
    """
    pieces = [f"{item}," for item in items[:-1]] + items[-1:]
    lines: list[list[str]] = [[]]
    for piece in pieces:
        if lines[-1] and font.size(" ".join([*lines[-1], piece]))[0] > width:
            lines.append([])
        lines[-1].append(piece)
    if len(lines) > max_lines:
        lines = lines[:max_lines]
        n_left_out = len(pieces) - sum(len(line) for line in lines)
        last = lines[-1]
        # Make room on the last line for the count of what was left out.
        while len(last) > 1 and font.size(" ".join(last) + f" ... (+{n_left_out} more)")[0] > width:
            last.pop()
            n_left_out += 1
        last.append(f"... (+{n_left_out} more)")
    return [" ".join(line) for line in lines]


def _draw_panel(surface: pygame.Surface, goal: str, descriptions: list[str] | None, layout: _Layout) -> None:
    """The goal as a caption, then the social partner's words (only once it has spoken)."""
    row = layout.size + layout.margin
    caption = f"Goal: {goal}" if goal else "Goal: (none)"
    surface.blit(_text(caption, layout.caption_px, INK), (layout.margin, row))
    if descriptions is None:
        return
    row += layout.caption_px + layout.margin
    font = _font(layout.sp_px)
    prefix = _text("SP:", layout.sp_px, SP_INK)
    surface.blit(prefix, (layout.margin, row))
    # Every line starts under the first description, right of the "SP:" prefix.
    column = layout.margin + prefix.get_width() + font.size(" ")[0]
    lines = _wrap(descriptions, font, layout.size - column - layout.margin, SP_LINES) if descriptions else ["(nothing)"]
    for line in lines:
        surface.blit(font.render(line, True, SP_INK), (column, row))
        row += layout.sp_line_height


def draw_scene(
    objects: Sequence[SceneObject],
    agent_position: Sequence[float] | np.ndarray,
    gripper_closed: bool,
    goal: str,
    descriptions: Sequence[str] | None = None,
    size: int = 600,
) -> np.ndarray:
    """Draw one frame of the Playground.

    The arena [-1.2, 1.2]^2 fills a ``size`` x ``size`` square inside a thin wall (world y up is image
    up, see :func:`world_to_pixel`), with the object area [-1, 1]^2 lighter. Each object is a disc of its
    true diameter in its RGB colour, labelled with its type; the held object has a thick dark ring. The
    agent is drawn larger than its true 0.05 so that its gripper shows: a hollow ring with jaws apart
    when open, a filled disc with jaws shut when closed. Under the arena, a panel of fixed height shows
    the goal and, when ``descriptions`` is given (the end of an episode), the social partner's words.

    :param objects: the scene, drawn in order (the held object last, so it lies on top)
    :param agent_position: the agent's (x, y), in [-1.2, 1.2]^2
    :param gripper_closed: whether the gripper is closed
    :param goal: the goal sentence, "" for none
    :param descriptions: what the social partner said at the end of the episode, or None during it
    :param size: width of the frame in pixels (the frame is taller, by the text panel)
    :return: the frame, shape (height, size, 3), dtype uint8
    """
    if size < MIN_SIZE:
        raise ValueError(f"size={size} pixels is too small to draw the Playground legibly; use size >= {MIN_SIZE}")
    layout = _layout(size)
    surface = _canvas(size)
    surface.blit(_background(size), (0, 0))
    ordered = [obj for obj in objects if not obj.held] + [obj for obj in objects if obj.held]
    for obj in ordered:
        _draw_object(surface, obj, layout)
    # Labels after every disc, so that overlapping objects do not hide each other's names.
    for obj in ordered:
        _draw_label(surface, obj, layout)
    _draw_agent(surface, agent_position, gripper_closed, layout)
    _draw_panel(surface, goal, None if descriptions is None else list(descriptions), layout)
    pygame = _import_pygame()
    # Row-major RGB bytes are the (height, width, 3) layout already, twice as fast as surfarray's
    # transpose; the copy makes the frame writable and independent of the reused canvas.
    pixels = np.frombuffer(pygame.image.tobytes(surface, "RGB"), dtype=np.uint8)
    return pixels.reshape(layout.height, size, 3).copy()


class Renderer:
    """A pygame window that shows Playground frames at a limited rate (``render_mode="human"``).

    The window opens on the first :meth:`show`, so creating a renderer needs neither pygame nor a display. Without
    a display (SDL's ``offscreen`` or ``dummy`` video driver) nothing is seen, so frames are not held back to the
    frame rate, and a warning says so once: an episode takes the time to draw it, not 5 seconds.

    :param fps: the most frames per second to show (the env's ``metadata["render_fps"]``)
    :param caption: the window title
    """

    def __init__(self, fps: int, caption: str = "Playground") -> None:
        if fps <= 0:
            raise ValueError(f"fps must be a positive number of frames per second, got {fps}")
        self.fps = fps
        self.caption = caption
        self._window: pygame.Surface | None = None
        self._clock: pygame.time.Clock | None = None
        self._headless = False

    def show(self, frame: np.ndarray) -> None:
        """Show a frame from :func:`draw_scene`, then wait as long as the frame rate asks.

        :param frame: an RGB image, shape (height, width, 3), dtype uint8
        """
        pygame = _import_pygame()
        height, width = frame.shape[:2]
        if self._window is None or self._clock is None or self._window.get_size() != (width, height):
            pygame.display.init()
            pygame.display.set_caption(self.caption)
            self._window = pygame.display.set_mode((width, height))
            self._clock = pygame.time.Clock()
            self._headless = pygame.display.get_driver() in HEADLESS_DRIVERS
            if self._headless:
                warnings.warn(
                    f"no display: pygame's {pygame.display.get_driver()!r} video driver shows no window, so frames are "
                    "not held to the frame rate; render_mode='rgb_array' keeps them (rl_zoo3's enjoy: --no-render)",
                    UserWarning,
                    stacklevel=3,
                )
        # (height, width, 3) -> (width, height, 3), the order surfarray indexes in.
        pygame.surfarray.blit_array(self._window, frame.transpose(1, 0, 2))
        # Without pumping events the OS deems the window frozen.
        pygame.event.pump()
        pygame.display.flip()
        if not self._headless:
            self._clock.tick(self.fps)

    def close(self) -> None:
        """Close the window, if one is open; a later :meth:`show` opens a new one."""
        if self._window is None:
            return
        import pygame

        pygame.display.quit()
        self._window = None
        self._clock = None

    def __getstate__(self) -> dict[str, Any]:
        # A window cannot be pickled; a copied env opens its own on its first frame.
        return {**self.__dict__, "_window": None, "_clock": None}
