"""Tests of the coupling package (FEM region, coupled model)."""
