"""Shared helpers of the bench scripts."""

from catwarp.records import environment_facts, write_json  # noqa: F401  (re-exported for the scripts)
