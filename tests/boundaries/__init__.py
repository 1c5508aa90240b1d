"""Tests of dlsm_plugin.boundaries."""
