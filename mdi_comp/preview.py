"""Look-dev previews: a pyrender beauty pass, the shadow AOVs composited over it, display PNGs.

The only module that imports pyrender (and through it PyOpenGL) and OpenColorIO, both lazily:
importing ``mdi_comp.preview`` does no GL or OCIO work, so the shadow AOV never depends on them.

* :func:`render_beauty` rasterises the camera view with pyrender (headless EGL) from the
  per-triangle ``displayColor`` and the stage's lights, without shadows. Where no GL context can
  be made it raises :class:`BeautyUnavailable` with a one-line reason, for the caller to skip the
  beauty with a warning.
* :func:`composite_preview` darkens the beauty by each light's ``shadow.<light>`` AOV, tinted by
  the light's ``inputs:shadow:color``.
* :func:`display_png` and :func:`contact_sheet` take scene-linear (ACEScg) images through the
  pinned OCIO config's default display and view to 8-bit PNGs.

Colour: everything scene-linear here is in the pinned config's ``scene_linear`` role (ACEScg in
``cg-config-v5.0.0_aces-v2.1_ocio-v2.6``). displayColor is read as linear Rec.709
(:data:`DISPLAY_COLOR_SPACE`: UsdColorSpaceAPI's fallback, and what DCCs write) and converted to
it by OCIO before shading; a stage's own ``colorSpace:name`` opinions are not read.

The beauty goes through pyrender's 8-bit framebuffer: its shader writes ``pow(c, 1/2.2)`` clamped
to [0, 1]; we render every light at :data:`HEADROOM` of its intensity, decode ``(c/255)**2.2`` and
divide by the headroom, so scene-linear values up to ``1/HEADROOM`` survive, quantised to 8 bits
in gamma 2.2 (about 1-2 % steps in the mid-tones: a preview, not a render).
"""

from __future__ import annotations

import contextlib
import math
import os
import threading
from dataclasses import dataclass

import numpy as np

from .errors import MdiCompError
from .exr import atomic_path

OCIO_CONFIG = "ocio://cg-config-v5.0.0_aces-v2.1_ocio-v2.6"
#: The colour space displayColor is read in (UsdColorSpaceAPI's fallback colorSpace:name).
DISPLAY_COLOR_SPACE = "lin_rec709_scene"

#: Lit radiance of a white surface facing a light, per light (the lights share it equally).
KEY = 1.0
#: Ambient term of the beauty, as a fraction of :data:`KEY` (times the surface colour).
AMBIENT = 0.1
#: Fraction of the intensities the beauty is rendered at, so values up to 1/HEADROOM don't clip.
HEADROOM = 0.5
#: pyrender's shader: diffuse = (1 - F0) * base * (1 - F0) / pi with F0 = 0.04 (dielectric).
_PBR_DIFFUSE = (1.0 - 0.04) ** 2 / math.pi

_GL_LOCK = threading.Lock()  # one GL context at a time per process: EGL binds them to threads


class BeautyUnavailable(Exception):
    """No GL context for the beauty pass (pyrender, PyOpenGL or EGL missing or unusable).

    ``str(exc)`` is one line saying why; the shadow AOV does not need the beauty.
    """


# --------------------------------------------------------------------------------------------
# Lazy imports


def _import_pyrender():
    """pyrender, imported headless; raises BeautyUnavailable where it cannot be."""
    # Must precede the first OpenGL import anywhere in the process: PyOpenGL picks its platform
    # once. An explicit setting (osmesa, or something unusable) is left as the user gave it.
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    if not hasattr(np, "infty"):  # pyrender 0.1.45 still says np.infty, gone in numpy 2
        np.infty = np.inf  # noqa: NPY201 - restoring the old name is the point
    try:
        import pyrender
    except Exception as exc:  # ImportError, or PyOpenGL failing to load its platform library
        raise BeautyUnavailable(f"cannot import pyrender "
                                f"(PYOPENGL_PLATFORM={os.environ.get('PYOPENGL_PLATFORM')}): "
                                f"{_one_line(exc)}") from exc
    return pyrender


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 200 else text[:197] + "..."


