"""Tests of dlsm_plugin.solver."""
