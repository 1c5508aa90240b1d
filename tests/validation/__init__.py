"""Tests of dlsm_plugin.validation."""