def _ocio():
    try:
        import PyOpenColorIO as OCIO
    except ImportError as exc:
        raise MdiCompError(f"previews need OpenColorIO (pip install opencolorio): {exc}") from exc
    return OCIO


_CONFIG = None


def ocio_config():
    """The pinned built-in OCIO config (loaded once)."""
    global _CONFIG
    if _CONFIG is None:
        OCIO = _ocio()
        try:
            _CONFIG = OCIO.Config.CreateFromFile(OCIO_CONFIG)
        except Exception as exc:
            raise MdiCompError(f"cannot load OCIO config {OCIO_CONFIG}: {exc}") from exc
    return _CONFIG


def scene_linear_name() -> str:
    """Name of the config's ``scene_linear`` role colour space (``ACEScg``)."""
    return ocio_config().getColorSpace(_ocio().ROLE_SCENE_LINEAR).getName()


def display_view() -> tuple[str, str]:
    """The config's default (display, view): ``sRGB - Display``, ``ACES 2.0 - SDR 100 nits``."""
    cfg = ocio_config()
    display = cfg.getDefaultDisplay()
    return display, cfg.getDefaultView(display)


def luminance(rgb: np.ndarray) -> np.ndarray:
    """Luminance of scene-linear ``rgb`` (..., 3) with the config's luma coefficients."""
    coefs = np.asarray(ocio_config().getDefaultLumaCoefs(), np.float32)
    return np.asarray(rgb, np.float32) @ coefs


# --------------------------------------------------------------------------------------------
# Beauty


def beauty_unavailable_reason() -> str | None:
    """None where :func:`render_beauty` can make a GL context, else the one-line reason."""
    try:
        pyrender = _import_pyrender()
        with _GL_LOCK:
            r = _offscreen(pyrender, 4, 4)
            r.delete()
    except BeautyUnavailable as exc:
        return str(exc)
    return None


def _offscreen(pyrender, width: int, height: int):
    try:
        return pyrender.OffscreenRenderer(width, height)
    except Exception as exc:  # EGL/OSMesa missing, no device, bad PYOPENGL_PLATFORM...
        raise BeautyUnavailable(f"no GL context for the beauty "
                                f"(PYOPENGL_PLATFORM={os.environ.get('PYOPENGL_PLATFORM')}): "
                                f"{_one_line(exc)}") from exc


def _pose(position, forward) -> np.ndarray:
    """Column-vector pose whose -Z points along ``forward``, at ``position``."""
    z = -np.asarray(forward, np.float64)
    z /= np.linalg.norm(z)
    up = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, np.cross(z, x), z, position
    return pose


#: Supersampling per axis: odd, so the middle sample of each pixel's block is the pixel centre.
SUPERSAMPLE = 3
#: Above this many samples (about 2K x 9) the beauty is rendered single-sampled (still exact
#: depth, edges aliased): pyrender's read-back holds several float copies of the framebuffer.
SUPERSAMPLE_MAX_SAMPLES = 40_000_000
# pyrender's shader writes pow(c, 1/2.2): the 8-bit code -> scene-linear (before HEADROOM).
_DECODE = ((np.arange(256, dtype=np.float64) / 255.0) ** 2.2).astype(np.float32)


@contextlib.contextmanager
def _single_sampled(pyrender):
    """pyrender 0.1.45 always renders into a 4x MSAA framebuffer and blits its depth with
    GL_NEAREST, which keeps one sample (an implementation-defined position, not the pixel
    centre: 0.125, 0.375 px off on Mesa). Ask for 0 samples instead, so that depth is the
    pixel centre's; we antialias by supersampling. Only pyrender.renderer's name is swapped,
    under _GL_LOCK, and restored."""
    mod = pyrender.renderer
    original = mod.glRenderbufferStorageMultisample

    def no_samples(target, samples, internalformat, width, height):
        return original(target, 0, internalformat, width, height)

    mod.glRenderbufferStorageMultisample = no_samples
    try:
        yield
    finally:
        mod.glRenderbufferStorageMultisample = original


