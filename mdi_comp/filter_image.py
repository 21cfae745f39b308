"""The ``image`` filter: n x n filter weights from a picture of the light's shape.

``mdi:filterImage`` names any image OpenImageIO reads. Its first channel (or the Rec. 709
luminance of RGB) is box-filtered to n x n by exact area averaging, negatives and non-finite values
become 0, and row 0 of the weights is the top of the image.
"""

from __future__ import annotations

import os

import numpy as np

from .errors import MdiCompError

LUMINANCE = np.array([0.2126, 0.7152, 0.0722])  # Rec. 709 / sRGB primaries


def read_channel(path: str | os.PathLike) -> np.ndarray:
    """The image at ``path`` as one (H, W) float64 channel, row 0 at the top.

    Parameters
    ----------
    path : str or os.PathLike
        Any file OpenImageIO reads (first subimage, first MIP level).

    Returns
    -------
    numpy.ndarray
        The first channel, or the luminance of the first three when there are three or more.

    Raises
    ------
    MdiCompError
        The file is missing or OpenImageIO cannot read it.
    """
    import OpenImageIO as oiio

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise MdiCompError(f"filter image {path}: no such file")
    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise MdiCompError(f"filter image {path}: cannot read it ({_oiio_error(oiio)})")
    try:
        pixels = inp.read_image("float")
        error = inp.geterror() if pixels is None else ""
    finally:
        inp.close()
    if pixels is None or np.size(pixels) == 0:
        raise MdiCompError(f"filter image {path}: cannot read it ({error or 'no pixels'})")
    pixels = np.asarray(pixels, dtype=np.float64)
    if pixels.ndim == 2:
        pixels = pixels[..., None]
    if pixels.ndim == 4:  # volume images: the first slice
        pixels = pixels[0]
    if pixels.shape[-1] >= 3:
        return pixels[..., :3] @ LUMINANCE
    return pixels[..., 0]


def _oiio_error(oiio) -> str:
    text = oiio.geterror().strip()
    return text.splitlines()[0] if text else "unknown format"


def area_matrix(size: int, n: int) -> np.ndarray:
    """(n, size) weights that average ``size`` unit cells into ``n`` equal cells by overlap.

    Row ``i`` holds the overlap of each source cell ``[k, k + 1)`` with the target cell
    ``[i * size / n, (i + 1) * size / n)``, divided by the target cell's length: each row sums
    to 1, so constant images stay constant, up- or down-sampled.
    """
    edges = np.arange(n + 1) * (size / n)
    lo, hi = edges[:-1, None], edges[1:, None]
    k = np.arange(size)[None, :]
    overlap = np.clip(np.minimum(hi, k + 1) - np.maximum(lo, k), 0.0, None)
    return overlap / (size / n)


def box_resample(image: np.ndarray, n: int) -> np.ndarray:
    """Area-average a (H, W) array to (n, n)."""
    h, w = image.shape
    return area_matrix(h, n) @ image @ area_matrix(w, n).T


def image_weights(path: str | os.PathLike, n: int) -> np.ndarray:
    """n x n filter weights from the image at ``path``.

    Parameters
    ----------
    path : str or os.PathLike
        The weights image (``mdi:filterImage``, resolved to an absolute path by the stage reader).
    n : int
        Samples per axis (``sqrt(samples)``).

    Returns
    -------
    numpy.ndarray
        (n, n) float32, finite and >= 0, row 0 at the top of the image.

    Raises
    ------
    MdiCompError
        The file cannot be read, or every weight is zero.
    """
    n = int(n)
    if n < 1:
        raise MdiCompError(f"filter image {os.fspath(path)}: {n} samples per axis")
    channel = read_channel(path)
    channel = np.where(np.isfinite(channel), np.maximum(channel, 0.0), 0.0)
    weights = np.maximum(box_resample(channel, n), 0.0).astype(np.float32)
    if not weights.any():
        raise MdiCompError(f"filter image {os.fspath(path)}: all weights are zero (the image "
                           "should be bright where the light emits)")
    return weights


__all__ = ["image_weights", "read_channel", "box_resample", "area_matrix"]
