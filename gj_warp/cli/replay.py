"""Inspect an episode log: list its episodes, render one to MP4 and a PNG strip, print its metrics, re-simulate.

    python scripts/replay.py runs/demo/episodes.mcap                     # list, render episode 0
    python scripts/replay.py runs/demo/episodes.mcap --episode 3 --resimulate
    python scripts/replay.py runs/demo/episodes.mcap --no-render --resimulate-all

An MP4 or PNG already there is kept (exit 1 before anything is written) unless --overwrite says to replace it.

A damaged log gives its intact episodes after one `warning:` line; bad input (a file that is not a gj_warp
episode log, a bad flag) ends with one line, `error: <ErrorType>: <what was expected>`, and exit status 1.
"""

from __future__ import annotations

import json
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import tyro

from gj_warp.atomic import refuse_to_replace, writable_out
from gj_warp.episodes import read_episodes, read_metadata
from gj_warp.episodes.metrics import episode_metrics
from gj_warp.episodes.replay import write_strip, write_video
from gj_warp.episodes.schema import LOG_METADATA
from gj_warp.errors import ConfigError, GjWarpError
from gj_warp.results import markdown_table


@dataclass(frozen=True)
class ReplayArgs:
    file: tyro.conf.Positional[str]
    """The episode log (.mcap); a damaged or unfinished (.partial) one gives what it holds."""
    episode: int = 0
    """Index (in the listing) of the episode to render, print and re-simulate."""
    out: Optional[str] = None
    """Directory for the MP4 and PNG (default: beside the log)."""
    render: bool = True
    """Write the MP4 and the PNG strip."""
    columns: int = 6
    """States shown in the PNG strip."""
    overwrite: bool = False
    """Replace an MP4 or PNG this episode's render already wrote there (refused otherwise)."""
    resimulate: bool = False
    """Replay the episode's actions from its initial state and print the largest deviations."""
    resimulate_all: bool = False
    """Re-simulate every episode and print one line each."""
    device: str = "cpu"
    """Device of the re-simulation ('cpu' or 'cuda[:N]')."""


def check_args(args: ReplayArgs) -> None:
    """Refuse bad flags before anything is read or written."""
    if isinstance(args.columns, bool) or args.columns < 1:
        raise ConfigError(f"--columns = {args.columns!r} is out of range; allowed: an int >= 1 (states in the strip)")
    if args.episode < 0:
        raise ConfigError(f"--episode = {args.episode!r} is out of range; allowed: an index >= 0 into the listing")
    if args.render and args.out is not None:
        out = Path(args.out)
        blocker = next((p for p in (out, *out.parents) if p.exists()), None)
        if blocker is not None and not blocker.is_dir():
            raise ConfigError(f"--out {args.out!r} must be a directory (or a new path); {str(blocker)!r} is a file")


def read_log(file: str) -> tuple[list, dict]:
    """The log's episodes and metadata; damage is reported in one 'warning:' line (EpisodeLogError if the file
    is no gj_warp log: missing, a directory, text, empty)."""
    metadata = read_metadata(file, require_log=False)  # a damaged gj_warp.log record is rebuilt by the reader
    with warnings.catch_warnings(record=True) as warned:
        warnings.simplefilter("always")
        episodes = read_episodes(file, on_error="warn")
    for warning in warned:
        print(f"warning: {warning.message}", file=sys.stderr)
    return episodes, metadata


def render_paths(out: Path, file: str, index: int, episode) -> tuple[Path, Path]:
    """The MP4 and PNG one episode's render writes under `out`, named after the log, listing index, env, episode."""
    stem = f"{Path(file).name.split('.')[0]}_{index}_env{episode.env_id}_ep{episode.episode}"
    return out / f"{stem}.mp4", out / f"{stem}.png"


def main(args: ReplayArgs | None = None) -> None:
    from gj_warp.episodes.resimulate import config_from_log

    args = args or tyro.cli(ReplayArgs)
    check_args(args)
    episodes, metadata = read_log(args.file)
    config = config_from_log(args.file)
    log = metadata.get(LOG_METADATA)
    dt = float(log["dt"]) if log else config.dt
    style = dict(ospace_radius=config.ospace_radius, fov_deg=config.camera_fov_deg,
                 room_half_size=config.room_half_size)
    rows = [{"#": i, "env": e.env_id, "episode": e.episode, "seed": e.seed, "length": e.length,
             "return": e.summary.episode_return, "success": e.summary.success, "finished": e.summary.finished,
             "frames": e.frames is not None} for i, e in enumerate(episodes)]
    episode = episodes[args.episode] if args.episode < len(episodes) else None  # check_args refused < 0
    out = Path(args.out) if args.out else Path(args.file).parent
    # None without --render; also None when the episode is out of range, which is refused after the listing below
    paths = render_paths(out, args.file, args.episode, episode) if args.render and episode is not None else None
    if paths:  # refuse before printing anything, so a refused run says only why
        refuse_to_replace(paths, args.overwrite)
    print(markdown_table(rows) if rows else "the log holds no complete episode")
    if not episodes:
        return
    if episode is None:
        raise ConfigError(f"--episode = {args.episode} is out of range; allowed: [0, {len(episodes)}) (the listing)")
    print(f"\nepisode #{args.episode} (env {episode.env_id}, episode {episode.episode}):")
    print(json.dumps(episode_metrics(episode, dt), indent=2))
    if paths:
        video, strip = paths
        with writable_out(out):
            print(f"wrote {write_video(episode, video, dt, **style)}")
            print(f"wrote {write_strip(episode, strip, dt, columns=args.columns, **style)}")
    if args.resimulate or args.resimulate_all:
        from gj_warp.episodes.resimulate import resimulate

        quality = int(log["jpeg_quality"]) if log else None  # None: frames are not compared
        chosen = range(len(episodes)) if args.resimulate_all else [args.episode]
        for i in chosen:
            deviation = resimulate(episodes[i], config, device=args.device, jpeg_quality=quality)
            verdict = "exact" if deviation.exact else "DIFFERS"
            print(f"\nre-simulation of #{i} on {args.device}: {verdict}; largest deviations:")
            print("\n".join(deviation.lines()))


def cli() -> None:
    """``gj-warp replay`` and ``python scripts/replay.py``: main() as a program (bad input: one line, exit 1)."""
    try:
        main()
    except GjWarpError as err:  # bad input: say what was expected, without a traceback
        sys.exit(f"error: {type(err).__name__}: {err}")


if __name__ == "__main__":
    cli()
