"""Camera projection: screen window, pixel rays and the OpenEXR camera matrices.

One place decides how a pixel maps to a ray, so the C camera pass, the ground truth and the EXR
headers agree: pixel centres at +0.5, row 0 at the top, the aperture conformed to the image aspect
by UsdRender's ``aspectRatioConformPolicy`` (default ``expandAperture``), done by hand because
usd-core has no CameraUtil.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .errors import MdiCompError
from .scene import Camera, transform_points

# OpenEXR NDC: (0, 0) top-left, (1, 1) bottom-right, applied after the GL projection.
_GL_TO_EXR_NDC = np.array(
    [[0.5, 0, 0, 0], [0, -0.5, 0, 0], [0, 0, 1, 0], [0.5, 0.5, 0, 1]], dtype=np.float64
)
# OpenEXR camera space looks down +Z (left-handed); USD cameras look down -Z.
_FLIP_Z = np.diag([1.0, 1.0, -1.0, 1.0])

CONFORM_POLICIES = ("expandAperture", "cropAperture", "adjustApertureWidth",
                    "adjustApertureHeight", "adjustPixelAspectRatio")


@dataclass(frozen=True)
class View:
    """A camera bound to an image size.

    ``window`` is (left, right, bottom, top) of the image on the plane at unit distance in front of
    a perspective camera, or in scene units for an orthographic one, in camera space.

    A view made by :meth:`crop` is a window of a frame: ``origin`` is the frame's pixel of its
    pixel (0, 0) and ``grid`` the frame's pixel grid (left, top, pixel width, pixel height), which
    the C passes place its samples on exactly as on the frame's (``window`` is the same within
    rounding). A frame's own view has origin (0, 0) and no grid.
    """

    camera_to_world: np.ndarray
    world_to_camera: np.ndarray
    orthographic: bool
    window: tuple[float, float, float, float]
    width: int
    height: int
    near: float
    far: float
    origin: tuple[int, int] = (0, 0)
    grid: tuple[float, float, float, float] | None = None

    def pixel_grid(self) -> tuple[float, float, float, float]:
        """(left, top, pixel width, pixel height) of the pixel grid the image lies on."""
        if self.grid is not None:
            return self.grid
        left, right, bottom, top = self.window
        return left, top, (right - left) / self.width, (top - bottom) / self.height

    def pixel_rays(self, px: np.ndarray, py: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World-space ray origins and unit directions through continuous pixel positions.

        Parameters
        ----------
        px, py : numpy.ndarray
            Pixel coordinates; the centre of pixel (i, j) is (i + 0.5, j + 0.5), row 0 at the top.
        """
        left, right, bottom, top = self.window
        sx = left + (np.asarray(px, np.float64) / self.width) * (right - left)
        sy = top - (np.asarray(py, np.float64) / self.height) * (top - bottom)
        n = sx.size
        if self.orthographic:
            o = np.stack([sx.ravel(), sy.ravel(), np.zeros(n)], axis=1)
            d = np.tile([0.0, 0.0, -1.0], (n, 1))
        else:
            o = np.zeros((n, 3))
            d = np.stack([sx.ravel(), sy.ravel(), -np.ones(n)], axis=1)
        o_w = transform_points(o, self.camera_to_world)
        d_w = transform_points(d, self.camera_to_world, w=0.0)
        d_w /= np.linalg.norm(d_w, axis=1, keepdims=True)
        return o_w, d_w

    def crop(self, data_window) -> View:
        """The view of pixels ``data_window`` (((x0, y0), (x1, y1)), inclusive, in this view's
        pixels; reaching outside the image is overscan): the same camera, its image those
        pixels, pixel (i, j) of the crop being pixel (x0 + i, y0 + j) of this view."""
        (x0, y0), (x1, y1) = data_window
        left, right, bottom, top = self.window
        sx, sy = (right - left) / self.width, (top - bottom) / self.height
        window = (left + x0 * sx, left + (x1 + 1) * sx, top - (y1 + 1) * sy, top - y0 * sy)
        return replace(self, window=tuple(float(v) for v in window), width=int(x1 - x0 + 1),
                       height=int(y1 - y0 + 1),
                       origin=(self.origin[0] + int(x0), self.origin[1] + int(y0)),
                       grid=self.pixel_grid())

    def gl_projection(self) -> np.ndarray:
        """The OpenGL projection as a row-vector matrix (clip = p_cam @ P)."""
        left, right, bottom, top = self.window
        n, f = self.near, self.far
        p = np.zeros((4, 4))
        if self.orthographic:
            p[0, 0] = 2.0 / (right - left)
            p[1, 1] = 2.0 / (top - bottom)
            p[2, 2] = -2.0 / (f - n)
            p[3, 0] = -(right + left) / (right - left)
            p[3, 1] = -(top + bottom) / (top - bottom)
            p[3, 2] = -(f + n) / (f - n)
            p[3, 3] = 1.0
        else:
            p[0, 0] = 2.0 / (right - left)
            p[1, 1] = 2.0 / (top - bottom)
            p[2, 0] = (right + left) / (right - left)
            p[2, 1] = (top + bottom) / (top - bottom)
            p[2, 2] = -(f + n) / (f - n)
            p[2, 3] = -1.0
            p[3, 2] = -2.0 * f * n / (f - n)
        return p

    def exr_world_to_camera(self) -> np.ndarray:
        """OpenEXR ``worldToCamera`` (row-vector, +Z forward)."""
        return self.world_to_camera @ _FLIP_Z

    def exr_world_to_ndc(self) -> np.ndarray:
        """OpenEXR ``worldToNDC``: (0, 0) top-left, (1, 1) bottom-right after the divide."""
        return self.world_to_camera @ self.gl_projection() @ _GL_TO_EXR_NDC


