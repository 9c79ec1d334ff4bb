"""The project's own protobuf messages in episode logs, and the log's topic and metadata names.

The messages are described in Python (``descriptor_pb2``) rather than compiled from a ``.proto`` file, so no
``protoc`` step is needed; the MCAP file still carries the full ``FileDescriptorSet`` of each schema, so
Foxglove and any protobuf reader decode them. ``RewardTerms`` has one field per reward term, named after
the environment's terms, so that Foxglove plots read ``/env0/step.terms.ego_potential``.

Floats are protobuf ``float`` (IEEE binary32): the simulator's float32 values round-trip bit for bit.
"""

from __future__ import annotations

import functools
import re
import zlib

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

FORMAT_VERSION = 2
"""Version of the layout below; the reader refuses files written with a newer one. Version 2 (same messages)
logs the camera frame of every state of an episode, the terminal one included (``frames`` = length + 1, not
length), and an episode's initial state half a step after its recorder step, not at it."""

PACKAGE = "gj_warp.episodes"
FILE_NAME = "gj_warp/episodes.proto"

# Metadata record names. Each record carries a "crc32" key over its other keys (see metadata_crc), because
# MCAP metadata records have no checksum of their own and a flipped byte there must not pass unnoticed.
LOG_METADATA = "gj_warp.log"
"""Format of this log: version, dt, humans, logged envs, reward terms, frame size, topic → channel id."""
CONFIG_METADATA = "gj_warp.config"
"""The environment config as JSON, the batch size and the device."""
VERSIONS_METADATA = "gj_warp.versions"
"""Package versions and the git commit of the writer."""
USER_METADATA = "gj_warp.user"
"""The ``metadata={...}`` passed to the recorder, values as JSON."""
START_METADATA = "gj_warp.start"
"""Written by every start(): the recorder step it happened at and the seed of the reset before it."""
END_METADATA = "gj_warp.end"
"""Written by close(): how many episodes the file holds, and the recorder's counts."""

STATE_FIELDS = ("robot_pos", "robot_vel", "human_pos", "human_vel", "human_heading", "center")
"""The logged state of one env, in this order (torch views of the same names in env.state)."""


def state_shapes(num_humans: int) -> dict[str, tuple[int, ...]]:
    """Shape of each logged state field for one env."""
    k = num_humans
    return {
        "robot_pos": (2,), "robot_vel": (2,), "human_pos": (k, 2), "human_vel": (k, 2),
        "human_heading": (k,), "center": (2,),
    }


def topic(env_id: int, name: str) -> str:
    """Topic of one logged env: /env3/step, /env3/scene, /env3/camera, ..."""
    return f"/env{env_id}/{name}"


def env_frame(env_id: int) -> str:
    """The fixed frame of one env's world (envs are laid out side by side under 'world')."""
    return f"env{env_id}"


_F = descriptor_pb2.FieldDescriptorProto


def _field(message, name: str, number: int, ftype: int, repeated: bool = False, type_name: str | None = None):
    field = message.field.add(name=name, number=number, type=ftype)
    field.label = _F.LABEL_REPEATED if repeated else _F.LABEL_OPTIONAL
    if type_name is not None:
        field.type_name = f".{PACKAGE}.{type_name}"


