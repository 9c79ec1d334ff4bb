"""Episode logs: round trip, re-simulation, counts, Foxglove readability, misuse errors (gj_warp.episodes)."""

import io
import json
import re
import time

import cv2
import numpy as np
import pytest
import torch
from mcap.reader import make_reader
from mcap.reader import NonSeekingReader
from mcap.records import Chunk, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap_protobuf.decoder import DecoderFactory

from gj_warp import EnvConfig, GroupJoinEnv
from gj_warp.config import REWARD_TERMS
from gj_warp.episodes import EpisodeRecorder, read_episodes, read_metadata
from gj_warp.episodes.resimulate import config_from_log, jpeg_quality_from_log, resimulate
from gj_warp.episodes.schema import CONFIG_METADATA, STATE_FIELDS, USER_METADATA, VERSIONS_METADATA
from gj_warp.episodes.writer import EpisodeWriter
from gj_warp.errors import ConfigError, EpisodeLogError
from gj_warp.policies import make_policy
from gj_warp.results import REPO_ROOT
from conftest import needs_warp_cpu

LOGGED = [0, 2]


def mixed_actions(env, random_policy, straight_policy):
    """Env 0 drives straight at the group (ends by success), the others act randomly (end by time-out)."""
    actions = random_policy().clone()
    actions[0] = straight_policy()[0]
    return actions


def record_with_reference(output, steps=70, frames=False, seed=5, device="cpu", **recorder_kwargs):
    """Record envs LOGGED of a 3-env run and, independently, the per-step values the log must hold."""
    env = GroupJoinEnv(EnvConfig(num_envs=3, episode_steps=40), device=device)
    probe = GroupJoinEnv(EnvConfig(num_envs=1, episode_steps=40), device=device) if frames else None
    random_policy, straight_policy = make_policy("random", env, seed=1), make_policy("straight", env)
    reference = {e: [] for e in LOGGED}  # per env: list of episodes, each a dict of lists
    with EpisodeRecorder(output, env, env_ids=LOGGED, frames=frames, metadata={"policy": "mixed", "n": 3},
                         **recorder_kwargs) as rec:
        env.reset(seed=seed)
        place_near_the_gap(env, 0)
        rec.start()
        for e in LOGGED:
            reference[e].append(_new_reference_episode(env, e))
        for _ in range(steps):
            actions = mixed_actions(env, random_policy, straight_policy)
            shown = env.render_camera(LOGGED).cpu().numpy().copy() if frames else None
            obs, reward, terminated, truncated, info = env.step(actions)
            rec.record_step(actions, reward, terminated, truncated, info)
            for j, e in enumerate(LOGGED):
                ep, done = reference[e][-1], bool(terminated[e] or truncated[e])
                source = info["final_state"] if done else env.state
                for name in STATE_FIELDS:
                    ep["states"][name].append(source[name][e].cpu().numpy().copy())
                ep["actions"].append(actions[e].cpu().numpy().copy())
                ep["rewards"].append(float(reward[e]))
                for name in REWARD_TERMS:
                    ep["terms"][name].append(float(info["reward_terms"][name][e]))
                ep["terminated"].append(bool(terminated[e]))
                ep["truncated"].append(bool(truncated[e]))
                if frames:
                    ep["frames"].append(jpeg_roundtrip(shown[j]))
                    ep["final_frame"] = (render_state(probe, source, e) if done else
                                         jpeg_roundtrip(env.render_camera([e])[0].cpu().numpy()))
                    ep["final_exact"] = not done  # a terminal state is re-placed: its heading may differ a little
                if done:
                    ep["summary"] = (int(info["episode_length"][e]), float(info["episode_return"][e]),
                                     bool(info["episode_success"][e]), True)
                    reference[e].append(_new_reference_episode(env, e))
        rec.flush()
    for e in LOGGED:  # the episodes in progress at close: their running return, unfinished
        ep = reference[e][-1]
        ep["summary"] = (len(ep["rewards"]), float(env.state.episode_return[e]), False, False)
    return rec, reference


def place_near_the_gap(env, e, distance=1.4):
    """Put env e's robot 1.4 m from C, in the gap between its two humans, so driving straight joins in ~30 steps."""
    center, humans = env.state.center[e].clone(), env.state.human_pos[e].clone()
    between = humans[1] - humans[0]
    gap = torch.stack([-between[1], between[0]]) / between.norm()
    env.set_state(robot_pos=(center + distance * gap)[None].cpu(), env_ids=[e])


