"""Episode logs: MCAP files that Foxglove opens, read back as numpy, and re-simulated exactly.

    from gj_warp.episodes import EpisodeRecorder, read_episodes
"""

from gj_warp.episodes.episode import Episode, EpisodeSummary
from gj_warp.episodes.reader import iter_episodes, read_episodes, read_metadata
from gj_warp.episodes.recorder import EpisodeRecorder

__all__ = ["Episode", "EpisodeRecorder", "EpisodeSummary", "iter_episodes", "read_episodes", "read_metadata"]