def _render_supersampled(pyrender, pscene, w: int, h: int):
    """(RGBA uint8, depth) at ``ss`` times the size; ``ss`` is SUPERSAMPLE where the GL limits
    allow it, else 1. Call under _GL_LOCK."""
    r = _offscreen(pyrender, 4, 4)
    try:
        try:
            from OpenGL import GL

            limit = int(min(GL.glGetIntegerv(GL.GL_MAX_RENDERBUFFER_SIZE),
                            *np.ravel(GL.glGetIntegerv(GL.GL_MAX_VIEWPORT_DIMS))))
            ss = SUPERSAMPLE
            if ss * max(w, h) > limit or ss * ss * w * h > SUPERSAMPLE_MAX_SAMPLES:
                ss = 1
            if max(w, h) > limit:
                raise BeautyUnavailable(f"{w}x{h} is over this GL's limit of {limit} pixels")
            r.viewport_width, r.viewport_height = w * ss, h * ss
            with _single_sampled(pyrender):
                color, depth = r.render(pscene, flags=pyrender.RenderFlags.RGBA)
        except BeautyUnavailable:
            raise
        except Exception as exc:  # GL errors surface as assorted exception types
            raise BeautyUnavailable(f"pyrender failed to render the beauty: "
                                    f"{_one_line(exc)}") from exc
    finally:
        r.delete()
    return color, depth, ss


def _resolve(color: np.ndarray, depth: np.ndarray, ss: int, band: int = 64):
    """Box-filter ``ss`` x ``ss`` blocks in linear light; depth from each block's middle."""
    hs, ws = depth.shape
    h, w = hs // ss, ws // ss
    rgb = np.empty((h, w, 3), np.float32)
    alpha = np.empty((h, w), np.float32)
    for y0 in range(0, h, band):  # in bands: 9 float samples a pixel add up at 4K
        y1 = min(h, y0 + band)
        c = color[y0 * ss:y1 * ss]
        lin = _DECODE[c[..., :3]].reshape(y1 - y0, ss, w, ss, 3)
        rgb[y0:y1] = lin.mean(axis=(1, 3)) / HEADROOM
        a = c[..., 3].astype(np.float32).reshape(y1 - y0, ss, w, ss)
        alpha[y0:y1] = a.mean(axis=(1, 3)) / 255.0
    mid = ss // 2
    return rgb, alpha, np.ascontiguousarray(depth[mid::ss, mid::ss], dtype=np.float32)


@dataclass(frozen=True)
class _LightSpec:
    """How the beauty lights the scene with one stage light (shared by the beauty and
    :func:`light_shares`). ``kind``: directional, point or spot (90 degree cone: pyrender's
    falloff is then cos^2 of the angle off -Z); ``scale``: radiance factor of a white surface
    facing the light, times d^2 for the local ones (so KEY/len(lights) at the scene's centre)."""

    name: str
    kind: str
    position: np.ndarray
    forward: np.ndarray
    scale: float


def _light_specs(scene) -> list[_LightSpec]:
    """DistantLight -> directional along the light's -Z; Rect/Disk -> spot down -Z; Sphere ->
    point. Intensities are fixed (the stage's are not read): every light gives a white surface
    facing it KEY/len(lights); local lights reach that at the centre of the scene's bounds."""
    lights = list(scene.lights)
    per = KEY / max(len(lights), 1)
    lo, hi = scene.bounds if scene.triangles.shape[0] else (np.zeros(3), np.zeros(3))
    center = 0.5 * (lo + hi)
    out = []
    for lt in lights:
        m = np.asarray(lt.light_to_world, np.float64)
        pos = m[3, :3].copy()
        fwd = -m[2, :3]
        if lt.kind == "sphere" and np.linalg.norm(center - pos) > 0:
            fwd = center - pos  # points emit all round; the pose only needs some direction
        norm = np.linalg.norm(fwd)
        fwd = fwd / norm if norm > 0 else np.array([0.0, -1.0, 0.0])
        if lt.kind == "distant":
            out.append(_LightSpec(lt.name, "directional", pos, fwd, per))
            continue
        d2 = max(float(np.sum((center - pos) ** 2)), 1e-6)
        out.append(_LightSpec(lt.name, "point" if lt.kind == "sphere" else "spot", pos, fwd,
                              per * d2))
    return out