def render_state(probe, state, e):
    """The first-person frame of env e's ``state`` (a terminal one), rendered by a 1-env probe placed there."""
    probe.set_state(**{name: state[name][e][None].cpu() for name in STATE_FIELDS if name != "human_heading"},
                    human_heading=state["human_heading"][e][None].cpu())
    return jpeg_roundtrip(probe.render_camera([0])[0].cpu().numpy())


def _new_reference_episode(env, e):
    return {"env": e, "episode": int(env.state.episode[e]), "seed": int(env.state.seed[e]),
            "initial": {name: env.state[name][e].cpu().numpy().copy() for name in STATE_FIELDS},
            "states": {name: [] for name in STATE_FIELDS}, "actions": [], "rewards": [],
            "terms": {name: [] for name in REWARD_TERMS}, "terminated": [], "truncated": [], "frames": []}


def jpeg_roundtrip(frame, quality=90):
    ok, jpeg = cv2.imencode(".jpg", np.ascontiguousarray(frame[..., ::-1]), [int(cv2.IMWRITE_JPEG_QUALITY), quality])
    return cv2.imdecode(jpeg, cv2.IMREAD_COLOR)[..., ::-1]


def assert_matches_reference(episode, ref, frames):
    """Every field of a read episode equals the independently recorded reference, exactly."""
    assert (episode.env_id, episode.episode, episode.seed, episode.first_step) == (ref["env"], ref["episode"], ref["seed"], 0)
    for name in STATE_FIELDS:
        np.testing.assert_array_equal(episode.initial_state[name], ref["initial"][name])
        np.testing.assert_array_equal(episode.states[name], np.stack(ref["states"][name]))
    np.testing.assert_array_equal(episode.actions, np.stack(ref["actions"]))
    np.testing.assert_array_equal(episode.rewards, np.array(ref["rewards"], dtype=np.float32))
    for name in REWARD_TERMS:
        np.testing.assert_array_equal(episode.reward_terms[name], np.array(ref["terms"][name], dtype=np.float32))
        assert episode.summary.term_returns[name] == sum(np.float64(v) for v in np.float32(ref["terms"][name]))
    np.testing.assert_array_equal(episode.terminated, ref["terminated"])
    np.testing.assert_array_equal(episode.truncated, ref["truncated"])
    s = episode.summary
    assert (s.length, s.episode_return, s.success, s.finished) == ref["summary"]
    if frames:
        np.testing.assert_array_equal(episode.frames, np.stack(ref["frames"]))
        if ref["final_exact"]:
            np.testing.assert_array_equal(episode.final_frame, ref["final_frame"])
        else:  # the terminal state, not the auto-reset one; equal on the CPU, but the probe's f is the kernel's
            difference = np.abs(episode.final_frame.astype(np.int16) - ref["final_frame"]).mean()
            assert difference < 1.0, difference
    else:
        assert episode.frames is None and episode.final_frame is None


@pytest.fixture(scope="module")
def frames_log():
    buf = io.BytesIO()
    rec, reference = record_with_reference(buf, frames=True)
    return buf.getvalue(), rec, reference


def test_round_trip_through_bytesio_every_field_exact(frames_log):
    """States, actions, rewards, terms, flags, summaries and frames read back exactly as the env produced them."""
    data, rec, reference = frames_log
    episodes = read_episodes(io.BytesIO(data))
    expected = sorted((ep for e in LOGGED for ep in reference[e]), key=lambda ep: (ep["env"], ep["episode"]))
    got = sorted(episodes, key=lambda ep: (ep.env_id, ep.episode))
    assert [(e.env_id, e.episode) for e in got] == [(r["env"], r["episode"]) for r in expected]
    for episode, ref in zip(got, expected):
        assert_matches_reference(episode, ref, frames=True)
    assert any(e.summary.success for e in got) and any(e.truncated.any() for e in got)  # both endings reached
    # Log time is simulation time: an episode's initial state half a step after its recorder step.
    first = [e for e in got if e.episode == got[0].episode and e.env_id == got[0].env_id][0]
    assert first.start_time_ns == round(0.5 / 60.0 * 1e9)
    assert all(e.final_frame is not None for e in got) and any(e.summary.finished for e in got)


