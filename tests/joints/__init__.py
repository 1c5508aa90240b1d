"""Tests of dlsm_plugin.joints."""
