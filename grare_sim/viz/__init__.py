"""Rerun recording of episodes (``.rrd`` files), the viewer helpers and the paper's figures."""

from grare_sim.viz.recorder import EpisodeRecorder, NullRecorder, make_recorder
from grare_sim.viz.viewer import combine_scene, view

__all__ = ["EpisodeRecorder", "NullRecorder", "combine_scene", "make_recorder", "view"]