def test_metadata_records_config_seed_versions_commit(frames_log):
    """The metadata records carry the config as JSON, the seed, package versions, the git commit, user values."""
    data, _, _ = frames_log
    meta = read_metadata(data)
    config = json.loads(meta[CONFIG_METADATA]["config"])
    assert (config["num_envs"], config["episode_steps"], config["reward_preset"]) == (3, 40, "polite")
    assert meta["gj_warp.start"]["seed"] == "5"
    assert meta["gj_warp.start"]["env_seeds"] == "[5, 5]"
    assert meta[VERSIONS_METADATA]["mcap"] != "not installed" and meta[VERSIONS_METADATA]["git_commit"]
    assert meta[USER_METADATA] == {"policy": "mixed", "n": "3", "crc32": meta[USER_METADATA]["crc32"]}
    assert config_from_log(data) == EnvConfig(num_envs=3, episode_steps=40)


def test_resimulation_is_exact_on_the_cpu(frames_log):
    """Replaying each logged episode's actions from its initial state reproduces every quantity bit for bit."""
    data, _, _ = frames_log
    config, quality = config_from_log(data), jpeg_quality_from_log(data)
    episodes = read_episodes(data)
    for episode in episodes:
        deviation = resimulate(episode, config, jpeg_quality=quality)
        assert deviation.exact, deviation.lines()
        assert set(deviation.max_abs) >= {"robot_pos", "human_heading", "reward", "terms.success", "frames"}


def test_resimulation_detects_a_changed_action(frames_log):
    """A perturbed logged action makes the re-simulation deviate (the comparison can fail)."""
    data, _, _ = frames_log
    episode = read_episodes(data)[0]
    episode.actions[3, 0] = -episode.actions[3, 0] + 0.5
    deviation = resimulate(episode, config_from_log(data))
    assert not deviation.exact and deviation.max_abs["robot_pos"] > 0


def test_lossless_counts(frames_log):
    """Lossless mode writes every produced env-step: produced = written, 0 dropped."""
    _, rec, _ = frames_log
    assert rec.counts == {"produced": 70 * len(LOGGED), "written": 70 * len(LOGGED), "dropped": 0}


def test_lossy_mode_with_a_slow_writer_drops_whole_episodes_and_counts_them(monkeypatch):
    """A tiny queue and a slow writer drop steps; the count adds up and every written episode is intact."""
    slow_step = EpisodeWriter.step

    def step(self, seq, rows):
        time.sleep(0.01)
        slow_step(self, seq, rows)

    monkeypatch.setattr(EpisodeWriter, "step", step)
    buf = io.BytesIO()
    rec, reference = record_with_reference(buf, steps=80, lossless=False, queue_size=1)
    counts = rec.counts
    assert counts["dropped"] > 0
    assert counts["produced"] == 80 * len(LOGGED) == counts["written"] + counts["dropped"]
    episodes = read_episodes(buf.getvalue())
    assert sum(e.length for e in episodes) == counts["written"]
    by_key = {(ep["env"], ep["episode"]): ep for e in LOGGED for ep in reference[e]}
    for episode in episodes:
        assert_matches_reference(episode, by_key[(episode.env_id, episode.episode)], frames=False)


def test_foxglove_readers_decode_every_topic_and_each_episode_is_its_own_chunk():
    """mcap's reader with the protobuf decoder reads every message by the file's own schemas; a chunk per episode."""
    buf = io.BytesIO()
    rec, reference = record_with_reference(buf, steps=30, frames=True)
    buf.seek(0)
    reader = make_reader(buf, decoder_factories=[DecoderFactory()])
    schemas, times = {}, {}
    for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
        schemas[channel.topic] = schema.name
        times.setdefault(channel.topic, []).append(message.log_time)
        assert decoded is not None
    assert schemas["/env0/scene"] == "foxglove.SceneUpdate"
    assert schemas["/env2/tf"] == "foxglove.FrameTransforms"
    assert schemas["/env0/camera"] == "foxglove.CompressedImage"
    assert schemas["/env0/step"] == "gj_warp.episodes.Step"
    dt_ns = 1e9 / 60.0
    assert sorted(times["/env0/step"]) == [int(round(t * dt_ns)) for t in range(1, 31)]
    summary = reader.get_summary()
    episodes = sum(len(reference[e]) for e in LOGGED)
    assert summary.statistics.chunk_count == episodes
    records = list(StreamReader(io.BytesIO(buf.getvalue()), validate_crcs=True).records)  # every CRC checks out
    assert sum(isinstance(r, Message) for r in records) == summary.statistics.message_count
    assert {r.name for r in reader.iter_metadata()} >= {"gj_warp.log", "gj_warp.config", "gj_warp.end"}


