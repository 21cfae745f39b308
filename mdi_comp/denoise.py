"""``--denoise``: the penumbra-noise post-process the paper planned (§5), an edge-aware a-trous
wavelet filter over the flat AOV guided by each pixel's nearest fragment (depth and normal).

Opt-in: it trades noise for a little blur across penumbrae. The benchmark measures whether it
lowers the error at equal samples. It applies to the flat AOV only; the deep AOV keeps the node's
per-sample values.
"""

from __future__ import annotations

import numpy as np

from . import _core
from .fragments import Fragments

DEFAULT_ITERATIONS = 2
SIGMA_DEPTH = 0.005  # relative depth difference per step that costs a tap e^-1 of its weight
SIGMA_VALUE = 0.1  # shadow difference of one sigma: hard edges stay hard


def denoise_aov(flat: np.ndarray, frags: Fragments, iterations: int = DEFAULT_ITERATIONS,
                nthreads: int = 1) -> np.ndarray:
    """The denoised premultiplied AOV of ``flat`` ((H, W), premultiplied by the coverage)."""
    alpha = np.ascontiguousarray(frags.alpha, np.float32)
    safe = np.where(alpha > 0, alpha, 1.0)
    value = np.ascontiguousarray(np.clip(flat / safe, 0.0, 1.0), np.float32)
    depth = np.ascontiguousarray(frags.depth[:, :, 0], np.float32)
    normal = np.ascontiguousarray(frags.normal[:, :, 0, :], np.float32)
    out = np.empty_like(value)
    h, w = value.shape
    _core.denoise(value, alpha, depth, normal, w, h, int(iterations), SIGMA_DEPTH, SIGMA_VALUE,
                  out, nthreads)
    return (out * alpha).astype(np.float32)
