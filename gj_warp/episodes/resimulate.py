"""Exact re-simulation of a logged episode: restore its initial state, replay its actions, compare.

Physics has no randomness inside an episode, so an env with num_envs=1 and the log's config, placed in the
logged initial state with set_state(), must reproduce every logged quantity when it is fed the logged
actions. On the CPU with the same build the largest deviation of each quantity is exactly 0; on another
device or build it measures the floating-point drift (e.g. fused multiply-adds on CUDA).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from gj_warp.episodes.episode import Episode
from gj_warp.episodes.reader import read_metadata
from gj_warp.episodes.schema import CONFIG_METADATA, LOG_METADATA, STATE_FIELDS
from gj_warp.errors import EpisodeLogError


@dataclass(frozen=True)
class Deviation:
    """Largest deviation of every logged quantity between a log and its re-simulation."""

    max_abs: dict[str, float]
    """State fields, reward, each reward term (``terms.<name>``), the episode return and, when frames were
    logged, ``frames`` (largest pixel difference of the JPEG-decoded frames), as absolute differences."""
    flag_mismatches: dict[str, int]
    """Steps where terminated / truncated differ."""

    @property
    def exact(self) -> bool:
        """Every quantity reproduced bit for bit."""
        return all(v == 0.0 for v in self.max_abs.values()) and not any(self.flag_mismatches.values())

    def lines(self) -> list[str]:
        out = [f"  {name:<32} {value:.3g}" for name, value in self.max_abs.items()]
        out += [f"  {name:<32} {count} steps differ" for name, count in self.flag_mismatches.items()]
        return out


def config_from_log(source):
    """The EnvConfig a log was recorded with (from its gj_warp.config metadata record)."""
    from gj_warp.config import EnvConfig

    record = read_metadata(source, require_log=False).get(CONFIG_METADATA)
    if record is None:
        raise EpisodeLogError(f"the log has no {CONFIG_METADATA} record, so its config is unknown")
    try:
        return EnvConfig(**json.loads(record["config"]))
    except (TypeError, ValueError, KeyError) as exc:
        raise EpisodeLogError(f"the log's config does not fit this gj_warp's EnvConfig: {exc}") from exc


def jpeg_quality_from_log(source) -> int:
    """The JPEG quality the log's frames were encoded with."""
    return int(read_metadata(source)[LOG_METADATA]["jpeg_quality"])


def _jpeg_roundtrip(frame: np.ndarray, quality: int) -> np.ndarray:
    ok, jpeg = cv2.imencode(".jpg", np.ascontiguousarray(frame[..., ::-1]), [int(cv2.IMWRITE_JPEG_QUALITY), quality])
    return cv2.imdecode(jpeg, cv2.IMREAD_COLOR)[..., ::-1]


def resimulate(episode: Episode, config, device: str = "cpu", jpeg_quality: int | None = None) -> Deviation:
    """Replay ``episode``'s actions from its initial state on a fresh 1-env GroupJoinEnv(config) and compare.

    With ``jpeg_quality`` (see jpeg_quality_from_log) and logged frames, the frames are re-rendered,
    JPEG-encoded the same way and compared too.
    """
    from gj_warp.env import GroupJoinEnv

    env = GroupJoinEnv(config.replace(num_envs=1), device=device)
    env.reset(seed=episode.seed)
    env.state.episode[0] = episode.episode
    init = episode.initial_state
    env.set_state(**{name: init[name][None] for name in STATE_FIELDS}, env_ids=[0])
    if episode.first_step:  # the recording began mid-episode: restore the env's counters there too
        env.state.step[0] = episode.first_step
        env.state.episode_return[0] = episode.initial_return
    replayed = {name: np.empty_like(episode.states[name]) for name in STATE_FIELDS}
    rewards = np.empty_like(episode.rewards)
    terms = {name: np.empty_like(v) for name, v in episode.reward_terms.items()}
    terminated = np.zeros_like(episode.terminated)
    truncated = np.zeros_like(episode.truncated)
    compare_frames = episode.frames is not None and jpeg_quality is not None
    frame_dev = 0.0
    episode_return = None
    for i, action in enumerate(episode.actions):
        if compare_frames:
            frame = env.render_camera([0])[0].cpu().numpy()
            decoded = _jpeg_roundtrip(frame, jpeg_quality)
            frame_dev = max(frame_dev, float(np.abs(decoded.astype(np.int16) - episode.frames[i]).max()))
        _, reward, term, trunc, info = env.step(torch.as_tensor(action[None], device=env.device))
        done = bool(term[0]) or bool(trunc[0])
        source = info["final_state"] if done else env.state
        for name in STATE_FIELDS:
            replayed[name][i] = source[name][0].cpu().numpy()
        rewards[i] = float(reward[0])
        for name in terms:
            terms[name][i] = float(info["reward_terms"][name][0])
        terminated[i], truncated[i] = bool(term[0]), bool(trunc[0])
        if done:
            episode_return = float(info["episode_return"][0])
    if episode_return is None:  # the recorder stopped first: the running return, summed as the env sums it
        total = np.float32(episode.initial_return)
        for r in rewards:
            total = np.float32(total + r)
        episode_return = float(total)
    max_abs = {name: _max_abs(replayed[name], episode.states[name]) for name in STATE_FIELDS}
    max_abs["reward"] = _max_abs(rewards, episode.rewards)
    max_abs.update({f"terms.{name}": _max_abs(terms[name], episode.reward_terms[name]) for name in terms})
    max_abs["episode_return"] = abs(episode_return - episode.summary.episode_return)
    if compare_frames:
        max_abs["frames"] = frame_dev
    flags = {"terminated": int((terminated != episode.terminated).sum()),
             "truncated": int((truncated != episode.truncated).sum())}
    env.close()
    return Deviation(max_abs=max_abs, flag_mismatches=flags)


def _max_abs(a: np.ndarray, b: np.ndarray) -> float:
    if a.size == 0:
        return 0.0
    return float(np.abs(a.astype(np.float64) - b.astype(np.float64)).max())
