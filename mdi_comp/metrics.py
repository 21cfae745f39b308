"""Error figures of a shadow AOV against ground truth, as the tests and benchmarks state them.

- MAE, RMSE and the 99th percentile of the absolute error, on interior pixels;
- light leaks: pixels the truth calls fully shadowed (>= 0.98) that we call mostly lit (<= 0.5);
- acne: pixels the truth calls lit (<= 0.02) that we call mostly shadowed (>= 0.5);
- umbra light: the mean light we let into the truth's umbra (truth >= 0.98), the soft side of
  leaking.
Rates are fractions of the interior pixels.
"""

from __future__ import annotations

import numpy as np

LEAK_TRUTH, LEAK_OURS = 0.98, 0.5
ACNE_TRUTH, ACNE_OURS = 0.02, 0.5


def compare(ours: np.ndarray, truth: np.ndarray, interior: np.ndarray | None = None) -> dict:
    """Figures of ``ours`` against ``truth`` ((H, W) occluded fractions) on ``interior`` pixels."""
    ours = np.asarray(ours, np.float64)
    truth = np.asarray(truth, np.float64)
    mask = np.ones(ours.shape, bool) if interior is None else np.asarray(interior, bool)
    o, t = ours[mask], truth[mask]
    n = max(o.size, 1)
    err = np.abs(o - t)
    umbra = t >= LEAK_TRUTH
    return {
        "pixels": int(o.size),
        "mae": float(err.mean()) if o.size else 0.0,
        "bias": float((o - t).mean()) if o.size else 0.0,
        "rmse": float(np.sqrt((err**2).mean())) if o.size else 0.0,
        "p99": float(np.percentile(err, 99)) if o.size else 0.0,
        "leak_rate": float(np.count_nonzero((t >= LEAK_TRUTH) & (o <= LEAK_OURS)) / n),
        "acne_rate": float(np.count_nonzero((t <= ACNE_TRUTH) & (o >= ACNE_OURS)) / n),
        "umbra_light": float(np.clip(t[umbra] - o[umbra], 0, 1).mean()) if umbra.any() else 0.0,
    }


def interior_pixels(alpha: np.ndarray, truth_interior: np.ndarray, border: int = 2) -> np.ndarray:
    """Pixels fully covered in both renders, away from the image border."""
    m = np.asarray(truth_interior, bool) & (np.asarray(alpha) > 0.999)
    if border > 0:
        m[:border] = m[-border:] = False
        m[:, :border] = m[:, -border:] = False
    return m
