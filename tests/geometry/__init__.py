"""Tests of dlsm_plugin.geometry."""
