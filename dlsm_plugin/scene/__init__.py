"""Scenes: a TOML file parsed and validated into a frozen :class:`Scene` (:mod:`.parse`), and the
shrinking of plane-wave columns to their periodic minimum (:mod:`.reduction`)."""

from dlsm_plugin.scene.parse import Joint, Output, Probe, Scene, Source, TimeControl, load_scene, parse_scene

__all__ = ["Joint", "Output", "Probe", "Scene", "Source", "TimeControl", "load_scene", "parse_scene"]
