"""Foxglove well-known messages for one logged env: the 3-D scene, the transforms and the camera frames.

Each logged env gets its own fixed frame ``env<i>``, placed side by side under ``world`` so several envs
can be watched in one 3-D panel; the robot frame ``env<i>/robot`` follows the robot (x along its forward
vector f = unit(C − robot), z up), and ``env<i>/camera`` is the first-person camera in the optical
convention (z forward, x right, y down) of SPEC §6. Every topic is complete in itself at each message, so
Foxglove shows the right picture after a seek, when it replays only the latest message of each topic.

Messages are built from templates and serialized in the writer thread; nothing here touches torch.
"""

from __future__ import annotations

import math

import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from gj_warp.episodes.schema import env_frame

ROBOT_RADIUS, ROBOT_HEIGHT = 0.25, 1.0
HUMAN_RADIUS, HUMAN_HEIGHT = 0.28, 1.27
CAMERA_HEIGHT, CAMERA_AHEAD = 1.0, 0.1
ENV_SPACING_MARGIN = 10.0
TRAIL_EVERY = 6
"""The robot's trail gets a point every TRAIL_EVERY steps (10 Hz), which keeps it a small message."""

# SPEC §6: human 0 blue, human 1 green, further humans in other distinct colours.
HUMAN_COLORS = (
    (0.20, 0.40, 0.90), (0.20, 0.70, 0.30), (0.90, 0.50, 0.10), (0.70, 0.25, 0.75),
    (0.90, 0.80, 0.15), (0.15, 0.75, 0.80), (0.85, 0.25, 0.25), (0.55, 0.40, 0.25),
)
ROBOT_COLOR = (0.85, 0.85, 0.88)
FLOOR_COLOR, WALL_COLOR, RING_COLOR = (0.92, 0.91, 0.88), (0.6, 0.6, 0.62), (1.0, 0.6, 0.0)

# Robot frame (x forward, y left, z up) -> optical frame (z forward, x right, y down).
OPTICAL_ROTATION = (-0.5, 0.5, -0.5, 0.5)


def _set_color(color, rgb, alpha=1.0):
    color.r, color.g, color.b, color.a = rgb[0], rgb[1], rgb[2], alpha


def _set_yaw(orientation, yaw: float):
    orientation.x, orientation.y = 0.0, 0.0
    orientation.z, orientation.w = math.sin(0.5 * yaw), math.cos(0.5 * yaw)


def _set_time(stamp, time_ns: int):
    stamp.seconds, stamp.nanos = divmod(time_ns, 1_000_000_000)


def robot_yaw(robot_pos, center) -> float:
    """Heading of the robot's forward vector f = unit(C − robot) (SPEC §2); 0 when it sits on C."""
    dx, dy = float(center[0] - robot_pos[0]), float(center[1] - robot_pos[1])
    return math.atan2(dy, dx) if dx * dx + dy * dy > 1e-12 else 0.0