class NonSeekableStream(io.RawIOBase):
    """A pipe-like stream: mcap's make_reader then streams records in file order, without the index."""

    def __init__(self, data: bytes):
        self._data = io.BytesIO(data)

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return False

    def readinto(self, buffer) -> int:
        chunk = self._data.read(len(buffer))
        buffer[:len(chunk)] = chunk
        return len(chunk)


def test_streaming_reader_sees_time_run_forward_one_schema_per_type_and_every_terminal_frame(frames_log):
    """mcap's non-indexed reader: time runs forward in each chunk and env, one schema per type, terminal frames."""
    data, _, _ = frames_log
    reader = make_reader(NonSeekableStream(data), decoder_factories=[DecoderFactory()])
    assert isinstance(reader, NonSeekingReader)
    times = {}  # (env, topic name) → log times in stream order
    last_of_env, terminal_times = {}, {e: [] for e in LOGGED}
    for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
        env_name, name = channel.topic.strip("/").split("/", 1)
        env_id = int(env_name.removeprefix("env"))
        # Each env's episodes are written in order, so its messages never go back in time, across chunks too.
        assert message.log_time >= last_of_env.get(env_id, 0), channel.topic
        last_of_env[env_id] = message.log_time
        times.setdefault((env_id, name), []).append(message.log_time)
        if name == "step" and (decoded.terminated or decoded.truncated):
            terminal_times[env_id].append(message.log_time)
    for env_id in LOGGED:
        tf, camera = times[(env_id, "tf")], times[(env_id, "camera")]
        # No two transforms of an env share a time: a new episode's spawn is half a step after the last state.
        assert len(set(tf)) == len(tf) and tf == sorted(tf)
        assert camera == tf  # a frame of every logged state, the terminal ones included
        assert terminal_times[env_id] and set(terminal_times[env_id]) <= set(camera)
        assert {t + round(0.5 / 60.0 * 1e9) for t in terminal_times[env_id]} <= set(times[(env_id, "episode_start")])
    schemas, chunks = {}, 0
    for record in StreamReader(NonSeekableStream(data), emit_chunks=True).records:
        if isinstance(record, Schema):
            schemas[record.id] = record.name
        elif isinstance(record, Chunk):  # within a chunk, messages in log-time order (pymcap-cli doctor's check)
            chunks += 1
            chunk_times = [r.log_time for r in breakup_chunk(record, validate_crc=True) if isinstance(r, Message)]
            assert chunk_times == sorted(chunk_times)
    assert chunks > 2 and len(schemas) == len(set(schemas.values()))  # SceneUpdate once, for scene and trail
    assert sorted(schemas.values()).count("foxglove.SceneUpdate") == 1


def test_a_log_of_format_1_still_reads_and_resimulates():
    """A log written before format 2 (T frames, no terminal frame, start at recorder step × dt) reads back whole."""
    path = REPO_ROOT / "tests" / "data" / "episodes_format1.mcap"  # written by gj_warp at 789f8e3
    assert read_metadata(path)["gj_warp.log"]["format_version"] == "1"
    episodes = read_episodes(path)
    assert [(e.length, e.summary.finished, e.start_time_ns) for e in episodes] == [(8, True, 0), (4, False, round(8 / 60 * 1e9))]
    for episode in episodes:
        assert episode.frames.shape == (episode.length, 96, 96, 3) and episode.final_frame is None
        assert resimulate(episode, config_from_log(path), jpeg_quality=jpeg_quality_from_log(path)).exact


def test_layout_shows_topics_the_recorder_writes():
    """The shipped Foxglove layout's 3-D, image and plot panels name topics and fields that exist."""
    layout = json.loads((REPO_ROOT / "gj_warp" / "layouts" / "foxglove_layout.json").read_text())
    panels = layout["configById"]
    kinds = {key.split("!")[0] for key in panels}
    assert {"3D", "Image", "Plot"} <= kinds
    from gj_warp.episodes.writer import topics_of_env

    written = {f"/env0/{name}" for name in topics_of_env(frames=True)}
    three_d = next(v for k, v in panels.items() if k.startswith("3D!"))
    assert set(three_d["topics"]) <= written and three_d["followTf"] == "env0/robot"
    image = next(v for k, v in panels.items() if k.startswith("Image!"))
    assert image["imageMode"]["imageTopic"] == "/env0/camera"
    paths = [p["value"] for k, v in panels.items() if k.startswith("Plot!") for p in v["paths"]]
    terms = {m.group(1) for p in paths if (m := re.fullmatch(r"/env0/step\.terms\.(\w+)", p))}
    assert terms == set(REWARD_TERMS)
    assert "/env0/step.reward" in paths


