"""Hand-built Playground scenes and states for tests."""

from __future__ import annotations

import copy

import numpy as np

from playground_env.objects import SceneObject, observe, sample_rgb

RNG = np.random.default_rng(0)


def make_object(object_type: str, colour: str = "red", position=(0.5, 0.5), size: float = 0.25, held: bool = False):
    return SceneObject(object_type, colour, sample_rgb(colour, RNG), np.array(position, dtype=float), size, held)


def make_state(agent=(0.0, 0.0), gripper_closed=False, objects=(), initial_objects=None, initial_agent=(0.0, 0.0)):
    """A 240-value state [o_t, o_t - o_0]; the initial scene defaults to the same objects, unheld and as they are."""
    objects = list(objects)
    if initial_objects is None:
        initial_objects = [copy.deepcopy(o) for o in objects]
        for o in initial_objects:
            o.held = False
    current = observe(np.array(agent), gripper_closed, objects)
    initial = observe(np.array(initial_agent), False, initial_objects)
    return np.concatenate([current, current - initial]).astype(np.float32)


def far_objects(*types: str) -> list[SceneObject]:
    """Objects of these types (blue) far from each other and from the agent's start."""
    positions = [(-0.8, 0.8), (0.8, -0.8), (0.8, 0.8)]
    return [make_object(t, "blue", positions[i]) for i, t in enumerate(types)]