def _light_nodes(pyrender, scene) -> list:
    """(pyrender light, pose) pairs of :func:`_light_specs`, at HEADROOM of their intensity."""
    out = []
    for spec in _light_specs(scene):
        intensity = HEADROOM * spec.scale / _PBR_DIFFUSE  # the shader's diffuse factor undone
        if spec.kind == "directional":
            light = pyrender.DirectionalLight(color=np.ones(3), intensity=intensity)
        elif spec.kind == "point":
            light = pyrender.PointLight(color=np.ones(3), intensity=intensity)
        else:
            light = pyrender.SpotLight(color=np.ones(3), intensity=intensity,
                                       innerConeAngle=0.0, outerConeAngle=math.pi / 2)
        out.append((light, _pose(spec.position, spec.forward)))
    return out


def light_shares(scene, fragments) -> dict[str, np.ndarray]:
    """Per light, the (H, W) share of the beauty's diffuse light it gives each pixel.

    The beauty's diffuse model evaluated at the camera fragments (their camera-facing normals,
    as the beauty's): a light's direct term is ``scale * falloff * max(n.l, 0)``, the ambient
    ``KEY * AMBIENT``; the surface colour cancels. Coverage-weighted over each pixel's
    fragments, 0 where there is none. A surface facing away from a light gets 0 for it: the
    beauty has no light of it to take away, so :func:`composite_preview` leaves it as it is.
    """
    specs = _light_specs(scene)
    valid = fragments.valid
    h, w = valid.shape[:2]
    pix = np.broadcast_to(np.arange(h * w).reshape(h, w, 1), valid.shape)[valid]
    p = fragments.position[valid].astype(np.float64)  # (M, 3): only the slots in use
    n = fragments.normal[valid].astype(np.float64)
    cov = fragments.coverage[valid].astype(np.float64)
    direct = []
    for spec in specs:
        if spec.kind == "directional":
            nl = n @ -spec.forward
            fall = 1.0
        else:
            d = spec.position - p
            dist = np.maximum(np.sqrt(np.einsum("ij,ij->i", d, d)), 1e-6)
            lvec = d / dist[:, None]
            nl = np.einsum("ij,ij->i", n, lvec)
            fall = 1.0 / (dist * dist)
            if spec.kind == "spot":
                fall = fall * np.clip(lvec @ -spec.forward, 0.0, 1.0) ** 2
        direct.append(spec.scale * fall * np.clip(nl, 0.0, 1.0))
    total = KEY * AMBIENT + sum(direct, np.zeros(len(p)))
    csum = np.bincount(pix, weights=cov, minlength=h * w)
    safe = np.where(csum > 0, csum, 1.0)
    out = {}
    for spec, dl in zip(specs, direct, strict=True):
        share = np.bincount(pix, weights=dl / total * cov, minlength=h * w) / safe
        out[spec.name] = share.reshape(h, w).astype(np.float32)
    return out


def _mesh(pyrender, scene, view):
    """One flat-shaded primitive: three vertices a triangle, normals facing the camera (the
    camera pass's convention), displayColor as a linear per-vertex colour."""
    tris = np.asarray(scene.triangles, np.float64).reshape(-1, 3, 3)
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    c2w = np.asarray(view.camera_to_world, np.float64)
    if view.orthographic:
        toward = np.broadcast_to(c2w[2, :3], n.shape)  # the camera's +Z, back toward it
    else:
        toward = c2w[3, :3] - tris.mean(axis=1)
    n = np.where(length > 0, n / np.where(length > 0, length, 1.0), toward)
    n *= np.where(np.sum(n * toward, axis=1) < 0, -1.0, 1.0)[:, None]
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    t = tris.shape[0]
    colors = np.ones((t, 4), np.float32)
    colors[:, :3] = np.clip(display_color_to_scene_linear(scene.colors), 0.0, None)
    material = pyrender.MetallicRoughnessMaterial(baseColorFactor=[1.0, 1.0, 1.0, 1.0],
                                                  metallicFactor=0.0, roughnessFactor=1.0,
                                                  doubleSided=True)
    prim = pyrender.Primitive(
        positions=tris.reshape(-1, 3).astype(np.float32),
        normals=np.repeat(n, 3, axis=0).astype(np.float32),
        color_0=np.repeat(colors, 3, axis=0), material=material, mode=pyrender.GLTF.TRIANGLES)
    return pyrender.Mesh([prim])