def test_partial_start_and_restart():
    """start() mid-episode logs the rest of it (re-simulated exactly); a second start() closes it unfinished."""
    env = GroupJoinEnv(EnvConfig(num_envs=2, episode_steps=30), device="cpu")
    policy = make_policy("random", env, seed=3)
    buf = io.BytesIO()
    with EpisodeRecorder(buf, env, env_ids=[1]) as rec:
        env.reset(seed=2)
        for _ in range(7):
            env.step(policy())
        rec.start()
        for _ in range(10):
            actions = policy()
            rec.record_step(actions, *env.step(actions)[1:])
        rec.start()  # no reset: the same episode continues, logged anew from here
        for _ in range(20):
            actions = policy()
            rec.record_step(actions, *env.step(actions)[1:])
    episodes = read_episodes(buf.getvalue())
    assert [(e.first_step, e.length, e.summary.finished) for e in episodes] == [(7, 10, False), (17, 13, True), (0, 7, False)]
    for episode in episodes:
        assert resimulate(episode, config_from_log(buf.getvalue())).exact


def test_misuse_gives_clear_errors():
    """Bad env_ids, record_step before start(), a skipped record_step and an env reset without start() are named."""
    env = GroupJoinEnv(EnvConfig(num_envs=2, episode_steps=30), device="cpu")
    with pytest.raises(ConfigError, match=re.escape("EpisodeRecorder env_ids must be distinct ints in [0, 2), at least one; got [0, 2]")):
        EpisodeRecorder(io.BytesIO(), env, env_ids=[0, 2])
    actions = torch.zeros(2, 2)
    rec = EpisodeRecorder(io.BytesIO(), env, env_ids=[0])
    env.reset(seed=0)
    with pytest.raises(EpisodeLogError, match=re.escape("record_step() before start(): call rec.start() right after env.reset()")):
        rec.record_step(actions, *env.step(actions)[1:])
    env.reset(seed=0)
    rec.start()
    rec.record_step(actions, *env.step(actions)[1:])
    env.step(actions)  # not recorded
    rec.record_step(actions, *env.step(actions)[1:])
    message = ("record_step() must follow every env.step() after start(): env 0 reports step 3 of episode 0, but the "
               "log expected step 2 of episode 0 (after env.reset(), call rec.start() again)")
    with pytest.raises(EpisodeLogError, match=re.escape(message)):
        rec.flush()
    with pytest.raises(EpisodeLogError, match=re.escape(message)):
        rec.close()
    rec = EpisodeRecorder(io.BytesIO(), env, env_ids=[1])
    env.reset(seed=0)
    rec.start()
    for _ in range(2):
        rec.record_step(actions, *env.step(actions)[1:])
    env.reset(seed=0)  # without rec.start()
    rec.record_step(actions, *env.step(actions)[1:])
    message = "env 1 reports step 1 of episode 0, but the log expected step 3 of episode 0"
    with pytest.raises(EpisodeLogError, match=re.escape(message)):
        rec.flush()
    with pytest.raises(EpisodeLogError, match=re.escape(message)):
        rec.close()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@needs_warp_cpu  # it re-simulates on the CPU too
def test_cuda_logging_round_trip_and_resimulation():
    """On CUDA (pinned buffers, async copy): every field exact; re-simulation on CUDA and on the CPU reported."""
    buf = io.BytesIO()
    rec, reference = record_with_reference(buf, frames=True, device="cuda:0")
    assert rec.counts["dropped"] == 0
    data = buf.getvalue()
    episodes = read_episodes(data)
    by_key = {(ep["env"], ep["episode"]): ep for e in LOGGED for ep in reference[e]}
    for episode in episodes:
        assert_matches_reference(episode, by_key[(episode.env_id, episode.episode)], frames=True)
    config, quality = config_from_log(data), jpeg_quality_from_log(data)
    for device in ("cuda:0", "cpu"):
        for episode in episodes:
            deviation = resimulate(episode, config, device=device, jpeg_quality=quality)
            print(f"resimulated on {device}: env {episode.env_id} episode {episode.episode}", deviation.max_abs)
            if device == "cuda:0":  # same device, same build: exact
                assert max(deviation.max_abs.values()) == 0.0
            # CPU vs CUDA floats differ (FMA contraction, fast math), and contacts amplify the difference,
            # so the CPU re-simulation of a CUDA log is only reported, not asserted.
