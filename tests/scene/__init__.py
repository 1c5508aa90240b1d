"""Tests of dlsm_plugin.scene."""
