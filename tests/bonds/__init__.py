"""Tests of dlsm_plugin.bonds."""
