"""Tests of dlsm_plugin.cli."""