def _camera(pyrender, view):
    """A pyrender camera whose projection is exactly ``View.gl_projection`` (pixel centres at
    +0.5, row 0 at the top once pyrender flips the read-back), so both renderers see the same
    pixels."""

    class ViewCamera(pyrender.camera.Camera):
        def __init__(self, projection, znear, zfar):
            super().__init__(znear=znear, zfar=zfar)
            self._projection = projection

        def get_projection_matrix(self, width=None, height=None):
            return self._projection

    return ViewCamera(np.asarray(view.gl_projection(), np.float64).T, view.near, view.far)


def render_beauty(scene, view, path: str | None = None,
                  framing=None) -> tuple[np.ndarray, np.ndarray | None]:
    """Beauty pass of ``view`` with pyrender: displayColor lit by the scene's lights, no shadows.

    Parameters
    ----------
    scene : Scene
        Triangles, colours and lights (see :mod:`mdi_comp.scene`).
    view : View
        The camera bound to the image size (``FrameResult.view``).
    path : str, optional
        Where to write the beauty as a scene-linear float EXR (R, G, B, A; premultiplied over a
        black background) whose header names its colour space (``colorSpace``,
        ``oiio:ColorSpace``, ``colorInteropID``) and holds ``worldToCamera``/``worldToNDC``.
    framing : mdi_comp.exr.Framing, optional
        The beauty's windows and standard attributes (a crop's place in the frame, the pixel
        aspect ratio), as the AOV's.

    Returns
    -------
    rgb : numpy.ndarray
        (H, W, 3) float32 scene-linear, premultiplied by the beauty's coverage (0 background).
    depth : numpy.ndarray or None
        (H, W) float32 eye depth along the view axis (the camera pass's ``depth``), 0 where
        nothing was hit.

    Raises
    ------
    BeautyUnavailable
        pyrender or a GL context cannot be had, or GL failed while rendering.
    """
    pyrender = _import_pyrender()
    w, h = int(view.width), int(view.height)
    if scene.triangles.shape[0] == 0:
        rgb, alpha, depth = (np.zeros((h, w, 3), np.float32), np.zeros((h, w), np.float32),
                             np.zeros((h, w), np.float32))
    else:
        pscene = pyrender.Scene(bg_color=[0.0, 0.0, 0.0, 0.0],
                                ambient_light=np.full(3, HEADROOM * KEY * AMBIENT))
        pscene.add(_mesh(pyrender, scene, view))
        for light, pose in _light_nodes(pyrender, scene):
            pscene.add(light, pose=pose)
        cam = _camera(pyrender, view)
        pscene.add(cam, pose=np.asarray(view.camera_to_world, np.float64).T)
        with _GL_LOCK:
            color, sdepth, ss = _render_supersampled(pyrender, pscene, w, h)
        rgb, alpha, depth = _resolve(color, sdepth, ss)
        if view.orthographic:  # pyrender linearises as if perspective: undo that, redo ortho
            n_, f_ = float(view.near), float(view.far)
            hit = depth > 0
            ndc = (f_ + n_ - 2.0 * n_ * f_ / np.where(hit, depth, 1.0)) / (f_ - n_)
            depth = np.where(hit, 0.5 * (ndc * (f_ - n_) + f_ + n_), 0.0).astype(np.float32)
    if path:
        write_beauty(path, rgb, alpha, view, framing=framing)
    return rgb, depth


