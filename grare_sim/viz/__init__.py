"""Rerun recording of episodes (``.rrd`` files) and a viewer helper."""

from grare_sim.viz.recorder import EpisodeRecorder, NullRecorder, make_recorder, view

__all__ = ["EpisodeRecorder", "NullRecorder", "make_recorder", "view"]
