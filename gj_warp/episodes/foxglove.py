"""Foxglove well-known messages for one logged env: the 3-D scene, the transforms and the camera frames.

Each logged env gets its own fixed frame ``env<i>``, placed side by side under ``world`` so several envs
can be watched in one 3-D panel; the robot frame ``env<i>/robot`` follows the robot (x along its forward
vector f = unit(C − robot), z up), ``env<i>/human<k>`` each human (x along its heading), and
``env<i>/camera`` is the first-person camera in the optical convention (z forward, x right, y down) of
SPEC §6. Every message is complete in itself (the whole transform tree, the whole scene, the whole trail),
so Foxglove shows the right picture after a seek, when it replays only the latest message of each topic.

Messages are built from templates and serialized in the writer thread; nothing here touches torch.
"""

from __future__ import annotations

import math

from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from gj_warp.camera_geometry import HUMAN_COLOURS
from gj_warp.episodes.schema import env_frame

ROBOT_RADIUS, ROBOT_HEIGHT = 0.25, 1.0
HUMAN_RADIUS, HUMAN_HEIGHT = 0.28, 1.27
CAMERA_HEIGHT, CAMERA_AHEAD = 1.0, 0.1
ENV_SPACING_MARGIN = 10.0
TRAIL_EVERY = 6
"""The robot's trail gets a point every TRAIL_EVERY steps (10 Hz), which keeps it a small message."""

# The camera's colours (SPEC §6: human 0 blue, human 1 green, further humans other distinct colours).
HUMAN_COLORS = tuple(tuple(c / 255.0 for c in rgb) for rgb in HUMAN_COLOURS)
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
    """Builds the Foxglove messages of one logged env (its slot is its position among the logged envs).

    States are dicts of flat lists: robot_pos [x, y], human_pos [x0, y0, x1, y1, ...], human_heading [...],
    center [x, y]. The bodies are drawn once per episode in frames that the per-step transforms move, so a
    step costs one small FrameTransforms message instead of a whole scene.
    """

    def __init__(self, env_id: int, slot: int, num_humans: int, room_half_size: float):
        self.env_id = env_id
        self.frame = env_frame(env_id)
        self.num_humans = num_humans
        self.room_half_size = room_half_size
        self.offset_x = slot * (2.0 * room_half_size + ENV_SPACING_MARGIN)
        self._transforms = self._transforms_template()
        self._trail_points: list[tuple[float, float]] = []

    def _transforms_template(self) -> FrameTransforms:
        msg = FrameTransforms()
        msg.transforms.add(parent_frame_id=self.frame, child_frame_id=f"{self.frame}/robot")
        for k in range(self.num_humans):
            msg.transforms.add(parent_frame_id=self.frame, child_frame_id=f"{self.frame}/human{k}")
        return msg

    def static_transforms(self, time_ns: int) -> bytes:
        """world → env<i> (the env's slot) and robot → camera (SPEC §6 mount), once per episode."""
        msg = FrameTransforms()
        world = msg.transforms.add(parent_frame_id="world", child_frame_id=self.frame)
        world.translation.x = self.offset_x
        world.rotation.w = 1.0
        camera = msg.transforms.add(parent_frame_id=f"{self.frame}/robot", child_frame_id=f"{self.frame}/camera")
        camera.translation.x, camera.translation.z = CAMERA_AHEAD, CAMERA_HEIGHT
        camera.rotation.x, camera.rotation.y, camera.rotation.z, camera.rotation.w = OPTICAL_ROTATION
        for transform in msg.transforms:
            _set_time(transform.timestamp, time_ns)
        return msg.SerializeToString()

    # ---- once per episode -----------------------------------------------------------------------
    def scene(self, time_ns: int, center, ospace_radius: float) -> bytes:
        """Room (SPEC §1: half-size L, walls 2 m high), o-space disc at C, and the bodies in their frames."""
        update = SceneUpdate()
        room = update.entities.add(frame_id=self.frame, id="room")
        _set_time(room.timestamp, time_ns)
        L = self.room_half_size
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
        ring = room.cylinders.add()
        ring.pose.position.x, ring.pose.position.y = float(center[0]), float(center[1])
        ring.pose.orientation.w = 1.0
        ring.size.x = ring.size.y = 2.0 * ospace_radius
        ring.size.z = 0.01
        _set_color(ring.color, RING_COLOR, alpha=0.35)
        self._body(update, time_ns, f"{self.frame}/robot", "robot", ROBOT_RADIUS, ROBOT_HEIGHT, ROBOT_COLOR)
        for k in range(self.num_humans):
            color = HUMAN_COLORS[k % len(HUMAN_COLORS)]
            self._body(update, time_ns, f"{self.frame}/human{k}", f"human{k}", HUMAN_RADIUS, HUMAN_HEIGHT, color)
        return update.SerializeToString()

    @staticmethod
    def _body(update, time_ns, frame, name, radius, height, color) -> None:
        """A cylinder body with an arrow along the frame's x axis (the robot's f, a human's heading)."""
        entity = update.entities.add(frame_id=frame, id=name, frame_locked=True)
        _set_time(entity.timestamp, time_ns)
        body = entity.cylinders.add()
        body.pose.position.z = 0.5 * height
        body.pose.orientation.w = 1.0
        body.size.x = body.size.y = 2 * radius
        body.size.z = height
        _set_color(body.color, color)
        arrow = entity.arrows.add(shaft_length=0.4, shaft_diameter=0.05, head_length=0.12, head_diameter=0.12)
        arrow.pose.position.z = 0.85 * height
        arrow.pose.orientation.w = 1.0
        _set_color(arrow.color, tuple(0.5 * c for c in color))

    # ---- per step -------------------------------------------------------------------------------
    def transforms(self, time_ns: int, state: dict[str, list[float]]) -> bytes:
        """env<i> → robot (its pose, x along f) and env<i> → human k (x along its heading), every step."""
        msg = self._transforms
        transforms = msg.transforms
        for transform in transforms:
            _set_time(transform.timestamp, time_ns)
        robot_pos, center = state["robot_pos"], state["center"]
        robot = transforms[0]
        robot.translation.x, robot.translation.y = robot_pos[0], robot_pos[1]
        _set_yaw(robot.rotation, robot_yaw(robot_pos, center))
        human_pos, heading = state["human_pos"], state["human_heading"]
        for k in range(self.num_humans):
            human = transforms[1 + k]
            human.translation.x, human.translation.y = human_pos[2 * k], human_pos[2 * k + 1]
            _set_yaw(human.rotation, heading[k])
        return msg.SerializeToString()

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

    def image(self, time_ns: int, jpeg: bytes) -> bytes:
        """The first-person frame as foxglove.CompressedImage (JPEG)."""
        msg = CompressedImage(frame_id=f"{self.frame}/camera", data=jpeg, format="jpeg")
        _set_time(msg.timestamp, time_ns)
        return msg.SerializeToString()


FOXGLOVE_TOPICS = {
    "scene": SceneUpdate,
    "trail": SceneUpdate,
    "tf": FrameTransforms,
    "camera": CompressedImage,
}
"""Per-env topic name → Foxglove message class (the project's own topics are listed in recorder.py)."""