def write_beauty(path: str, rgb: np.ndarray, alpha: np.ndarray | None, view,
                 attributes: dict | None = None, framing=None) -> None:
    """Scene-linear float EXR of ``rgb`` (and ``A``) naming its colour space, written atomically."""
    from .exr import write_flat_aov

    name = scene_linear_name()
    cs = ocio_config().getColorSpace(name)
    attrs = {"colorSpace": name, "oiio:ColorSpace": name, "ocio:config": OCIO_CONFIG}
    interop = cs.getInteropID() if hasattr(cs, "getInteropID") else ""
    if interop:
        attrs["colorInteropID"] = interop  # OpenEXR 3.4+'s standard attribute (lin_ap1_scene)
    attrs.update(attributes or {})
    channels = {"R": rgb[..., 0], "G": rgb[..., 1], "B": rgb[..., 2]}
    if alpha is not None:
        channels["A"] = alpha
    write_flat_aov(path, channels, view.exr_world_to_camera(), view.exr_world_to_ndc(), attrs,
                   framing)


# --------------------------------------------------------------------------------------------
# Composite


def default_weight(count: int) -> float:
    """A light's share of the beauty where nothing better is known: each of ``count`` lights
    gives a surface facing it KEY/count over an ambient of KEY*AMBIENT, so one light's full
    shadow takes away ``1 / (1 + AMBIENT) / count`` (0.91 for one light: a fully shadowed
    surface keeps the ambient, ~9 % of its lit luminance; 0.45 each for two lights)."""
    return 1.0 / (1.0 + AMBIENT) / max(int(count), 1)


def composite_preview(beauty_rgb: np.ndarray, alpha: np.ndarray, shadows: dict,
                      colors: dict | None = None, weights: dict | None = None) -> np.ndarray:
    """The beauty darkened by each light's shadow AOV, tinted by the light's shadow colour.

    Per light, ``s = shadow / alpha`` (un-premultiplied, 0 where alpha is 0, clipped to [0, 1])
    and ``rgb *= 1 - s * weight * (1 - shadow_color)``: a fully shadowed pixel of a light with
    weight 1 becomes ``rgb * shadow_color``; alpha-0 pixels are unchanged.

    Parameters
    ----------
    beauty_rgb : numpy.ndarray
        (H, W, 3) scene-linear beauty.
    alpha : numpy.ndarray
        (H, W) the AOV's ``A``.
    shadows : dict
        Light name -> (H, W) ``shadow.<light>``, premultiplied by ``alpha``.
    colors : dict, optional
        Light name -> (r, g, b) ``inputs:shadow:color`` (``Light.shadow_color``); black if absent.
    weights : dict, optional
        Light name -> the light's share of the pixel's light: a float or an (H, W) array
        (:func:`light_shares`). Names not given (and ``weights=None``) get
        :func:`default_weight` of ``len(shadows)``.

    Returns
    -------
    numpy.ndarray
        (H, W, 3) float32 scene-linear.
    """
    rgb = np.array(beauty_rgb, np.float32, copy=True)
    a = np.asarray(alpha, np.float32)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or a.shape != rgb.shape[:2]:
        raise MdiCompError(f"composite_preview: beauty {rgb.shape} and alpha {a.shape} must be "
                           f"(H, W, 3) and (H, W)")
    colors = colors or {}
    weights = weights or {}
    w_default = default_weight(len(shadows))
    covered = a > 1e-6
    safe_a = np.where(covered, a, 1.0)
    for name, shadow in shadows.items():
        s = np.asarray(shadow, np.float32)
        if s.shape != a.shape:
            raise MdiCompError(f"composite_preview: shadow.{name} is {s.shape}, alpha {a.shape}")
        s = np.where(covered, np.clip(s / safe_a, 0.0, 1.0), 0.0)
        weight = np.asarray(weights.get(name, w_default), np.float32)
        if weight.ndim and weight.shape != a.shape:
            raise MdiCompError(f"composite_preview: weight of {name} is {weight.shape}, "
                               f"alpha {a.shape}")
        tint = 1.0 - np.asarray(colors.get(name, (0.0, 0.0, 0.0)), np.float32).reshape(3)
        rgb *= 1.0 - (s * np.clip(weight, 0.0, 1.0))[..., None] * tint
    return rgb


