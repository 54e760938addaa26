"""Snapshot and catalogue file formats."""
