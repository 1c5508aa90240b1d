"""Whole scenes through the CLI and physics checks that span layers."""