def composite_result(result, beauty_rgb: np.ndarray, weights: dict | None = None) -> np.ndarray:
    """:func:`composite_preview` of a ``pipeline.FrameResult``'s lights over ``beauty_rgb``,
    weighted by default by each light's per-pixel :func:`light_shares` (every scene light
    counts in the beauty, shadowed or not)."""
    if weights is None:
        weights = light_shares(result.scene, result.fragments)
    shadows = {lr.light.name: lr.flat for lr in result.lights}
    colors = {lr.light.name: tuple(lr.light.shadow_color) for lr in result.lights}
    return composite_preview(beauty_rgb, result.alpha, shadows, colors, weights)


# --------------------------------------------------------------------------------------------
# Display


def display_color_to_scene_linear(colors: np.ndarray) -> np.ndarray:
    """(N, 3) displayColor values (linear Rec.709) in the config's scene_linear (ACEScg)."""
    OCIO = _ocio()
    proc = ocio_config().getProcessor(DISPLAY_COLOR_SPACE, OCIO.ROLE_SCENE_LINEAR)
    a = np.array(colors, dtype=np.float32, order="C", copy=True).reshape(-1, 1, 3)
    if a.size:
        proc.getDefaultCPUProcessor().applyRGB(a)  # in place, C-contiguous float32
    return a.reshape(-1, 3)


def to_display(rgb_linear: np.ndarray) -> np.ndarray:
    """Scene-linear (H, W, 3) through the config's default display/view: float in [0, 1]."""
    OCIO = _ocio()
    cfg = ocio_config()
    display, view = display_view()
    proc = cfg.getProcessor(OCIO.ROLE_SCENE_LINEAR, display, view,
                            OCIO.TRANSFORM_DIR_FORWARD).getDefaultCPUProcessor()
    a = np.array(rgb_linear, dtype=np.float32, order="C", copy=True)
    if a.ndim != 3 or a.shape[2] != 3:
        raise MdiCompError(f"display transform: image {a.shape} must be (H, W, 3)")
    a = np.nan_to_num(a, nan=0.0, posinf=65504.0, neginf=0.0)
    proc.applyRGB(a)  # in place, C-contiguous float32
    return np.clip(a, 0.0, 1.0)


