"""Tests of dlsm_plugin.analytic."""