def conform_window(window, image_aspect: float, policy: str = "expandAperture"):
    """Fit a (left, right, bottom, top) window to the image's display aspect.

    Implements UsdRender's ``aspectRatioConformPolicy`` as CameraUtilConformWindow does
    (CameraUtil is not in usd-core). The window keeps its centre (the aperture offset).

    Parameters
    ----------
    window : tuple of float
        (left, right, bottom, top) of the camera's aperture.
    image_aspect : float
        Display aspect of the image: width * pixelAspectRatio / height.
    policy : str
        ``expandAperture`` (grow the aperture to show more), ``cropAperture`` (shrink it),
        ``adjustApertureWidth``, ``adjustApertureHeight`` (change only that side), or
        ``adjustPixelAspectRatio`` (keep the aperture; the pixels stretch).

    Returns
    -------
    tuple of float
        The conformed (left, right, bottom, top).

    Raises
    ------
    MdiCompError
        Unknown policy, or a non-positive aspect.
    """
    if policy not in CONFORM_POLICIES:
        raise MdiCompError(f"aspectRatioConformPolicy {policy!r}: expected one of "
                           f"{', '.join(CONFORM_POLICIES)}")
    if not image_aspect > 0 or not np.isfinite(image_aspect):
        raise MdiCompError(f"image aspect {image_aspect}: must be positive")
    left, right, bottom, top = window
    w, h = right - left, top - bottom
    cx, cy = 0.5 * (left + right), 0.5 * (bottom + top)
    aspect = w / h
    if policy == "expandAperture":
        policy = "adjustApertureWidth" if image_aspect > aspect else "adjustApertureHeight"
    elif policy == "cropAperture":
        policy = "adjustApertureWidth" if image_aspect < aspect else "adjustApertureHeight"
    if policy == "adjustApertureWidth":
        w = h * image_aspect
    elif policy == "adjustApertureHeight":
        h = w / image_aspect
    # adjustPixelAspectRatio keeps the aperture: pixels stretch instead.
    return (cx - 0.5 * w, cx + 0.5 * w, cy - 0.5 * h, cy + 0.5 * h)


