"""The Playground's world: the agent, its gripper and the objects, on a pymunk space.

pymunk is the contact layer. Every body is kinematic and every shape a sensor, so the space
detects overlaps without any collision response: the agent never pushes objects and objects may
overlap (docs/environment.md). The rules themselves (move, grow, grasp, carry) are the
reference's, applied object by object in scene order, and a test checks that pymunk's contact
queries agree with the distance rules they stand for.
"""

from __future__ import annotations

import numpy as np
import pymunk

from playground_env.objects import (
    AGENT_BOUND,
    AGENT_SIZE,
    GROWTH,
    MAX_GROWN_SIZE,
    MOVE_SCALE,
    SceneObject,
)

_GROWING_CATEGORIES = ("animal", "plant")


def can_grow(living: SceneObject, supply: SceneObject) -> bool:
    """Whether contact with ``supply`` makes ``living`` grow: animals eat food or drink water, plants need water."""
    if living.category == "animal":
        return supply.category == "supply"
    if living.category == "plant":
        return supply.object_type == "water"
    return False


class PlaygroundWorld:
    """The agent and the objects of one scene, and the dynamics of one step.

    Attributes read by the env: ``agent_position`` (x, y), ``gripper_closed`` and ``objects``
    (the :class:`SceneObject` records, updated in place).
    """

    def __init__(self) -> None:
        self.space = pymunk.Space()
        self._agent_body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self._agent_shape = pymunk.Circle(self._agent_body, AGENT_SIZE / 2)
        self._agent_shape.sensor = True
        self.space.add(self._agent_body, self._agent_shape)
        self._object_bodies: list[pymunk.Body] = []
        self._object_shapes: list[pymunk.Circle] = []
        self._shape_index: dict[pymunk.Shape, int] = {}
        self.agent_position = np.zeros(2)
        self.gripper_closed = False
        self.objects: list[SceneObject] = []

    def reset(self, objects: list[SceneObject]) -> None:
        """Start a scene: the agent at (0, 0) with the gripper open, and these objects."""
        self.space.remove(*self._object_bodies, *self._object_shapes)
        self.objects = objects
        self._object_bodies, self._object_shapes = [], []
        for obj in objects:
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            shape = pymunk.Circle(body, obj.size / 2)
            shape.sensor = True
            self.space.add(body, shape)
            self._object_bodies.append(body)
            self._object_shapes.append(shape)
        self._shape_index = {shape: i for i, shape in enumerate(self._object_shapes)}
        for i in range(len(objects)):
            self._sync_object(i)
        self.agent_position = np.zeros(2)
        self.gripper_closed = False
        self._sync_agent()

    def step(self, action: np.ndarray) -> None:
        """Apply one (already validated) action, in the reference's order (docs/environment.md, "Dynamics")."""
        action = np.clip(action, -1.0, 1.0)
        self.agent_position = np.clip(self.agent_position + MOVE_SCALE * action[:2], -AGENT_BOUND, AGENT_BOUND)
        self.gripper_closed = bool(action[2] > 0)
        self._sync_agent()
        touched_by_agent = self.touched_by_agent()
        for i, obj in enumerate(self.objects):
            if obj.category in _GROWING_CATEGORIES and self._grow(i):
                # A bigger object may now reach the agent; nothing else changed since the last query.
                touched_by_agent = self.touched_by_agent()
            touched = i in touched_by_agent
            if not obj.held and touched and self.gripper_closed and not any(o.held for o in self.objects):
                obj.held = True
            elif obj.held and touched and not self.gripper_closed:
                obj.held = False
            if obj.held:
                obj.position = self._carried_position()
                self._sync_object(i)

    def _grow(self, index: int) -> bool:
        """Grow object ``index`` by ``GROWTH`` for each supply it touches that feeds it; whether it grew.

        As in the reference release, the supplies are checked one after another in scene order, each against the
        size already grown: two supplies in contact grow it twice, and a supply that the first growth brings into
        contact counts in the same step.
        """
        obj, grew = self.objects[index], False
        touching = self.touching(index)
        for j, other in enumerate(self.objects):
            if j in touching and can_grow(obj, other):
                obj.size = min(obj.size + GROWTH, MAX_GROWN_SIZE)
                self._sync_object(index)
                touching, grew = self.touching(index), True
        return grew

    def _carried_position(self) -> np.ndarray:
        """Where a held object sits: on the agent, clipped to the agent's arena (the reference release clips every
        move of an object to [-1.2, 1.2]^2), so it never lags behind the agent near the border."""
        return np.clip(self.agent_position, -AGENT_BOUND, AGENT_BOUND)

    def touched_by_agent(self) -> set[int]:
        """Objects whose disc overlaps the agent's: centre distance < (object size + agent size) / 2."""
        return {self._shape_index[hit.shape] for hit in self.space.shape_query(self._agent_shape)}

    def touching(self, index: int) -> set[int]:
        """Objects in contact with object ``index``: centre distance < (size_1 + size_2) / 2."""
        hits = self.space.shape_query(self._object_shapes[index])
        return {self._shape_index[hit.shape] for hit in hits if hit.shape is not self._agent_shape}

    def _sync_agent(self) -> None:
        self._agent_body.position = (float(self.agent_position[0]), float(self.agent_position[1]))
        self.space.reindex_shapes_for_body(self._agent_body)

    def _sync_object(self, index: int) -> None:
        obj, shape = self.objects[index], self._object_shapes[index]
        self._object_bodies[index].position = (float(obj.position[0]), float(obj.position[1]))
        if shape.radius != obj.size / 2:
            shape.unsafe_set_radius(obj.size / 2)
        self.space.reindex_shapes_for_body(self._object_bodies[index])
