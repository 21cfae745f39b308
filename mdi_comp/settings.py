"""Bounds of the node's settings: one rule for the command-line flags (``--mdi-resolution``,
``--buckets``, ``--samples``), the MdiShadowAPI attributes a stage authors (``mdi:resolution``,
``mdi:buckets``, ``mdi:samples``) and those an MDI's header carries.

Pure Python (no pxr, no extension): :mod:`mdi_comp.stage` checks a light's attributes with it
as it reads them, and the pipeline, the node and the deep readers check the rest.
"""

from __future__ import annotations

import math

RESOLUTION_RANGE = (8, 65536)  # an MDI's side in layered depth pixels, inclusive
BUCKET_COUNTS = (32, 64)  # the bitmask's width
MAX_SAMPLES_PER_AXIS = 64  # the node's n x n grid of jittered samples


def samples_problem(samples: int) -> str | None:
    """Why ``samples`` rays per receiver make no n x n grid the node takes, or None."""
    n = math.isqrt(max(int(samples), 0))
    if samples < 1 or n * n != samples:
        return "must be a positive square number (36 = 6x6)"
    if n > MAX_SAMPLES_PER_AXIS:
        return f"at most {MAX_SAMPLES_PER_AXIS ** 2} ({MAX_SAMPLES_PER_AXIS}x" \
               f"{MAX_SAMPLES_PER_AXIS})"
    return None
