"""Test helpers that observe the system from outside (not through the project's own links)."""