def quantize(display: np.ndarray) -> np.ndarray:
    """Display-referred floats in [0, 1] (or uint8, passed through) to uint8."""
    a = np.asarray(display)
    if a.dtype == np.uint8:
        return a
    return (np.clip(np.nan_to_num(a.astype(np.float32)), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def write_png(path: str, image: np.ndarray) -> None:
    """Write an (H, W, 3|4) uint8 image as PNG, atomically (the format named, not guessed from
    the temporary name)."""
    import OpenImageIO as oiio

    img = np.ascontiguousarray(quantize(image))
    if img.ndim == 2:
        img = img[..., None]
    h, w, c = img.shape
    with atomic_path(path) as tmp:
        out = oiio.ImageOutput.create("png")
        if out is None:
            raise MdiCompError(f"cannot write {path}: OpenImageIO has no PNG writer "
                               f"({oiio.geterror()})")
        spec = oiio.ImageSpec(w, h, c, oiio.UINT8)
        spec.attribute("oiio:ColorSpace", "srgb_rec709_display")
        if not out.open(tmp, spec) or not out.write_image(img) or not out.close():
            raise MdiCompError(f"cannot write {path}: {out.geterror() or oiio.geterror()}")


def display_png(rgb_linear: np.ndarray, path: str) -> np.ndarray:
    """Scene-linear ``rgb_linear`` through the default display and view to an 8-bit PNG.

    Returns the (H, W, 3) uint8 pixels written.
    """
    img = quantize(to_display(rgb_linear))
    write_png(path, img)
    return img


def read_png(path: str) -> np.ndarray:
    """An 8-bit image file as (H, W, C) uint8."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise MdiCompError(f"{path}: cannot read image: {oiio.geterror()}")
    try:
        pixels = inp.read_image(format=oiio.UINT8)
    finally:
        inp.close()
    if pixels is None:
        raise MdiCompError(f"{path}: cannot read image pixels")
    return np.asarray(pixels, np.uint8)


def contact_sheet(images: list, path: str, columns: int | None = None,
                  labels: list | None = None, gap: int = 4) -> np.ndarray:
    """A grid of images (uint8, display-referred floats in [0, 1], or PNG paths) as one PNG.

    ``columns`` defaults to ceil(sqrt(n)); cells are the largest image's size, images centred
    on dark grey; ``labels`` (one string per image, e.g. frame numbers) are written in each
    cell's top-left corner. Returns the sheet's uint8 pixels.
    """
    if not images:
        raise MdiCompError(f"contact sheet {path}: no images")
    if labels is not None and len(labels) != len(images):
        raise MdiCompError(f"contact sheet {path}: {len(labels)} labels for {len(images)} images")
    tiles = []
    for im in images:
        a = read_png(im) if isinstance(im, (str, os.PathLike)) else quantize(im)
        if a.ndim == 2:
            a = a[..., None]
        a = a[..., :3] if a.shape[2] >= 3 else np.repeat(a[..., :1], 3, axis=2)
        tiles.append(a)
    n = len(tiles)
    cols = int(columns) if columns else math.ceil(math.sqrt(n))
    cols = max(1, min(cols, n))
    rows = math.ceil(n / cols)
    ch = max(t.shape[0] for t in tiles)
    cw = max(t.shape[1] for t in tiles)
    sheet = np.full((rows * ch + (rows + 1) * gap, cols * cw + (cols + 1) * gap, 3), 32, np.uint8)
    for i, t in enumerate(tiles):
        r, c = divmod(i, cols)
        y0 = gap + r * (ch + gap) + (ch - t.shape[0]) // 2
        x0 = gap + c * (cw + gap) + (cw - t.shape[1]) // 2
        sheet[y0:y0 + t.shape[0], x0:x0 + t.shape[1]] = t
    if labels is not None:
        sheet = _draw_labels(sheet, labels, cols, ch, cw, gap)
    write_png(path, sheet)
    return sheet


def _draw_labels(sheet: np.ndarray, labels: list, cols: int, ch: int, cw: int,
                 gap: int) -> np.ndarray:
    """Labels in white on a dark box at each cell's top-left (OIIO's built-in font); the sheet
    unchanged where OIIO cannot render text."""
    import OpenImageIO as oiio

    size = int(max(10, min(24, ch // 8)))
    buf = oiio.ImageBuf(np.ascontiguousarray(sheet.astype(np.float32) / 255.0))
    for i, text in enumerate(labels):
        if text is None or str(text) == "":
            continue
        r, c = divmod(i, cols)
        x0, y0 = gap + c * (cw + gap), gap + r * (ch + gap)
        text = str(text)
        box = oiio.ROI(x0, min(x0 + int(0.62 * size * len(text)) + 6, x0 + cw), y0,
                       min(y0 + size + 4, y0 + ch), 0, 1, 0, 3)
        oiio.ImageBufAlgo.fill(buf, (0.0, 0.0, 0.0), box)
        if not oiio.ImageBufAlgo.render_text(buf, x0 + 3, y0 + size, text, size,
                                             textcolor=(1.0, 1.0, 1.0)):
            return sheet
    return quantize(np.asarray(buf.get_pixels(oiio.FLOAT)).reshape(sheet.shape))


# --------------------------------------------------------------------------------------------
# One frame


def write_frame_previews(result, beauty: str | None = None, preview: str | None = None,
                         weights: dict | None = None,
                         framing=None) -> tuple[list[str], list[str]]:
    """The beauty EXR (with ``framing``, as :func:`render_beauty`) and/or the composited
    preview PNG of one rendered frame.

    For the CLI, after the shadow AOV is written: a missing GL context is a warning, never an
    error. Returns (paths written, warnings).
    """
    if not beauty and not preview:
        return [], []
    try:
        rgb, _ = render_beauty(result.scene, result.view, beauty, framing)
    except BeautyUnavailable as exc:
        return [], [f"beauty and preview skipped: {exc}"]
    paths = [beauty] if beauty else []
    if preview:
        display_png(composite_result(result, rgb, weights), preview)
        paths.append(preview)
    return paths, []