def _file_descriptor(term_names: tuple[str, ...]) -> descriptor_pb2.FileDescriptorProto:
    fdp = descriptor_pb2.FileDescriptorProto(name=FILE_NAME, package=PACKAGE, syntax="proto3")

    state = fdp.message_type.add(name="AgentState")
    for number, name in enumerate(STATE_FIELDS, start=1):
        _field(state, name, number, _F.TYPE_FLOAT, repeated=True)

    terms = fdp.message_type.add(name="RewardTerms")
    for number, name in enumerate(term_names, start=1):
        _field(terms, name, number, _F.TYPE_FLOAT)

    term_sums = fdp.message_type.add(name="RewardTermSums")
    for number, name in enumerate(term_names, start=1):
        _field(term_sums, name, number, _F.TYPE_DOUBLE)

    step = fdp.message_type.add(name="Step")
    _field(step, "env_id", 1, _F.TYPE_UINT32)
    _field(step, "episode", 2, _F.TYPE_UINT32)
    _field(step, "step", 3, _F.TYPE_UINT32)  # 1-based index of this step within its episode
    _field(step, "state", 4, _F.TYPE_MESSAGE, type_name="AgentState")  # after the step (true terminal state)
    _field(step, "action", 5, _F.TYPE_FLOAT, repeated=True)  # as passed to env.step (before clipping)
    _field(step, "reward", 6, _F.TYPE_FLOAT)
    _field(step, "terms", 7, _F.TYPE_MESSAGE, type_name="RewardTerms")
    _field(step, "terminated", 8, _F.TYPE_BOOL)
    _field(step, "truncated", 9, _F.TYPE_BOOL)

    start = fdp.message_type.add(name="EpisodeStart")
    _field(start, "env_id", 1, _F.TYPE_UINT32)
    _field(start, "episode", 2, _F.TYPE_UINT32)
    _field(start, "seed", 3, _F.TYPE_INT64)
    _field(start, "first_step", 4, _F.TYPE_UINT32)  # env step counter at the initial state (0 after a reset)
    _field(start, "recorder_step", 5, _F.TYPE_UINT64)  # initial state logged at (this + ½) × dt (v1: this × dt)
    _field(start, "initial_state", 6, _F.TYPE_MESSAGE, type_name="AgentState")
    _field(start, "initial_return", 7, _F.TYPE_FLOAT)  # env's running return there (0 after a reset)

    summary = fdp.message_type.add(name="EpisodeSummary")
    _field(summary, "env_id", 1, _F.TYPE_UINT32)
    _field(summary, "episode", 2, _F.TYPE_UINT32)
    _field(summary, "seed", 3, _F.TYPE_INT64)
    _field(summary, "length", 4, _F.TYPE_UINT32)
    _field(summary, "episode_return", 5, _F.TYPE_FLOAT)
    _field(summary, "success", 6, _F.TYPE_BOOL)
    _field(summary, "finished", 7, _F.TYPE_BOOL)  # False: the recording stopped before the episode ended
    _field(summary, "term_returns", 8, _F.TYPE_MESSAGE, type_name="RewardTermSums")
    _field(summary, "serial", 9, _F.TYPE_UINT64)  # 0, 1, 2, ... in file order: a gap means a lost episode
    _field(summary, "frames", 10, _F.TYPE_UINT32)  # camera frames logged for this episode (v2: length + 1)
    return fdp


_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


class EpisodeMessages:
    """The message classes of one log (they depend on the reward term names)."""

    def __init__(self, term_names: tuple[str, ...]):
        self.term_names = term_names
        pool = descriptor_pool.DescriptorPool()
        pool.Add(_file_descriptor(term_names))
        get = lambda name: message_factory.GetMessageClass(pool.FindMessageTypeByName(f"{PACKAGE}.{name}"))
        self.AgentState = get("AgentState")
        self.RewardTerms = get("RewardTerms")
        self.RewardTermSums = get("RewardTermSums")
        self.Step = get("Step")
        self.EpisodeStart = get("EpisodeStart")
        self.EpisodeSummary = get("EpisodeSummary")


@functools.lru_cache(maxsize=16)
def episode_messages(term_names: tuple[str, ...]) -> EpisodeMessages:
    """The message classes for these reward terms (cached: building a descriptor pool is not free)."""
    for name in term_names:
        if not _IDENTIFIER.fullmatch(name):
            raise ValueError(f"reward term names must be identifiers (letters, digits, '_'); got {name!r}")
    if len(set(term_names)) != len(term_names):
        raise ValueError(f"reward term names must be unique; got {term_names}")
    return EpisodeMessages(tuple(term_names))


def metadata_crc(name: str, record: dict[str, str]) -> str:
    """CRC-32 (8 hex digits) over a metadata record's name, keys and values, except the 'crc32' key itself."""
    crc = zlib.crc32(name.encode() + b"\0")
    for key in sorted(k for k in record if k != "crc32"):
        crc = zlib.crc32(key.encode() + b"\0" + record[key].encode() + b"\0", crc)
    return f"{crc:08x}"
