"""Bundled example stages, installed with the package."""

from __future__ import annotations

import os

EXAMPLES = {"poles_and_bush": "poles_and_bush.usda"}


def example_path(name: str) -> str:
    """Path of a bundled example stage."""
    return os.path.join(os.path.dirname(__file__), EXAMPLES[name])