def make_view(camera: Camera, width: int, height: int, policy: str = "expandAperture",
              pixel_aspect: float = 1.0) -> View:
    """Bind ``camera`` to a ``width`` x ``height`` image.

    Parameters
    ----------
    camera : Camera
    width, height : int
        Image size in pixels.
    policy : str
        UsdRender ``aspectRatioConformPolicy``, see :func:`conform_window`.
    pixel_aspect : float
        UsdRender ``pixelAspectRatio`` (pixel width / height); ignored by
        ``adjustPixelAspectRatio``, which keeps the aperture.

    Returns
    -------
    View
        Window on the plane at unit distance (perspective) or in scene units (orthographic, the
        apertures being tenths of a unit), offsets included, conformed to the image.
    """
    if not pixel_aspect > 0 or not np.isfinite(pixel_aspect):
        raise MdiCompError(f"pixelAspectRatio {pixel_aspect}: must be positive")
    if camera.projection == "orthographic":
        scale = 0.1  # orthographic apertures are in tenths of a scene unit
        ortho = True
    else:
        scale = 1.0 / camera.focal_length
        ortho = False
    hw = 0.5 * camera.horizontal_aperture * scale
    hh = 0.5 * camera.vertical_aperture * scale
    ox = camera.horizontal_aperture_offset * scale
    oy = camera.vertical_aperture_offset * scale
    window = (ox - hw, ox + hw, oy - hh, oy + hh)
    window = conform_window(window, width * pixel_aspect / height, policy)
    c2w = np.asarray(camera.camera_to_world, dtype=np.float64)
    near, far = camera.clipping_range
    return View(c2w, np.linalg.inv(c2w), ortho, tuple(float(v) for v in window),
                int(width), int(height), float(near), float(far))


NOT_FOUR_NUMBERS = "expected four finite numbers"


def data_window_problem(ndc) -> str | None:
    """Why ``ndc`` is no UsdRender ``dataWindowNDC`` (four finite numbers xmin, ymin, xmax, ymax
    with xmin < xmax and ymin < ymax), or None: the one rule of the stage's attribute, the
    ``--data-window-ndc`` flag and :class:`mdi_comp.pipeline.RenderOptions`."""
    try:
        box = tuple(float(v) for v in ndc)
    except (TypeError, ValueError):
        box = ()
    if len(box) != 4 or not all(math.isfinite(v) for v in box):
        return NOT_FOUR_NUMBERS
    if not (box[0] < box[2] and box[1] < box[3]):
        return "needs xmin < xmax and ymin < ymax"
    return None


def data_window(width: int, height: int, ndc) -> tuple[tuple[int, int], tuple[int, int]]:
    """The pixels of a ``width`` x ``height`` image that UsdRender's ``dataWindowNDC`` asks for.

    Parameters
    ----------
    width, height : int
        The image (the display window), in pixels.
    ndc : tuple of float
        (xmin, ymin, xmax, ymax) with (0, 0) the image's bottom-left corner and (1, 1) its
        top-right one; beyond the unit square is overscan.

    Returns
    -------
    tuple
        ((x0, y0), (x1, y1)), inclusive, row 0 at the top (OpenEXR's data window): the pixels
        whose centres the window holds, as the schema says, taking a centre on the window's left
        or bottom edge in and one on its right or top edge out, so that windows sharing an edge
        split the image without losing or repeating a pixel.

    Raises
    ------
    MdiCompError
        The window holds no pixel centre.
    """
    xmin, ymin, xmax, ymax = (float(v) for v in ndc)
    # Column i's centre is at NDC x (i + 0.5) / W, row j's at NDC y 1 - (j + 0.5) / H.
    x0, x_end = math.ceil(xmin * width - 0.5), math.ceil(xmax * width - 0.5)
    y0, y_end = math.floor((1.0 - ymax) * height - 0.5) + 1, \
        math.floor((1.0 - ymin) * height - 0.5) + 1
    if x_end <= x0 or y_end <= y0:
        raise MdiCompError(f"dataWindowNDC {tuple(ndc)}: holds no pixel centre of the "
                           f"{width}x{height} image")
    return (x0, y0), (x_end - 1, y_end - 1)
