"""Options shared by the commands, and their parsing."""

from __future__ import annotations

import re

import click

from ..camera import data_window_problem
from ..errors import UsageError


def parse_resolution(value: str | None) -> tuple[int, int] | None:
    """``WxH`` -> (W, H)."""
    if value is None:
        return None
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", value)
    if not m or int(m.group(1)) < 1 or int(m.group(2)) < 1:
        raise UsageError(f"--resolution {value}: expected WxH, e.g. 1920x1080")
    return int(m.group(1)), int(m.group(2))


def parse_data_window(values) -> tuple[float, float, float, float] | None:
    """``--data-window-ndc XMIN YMIN XMAX YMAX`` -> the four numbers, checked."""
    if not values:
        return None
    box = tuple(float(v) for v in values)
    if data_window_problem(box):
        shown = " ".join(f"{v:g}" for v in box)
        raise UsageError(f"--data-window-ndc {shown}: expected finite XMIN YMIN XMAX YMAX with "
                         "XMIN < XMAX and YMIN < YMAX")
    return box


# More threads than any machine's cores only costs memory, and OpenMP's runtime fails (or
# crashes) creating tens of thousands.
MAX_THREADS = 1024


def node_options(f):
    """The node's knobs: shared by ``mdi-comp STAGE`` and ``mdi-comp shadow``."""
    for opt in reversed([
        click.option("--samples", type=int, default=None,
                     help="Rays per receiver, a square number [schema, else 36]."),
        click.option("--seed", type=int, default=0, show_default=True,
                     help="Seed of the jitter and bias; same seed, same pixels."),
        click.option("--full-fragment-samples", is_flag=True,
                     help="Every camera fragment gets all --samples rays (by default one of "
                     "coverage c gets about c x --samples: a pixel's fragments share one "
                     "surface's rays)."),
        click.option("--independent-rays", is_flag=True,
                     help="Each ray toward a light cell of its own, not the one matching its "
                     "place on the pixel (the paper's correlated rays): sharper where a pixel "
                     "is as wide as the penumbra (fine stripes), 3-8 % slower."),
        click.option("--threads", type=click.IntRange(1, MAX_THREADS), default=None,
                     help="Threads [all cores]; the output does not depend on it."),
        click.option("--stats", "stats_path", type=click.Path(dir_okay=False), default=None,
                     help="Write timings and per-light MDI figures as JSON."),
    ]):
        f = opt(f)
    return f