class EnvScene:
    """Builds the Foxglove messages of one logged env (its slot is its position among the logged envs)."""

    def __init__(self, env_id: int, slot: int, num_humans: int, room_half_size: float):
        self.env_id = env_id
        self.frame = env_frame(env_id)
        self.num_humans = num_humans
        self.room_half_size = room_half_size
        self.offset_x = slot * (2.0 * room_half_size + ENV_SPACING_MARGIN)
        self._scene = self._scene_template()
        self._transforms = self._transforms_template()
        self._trail_points: list[tuple[float, float]] = []

    # ---- templates ------------------------------------------------------------------------------
    def _scene_template(self) -> SceneUpdate:
        update = SceneUpdate()
        robot = update.entities.add(frame_id=self.frame, id="robot")
        body = robot.cylinders.add()
        body.size.x = body.size.y = 2 * ROBOT_RADIUS
        body.size.z = ROBOT_HEIGHT
        _set_color(body.color, ROBOT_COLOR)
        nose = robot.arrows.add(shaft_length=0.5, shaft_diameter=0.06, head_length=0.15, head_diameter=0.15)
        _set_color(nose.color, (0.2, 0.2, 0.2))
        for k in range(self.num_humans):
            human = update.entities.add(frame_id=self.frame, id=f"human{k}")
            color = HUMAN_COLORS[k % len(HUMAN_COLORS)]
            body = human.cylinders.add()
            body.size.x = body.size.y = 2 * HUMAN_RADIUS
            body.size.z = HUMAN_HEIGHT
            _set_color(body.color, color)
            face = human.arrows.add(shaft_length=0.4, shaft_diameter=0.05, head_length=0.12, head_diameter=0.12)
            _set_color(face.color, tuple(0.5 * c for c in color))
        group = update.entities.add(frame_id=self.frame, id="o_space")
        ring = group.cylinders.add()
        ring.size.z = 0.01
        _set_color(ring.color, RING_COLOR, alpha=0.35)
        return update

    def _transforms_template(self) -> FrameTransforms:
        msg = FrameTransforms()
        world = msg.transforms.add(parent_frame_id="world", child_frame_id=self.frame)
        world.translation.x = self.offset_x
        world.rotation.w = 1.0
        msg.transforms.add(parent_frame_id=self.frame, child_frame_id=f"{self.frame}/robot")
        camera = msg.transforms.add(parent_frame_id=f"{self.frame}/robot", child_frame_id=f"{self.frame}/camera")
        camera.translation.x, camera.translation.z = CAMERA_AHEAD, CAMERA_HEIGHT
        camera.rotation.x, camera.rotation.y, camera.rotation.z, camera.rotation.w = OPTICAL_ROTATION
        return msg

    # ---- per-episode and per-step messages ------------------------------------------------------
    def room(self, time_ns: int) -> bytes:
        """Floor and walls (SPEC §1: half-size L, 2 m high), sent at the start of every episode."""
        L = self.room_half_size
        update = SceneUpdate()
        room = update.entities.add(frame_id=self.frame, id="room")
        _set_time(room.timestamp, time_ns)
        floor = room.cubes.add()
        floor.pose.position.z = -0.01
        floor.pose.orientation.w = 1.0
        floor.size.x, floor.size.y, floor.size.z = 2 * L, 2 * L, 0.02
        _set_color(floor.color, FLOOR_COLOR)
        for x, y, sx, sy in ((L, 0, 0.2, 2 * L), (-L, 0, 0.2, 2 * L), (0, L, 2 * L, 0.2), (0, -L, 2 * L, 0.2)):
            wall: CubePrimitive = room.cubes.add()
            wall.pose.position.x, wall.pose.position.y, wall.pose.position.z = x, y, 1.0
            wall.pose.orientation.w = 1.0
            wall.size.x, wall.size.y, wall.size.z = sx, sy, 2.0
            _set_color(wall.color, WALL_COLOR, alpha=0.5)
        return update.SerializeToString()

    def scene(self, time_ns: int, state: dict[str, np.ndarray], ospace_radius: float) -> bytes:
        """Robot, humans (body and facing arrow) and the o-space disc at one instant."""
        update = self._scene
        robot_pos, center = state["robot_pos"], state["center"]
        robot = update.entities[0]
        _set_time(robot.timestamp, time_ns)
        body, nose = robot.cylinders[0], robot.arrows[0]
        body.pose.position.x, body.pose.position.y = float(robot_pos[0]), float(robot_pos[1])
        body.pose.position.z = 0.5 * ROBOT_HEIGHT
        yaw = robot_yaw(robot_pos, center)
        _set_yaw(body.pose.orientation, yaw)
        nose.pose.position.x, nose.pose.position.y = float(robot_pos[0]), float(robot_pos[1])
        nose.pose.position.z = ROBOT_HEIGHT + 0.05
        _set_yaw(nose.pose.orientation, yaw)
        for k in range(self.num_humans):
            human = update.entities[1 + k]
            _set_time(human.timestamp, time_ns)
            x, y = float(state["human_pos"][k, 0]), float(state["human_pos"][k, 1])
            heading = float(state["human_heading"][k])
            body, face = human.cylinders[0], human.arrows[0]
            body.pose.position.x, body.pose.position.y, body.pose.position.z = x, y, 0.5 * HUMAN_HEIGHT
            _set_yaw(body.pose.orientation, heading)
            face.pose.position.x, face.pose.position.y, face.pose.position.z = x, y, 0.85 * HUMAN_HEIGHT
            _set_yaw(face.pose.orientation, heading)
        group = update.entities[1 + self.num_humans]
        _set_time(group.timestamp, time_ns)
        ring = group.cylinders[0]
        ring.pose.position.x, ring.pose.position.y = float(center[0]), float(center[1])
        ring.pose.orientation.w = 1.0
        ring.size.x = ring.size.y = 2.0 * ospace_radius
        return update.SerializeToString()

    def trail(self, time_ns: int, robot_pos, restart: bool) -> bytes:
        """The robot's path since the episode began, as a line strip (a point every TRAIL_EVERY steps)."""
        if restart:
            self._trail_points.clear()
        self._trail_points.append((float(robot_pos[0]), float(robot_pos[1])))
        update = SceneUpdate()
        entity = update.entities.add(frame_id=self.frame, id="robot_trail")
        _set_time(entity.timestamp, time_ns)
        line = entity.lines.add(type=LinePrimitive.LINE_STRIP, thickness=0.05, scale_invariant=False)
        line.pose.orientation.w = 1.0
        _set_color(line.color, (0.3, 0.3, 0.3), alpha=0.8)
        for x, y in self._trail_points:
            point = line.points.add()
            point.x, point.y, point.z = x, y, 0.02
        return update.SerializeToString()

    def transforms(self, time_ns: int, state: dict[str, np.ndarray]) -> bytes:
        """world → env<i> (fixed), env<i> → env<i>/robot (the robot's pose), robot → camera (fixed)."""
        msg = self._transforms
        robot_pos = state["robot_pos"]
        for transform in msg.transforms:
            _set_time(transform.timestamp, time_ns)
        robot = msg.transforms[1]
        robot.translation.x, robot.translation.y = float(robot_pos[0]), float(robot_pos[1])
        _set_yaw(robot.rotation, robot_yaw(robot_pos, state["center"]))
        return msg.SerializeToString()

    def image(self, time_ns: int, jpeg: bytes) -> bytes:
        """The first-person frame as foxglove.CompressedImage (JPEG)."""
        msg = CompressedImage(frame_id=f"{self.frame}/camera", data=jpeg, format="jpeg")
        _set_time(msg.timestamp, time_ns)
        return msg.SerializeToString()


FOXGLOVE_TOPICS = {
    "scene": SceneUpdate,
    "room": SceneUpdate,
    "trail": SceneUpdate,
    "tf": FrameTransforms,
    "camera": CompressedImage,
}
"""Per-env topic name → Foxglove message class (the project's own topics are listed in recorder.py)."""
