"""Tests of dlsm_plugin.io."""
