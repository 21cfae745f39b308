"""EXR output: the flat shadow AOV with OpenEXR's standard camera attributes, written atomically.

The only module that imports OpenEXR (and, for deep files, OpenImageIO). Every file is written
through :func:`mdi_comp.atomic.atomic_path`: under a temporary name in its own folder, renamed into
place when complete, so a killed run leaves no half-written EXR.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .atomic import atomic_path
from .errors import MdiCompError

__all__ = ["Framing", "atomic_path", "framing_of", "header_int", "read_flat", "write_flat_aov"]


def header_int(value: int) -> int | str:
    """An integer as an EXR header value: an ``int`` attribute where it fits OpenEXR's 32 bits,
    else its decimal string (exact: the OpenEXR bindings would wrap it modulo 2^32)."""
    value = int(value)
    return value if -2**31 <= value < 2**31 else str(value)


def _m44f(m: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(m, np.float64), dtype=np.float32).reshape(4, 4)


def camera_attributes(view) -> dict:
    """OpenEXR's standard camera attributes of ``view`` (a :class:`mdi_comp.camera.View`
    bound to the display window): ``worldToCamera``, ``worldToNDC`` (NDC (0, 0) the display
    window's top-left corner), ``screenWindowCenter`` and ``screenWindowWidth``."""
    left, right, bottom, top = view.window
    return {
        "worldToCamera": _m44f(view.exr_world_to_camera()),
        "worldToNDC": _m44f(view.exr_world_to_ndc()),
        "screenWindowCenter": np.array([0.5 * (left + right), 0.5 * (bottom + top)],
                                       np.float32),
        "screenWindowWidth": float(right - left),
    }


@dataclass(frozen=True)
class Framing:
    """Where an image's pixels lie, as an input deep EXR said it, for the AOVs made from it:
    OpenEXR's data and display windows (((x0, y0), (x1, y1)), inclusive) and the standard
    attributes tying them to the camera, typed as OpenEXR defines them (``worldToCamera`` and
    ``worldToNDC`` M44f, ``screenWindowCenter`` V2f, ``screenWindowWidth`` and
    ``pixelAspectRatio`` float). A crop or overscan render's AOV then lines up with its plate."""

    data_window: tuple
    display_window: tuple
    attributes: dict = field(default_factory=dict)

    @property
    def origin(self) -> tuple[int, int]:
        return tuple(int(v) for v in self.data_window[0])

    @property
    def pixel_key(self) -> tuple[int, int, int]:
        """(x0, y0, width): the data window's origin in the display window and the display
        window's width, which key each pixel's random numbers (``mdi_pixel_key``): a crop's
        pixels get the whole frame's."""
        (dx, dy), ((x0, y0), (x1, _)) = self.data_window[0], self.display_window
        return int(dx) - int(x0), int(dy) - int(y0), int(x1) - int(x0) + 1


def framing_of(header: dict) -> Framing:
    """The :class:`Framing` of a header as :func:`mdi_comp.deep.read_camera_deep_file` gives it
    (OpenImageIO's names: ``PixelAspectRatio``)."""
    def box(key):
        (x0, y0), (x1, y1) = header[key]
        return (int(x0), int(y0)), (int(x1), int(y1))

    attrs = {}
    for key in ("worldToCamera", "worldToNDC"):
        if key in header:
            attrs[key] = _m44f(header[key])
    if "screenWindowCenter" in header:
        attrs["screenWindowCenter"] = np.asarray(header["screenWindowCenter"], np.float32)
    for key, name in (("screenWindowWidth", "screenWindowWidth"),
                      ("PixelAspectRatio", "pixelAspectRatio")):
        if key in header:
            attrs[name] = float(header[key])
    return Framing(box("dataWindow"), box("displayWindow"), attrs)


def write_flat_aov(path: str, channels: dict[str, np.ndarray], world_to_camera: np.ndarray,
                   world_to_ndc: np.ndarray, attributes: dict | None = None,
                   framing: Framing | None = None) -> None:
    """Write a scanline float EXR of ``channels`` ((H, W) arrays).

    ``worldToCamera`` and ``worldToNDC`` follow OpenEXR's standard attributes (M44f, row-vector).
    With ``framing``, its windows and attributes (which then replace the two matrices); else
    both windows are ``(0, 0) - (W-1, H-1)``.
    """
    import OpenEXR

    header = {
        "compression": OpenEXR.ZIP_COMPRESSION,
        "type": OpenEXR.scanlineimage,
        "worldToCamera": _m44f(world_to_camera),
        "worldToNDC": _m44f(world_to_ndc),
    }
    if framing is not None:
        header.update(framing.attributes)
        header["dataWindow"], header["displayWindow"] = framing.data_window, framing.display_window
    header.update(attributes or {})
    data = {name: np.ascontiguousarray(a, dtype=np.float32) for name, a in channels.items()}
    with atomic_path(path) as tmp:
        try:
            OpenEXR.File(header, data).write(tmp)
        except Exception as exc:  # the bindings raise bare RuntimeErrors
            raise MdiCompError(f"cannot write {path}: {exc}") from exc


def read_flat(path: str) -> tuple[dict[str, np.ndarray], dict]:
    """Channels ((H, W) float32) and header of a flat EXR, ours or any tool's (``oiiotool
    --flatten`` keeps a typed ``deepImageState`` that the OpenEXR bindings refuse)."""
    from .deep import read_flat_exr

    return read_flat_exr(path)
