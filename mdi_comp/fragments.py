"""The camera pass: per camera pixel, the visible surface fragments with their coverage.

Rasterised in C (``nodes/src/camera.c``) from ``subpixel`` x ``subpixel`` samples a pixel, like
the paper's A-buffer: each fragment is a surface point, its normal, its camera depth, the fraction
of the pixel it covers and its colour. These are the receivers of the node, and the samples of
the camera deep EXR.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _core
from .camera import View
from .native import camera_view_struct


@dataclass
class Fragments:
    """Camera fragments, (H, W, K) slots of which the first ``nfrag[y, x]`` are used.

    Attributes
    ----------
    position, normal, color : numpy.ndarray
        (H, W, K, 3) float32 world-space point, unit normal facing the camera, display colour.
    depth, coverage : numpy.ndarray
        (H, W, K) float32 distance along the view axis, and fraction of the pixel covered.
    prim : numpy.ndarray
        (H, W, K) int32 triangle index of the fragment, -1 in unused slots.
    nfrag : numpy.ndarray
        (H, W) int32 fragments per pixel, nearest first.
    """

    position: np.ndarray
    normal: np.ndarray
    depth: np.ndarray
    coverage: np.ndarray
    color: np.ndarray
    prim: np.ndarray
    nfrag: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return self.nfrag.shape

    @property
    def valid(self) -> np.ndarray:
        """(H, W, K) bool: the slots holding a fragment."""
        k = self.depth.shape[2]
        return np.arange(k)[None, None, :] < self.nfrag[:, :, None]

    @property
    def alpha(self) -> np.ndarray:
        """(H, W) float32 total coverage of each pixel."""
        return self.coverage.sum(axis=2, dtype=np.float32)


def camera_fragments(triangles: np.ndarray, colors: np.ndarray, view: View, subpixel: int = 4,
                     max_frags: int = 4, nthreads: int = 1) -> Fragments:
    """Run the camera pass over ``triangles`` ((T, 3, 3) float32) seen through ``view``, between
    its near and far clipping planes (a crop's samples placed exactly as its frame's, so its
    fragments are the frame's there)."""
    h, w, k = view.height, view.width, max_frags
    tris = np.ascontiguousarray(triangles, dtype=np.float32)
    cols = np.ascontiguousarray(colors, dtype=np.float32).reshape(-1, 3)
    out = Fragments(
        position=np.zeros((h, w, k, 3), np.float32), normal=np.zeros((h, w, k, 3), np.float32),
        depth=np.zeros((h, w, k), np.float32), coverage=np.zeros((h, w, k), np.float32),
        color=np.zeros((h, w, k, 3), np.float32), prim=np.zeros((h, w, k), np.int32),
        nfrag=np.zeros((h, w), np.int32))
    _core.camera_pass(tris, cols, camera_view_struct(view), tuple(view.origin), float(view.far),
                      subpixel, max_frags, out.position,
                      out.normal, out.depth, out.coverage, out.color, out.prim, out.nfrag,
                      nthreads)
    return out
