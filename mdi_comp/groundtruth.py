"""Reference soft shadows: distributed ray tracing against the real triangles with Embree.

This is the ground truth the product's soft-shadow AOV is measured against. Every pixel is
covered by ``subpixel`` x ``subpixel`` stratified primary rays (through :meth:`View.pixel_rays`,
the one pixel-to-ray mapping), and from every primary hit ``spp`` stratified shadow rays go to
points on the light's true shape. A pixel's shadow is the mean occluded fraction over its primary
rays, with misses counting 0 (premultiplied by coverage).

Light sampling (``u`` is a jittered stratified point of the unit square):

``distant``
    Directions uniform by solid angle inside the cone of half-angle ``angle / 2`` around the
    light's world +Z (the light emits along its -Z); rays are unbounded.
``rect`` / ``disk``
    Points uniform by area on the ``width`` x ``height`` rectangle / ``radius`` disk in the light's
    local XY plane, mapped by ``light_to_world`` (its scale scales the shape). They emit only
    toward local -Z: a receiver on the +Z side (or in the plane) gets shadow 1.
``sphere``
    Directions uniform by solid angle inside the cone the sphere subtends from the receiver, each
    ray ending on the sphere's near surface. The radius is scaled by the mean length of the
    transform's axes; ``treat_as_point`` makes it 0. A receiver inside the sphere gets 0.

Shadow rays start at the primary hit (rebuilt from its barycentrics) pushed along the geometric
normal that faces the camera, by :data:`OFFSET_SCALE` times the scene's bounds diagonal; so a
surface seen from the side away from the light shadows itself. Primary rays see what the camera
pass sees up to its far clipping plane (a nearest hit beyond it is no hit); the near plane is
not applied.

Random numbers come from one :class:`numpy.random.Generator` per image row, seeded with
``(seed, row)``, so a row's values do not depend on ``rows``, on how the work is chunked or on
how many worker processes trace it.

``embreex`` is an optional dependency: it is imported only when tracing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .camera import View
from .scene import Light, Scene, transform_points

#: Default number of shadow rays traced per Embree call (bounds memory to a few hundred MB).
CHUNK_RAYS = 1 << 21
#: Most primary sub-rays handled at once (their hit records are float64).
PRIMARY_RAYS = 1 << 18
#: Shadow-ray origin offset along the normal, relative to the scene's bounding-box diagonal
#: (hit points are rebuilt from barycentrics, so they lie on their triangle's plane). Small:
#: a ray leaving a facet just past a curved surface's terminator must meet the facet's own
#: plane within the facet (at 1e-5 of a 57-unit scene, rays half a degree below a 0.03-unit
#: facet escaped: a lit line along a tessellated sphere's terminator).
OFFSET_SCALE = 1.0e-6
#: Minimum offset in float32 ulps of the hit position's largest coordinate: rounding the origin
#: to float32 moves it by at most sqrt(3) / 2 such ulps, so it stays on the normal's side.
OFFSET_ULPS = 2
#: Relative shortening of bounded shadow rays, so the light's own surface never counts.
TFAR_SHRINK = 1.0e-4
#: A pixel is interior when max/min hit distance is below this ...
INTERIOR_DEPTH_RATIO = 1.02
#: ... and every pair of (camera-facing) hit normals has at least this dot product.
INTERIOR_NORMAL_DOT = 0.95

_EMBREEX_MESSAGE = (
    "mdi_comp.groundtruth needs the optional dependency 'embreex' (Embree 4 bindings); "
    "install it with `pip install embreex`."
)


# --------------------------------------------------------------------------------------------
# Embree
# --------------------------------------------------------------------------------------------


def _import_embreex():
    """Import embreex lazily.

    Returns
    -------
    tuple
        ``(EmbreeScene, TriangleMesh)`` classes.

    Raises
    ------
    ImportError
        With an explanation when embreex is not installed.
    """
    try:
        from embreex.mesh_construction import TriangleMesh
        from embreex.rtcore_scene import EmbreeScene
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(_EMBREEX_MESSAGE) from exc
    return EmbreeScene, TriangleMesh


class _Tracer:
    """An Embree scene over ``(T, 3, 3)`` triangles with their unit geometric normals.

    Parameters
    ----------
    triangles : numpy.ndarray
        ``(T, 3, 3)`` world-space vertex positions, T > 0.
    """

    def __init__(self, triangles: np.ndarray):
        embree_scene, triangle_mesh = _import_embreex()
        tris = np.ascontiguousarray(triangles, dtype=np.float32).reshape(-1, 3, 3)
        self.scene = embree_scene(robust=True)
        self._mesh = triangle_mesh(self.scene, tris)  # keep the geometry alive with the scene
        self.triangles = tris
        t64 = tris.astype(np.float64)
        n = np.cross(t64[:, 1] - t64[:, 0], t64[:, 2] - t64[:, 0])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        self.normals = np.divide(n, length, out=np.zeros_like(n), where=length > 0)

    def intersect(self, origins: np.ndarray,
                  dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closest hits of ``(N, 3)`` rays.

        Returns
        -------
        t : numpy.ndarray
            ``(N,)`` float64 hit distances, 0 on a miss.
        prim : numpy.ndarray
            ``(N,)`` int32 triangle index, -1 on a miss.
        position : numpy.ndarray
            ``(N, 3)`` float64 hit points from the barycentrics (on the triangle's plane, however
            far the ray came from), 0 on a miss.
        """
        res = self.scene.run(_f32(origins), _f32(dirs), output=1)
        prim = np.asarray(res["primID"])
        mask = prim >= 0
        t = np.where(mask, res["tfar"], 0.0)
        tri = self.triangles[np.maximum(prim, 0)].astype(np.float64)
        uv = np.stack([res["u"], res["v"]], axis=1).astype(np.float64)
        position = tri[:, 0] + np.einsum("nk,nki->ni", uv, tri[:, 1:] - tri[:, :1])
        return t, prim, position * mask[:, None]

    def occluded(self, origins: np.ndarray, dirs: np.ndarray,
                 tmax: np.ndarray | None) -> np.ndarray:
        """Any-hit test of ``(N, 3)`` rays on ``[0, tmax]`` (unbounded when ``tmax`` is None).

        Returns
        -------
        numpy.ndarray
            ``(N,)`` bool, True where something blocks the ray.
        """
        dists = None if tmax is None else _f32(tmax)
        res = self.scene.run(_f32(origins), _f32(dirs), query="OCCLUDED", dists=dists)
        return np.asarray(res) != -1


def _f32(a: np.ndarray) -> np.ndarray:
    """C-contiguous float32 copy (or view) of ``a``, as Embree wants it."""
    return np.ascontiguousarray(a, dtype=np.float32)


# --------------------------------------------------------------------------------------------
# Sampling helpers
# --------------------------------------------------------------------------------------------


def _strata(spp: int) -> tuple[np.ndarray, np.ndarray]:
    """Stratum corners and sizes of an ``nx`` x ``ny`` grid with ``nx * ny == spp``.

    ``nx`` is the largest divisor of ``spp`` not above its square root (``sqrt(spp)`` squared
    for square ``spp``).

    Returns
    -------
    corner : numpy.ndarray
        ``(2, spp)`` float32 stratum lower corners in units of strata.
    size : numpy.ndarray
        ``(2, 1)`` float32 stratum size ``(1 / nx, 1 / ny)``.
    """
    nx = next(d for d in range(int(np.sqrt(spp)), 0, -1) if spp % d == 0)
    ny = spp // nx
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    corner = np.stack([ix.ravel(), iy.ravel()]).astype(np.float32)
    return corner, np.array([[1.0 / nx], [1.0 / ny]], np.float32)


def _concentric_disk(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shirley-Chiu map of unit-square points to the unit disk, area preserving.

    Branch-free (the octant choice is a 0/1 factor) and in place where possible: this runs on
    every shadow ray.

    Parameters
    ----------
    u, v : numpy.ndarray
        ``(N,)`` float32 coordinates in [0, 1].

    Returns
    -------
    x, y : numpy.ndarray
        ``(N,)`` float32 disk coordinates.
    """
    f32 = np.float32
    a = u * f32(2)
    a -= f32(1)
    b = v * f32(2)
    b -= f32(1)
    m = np.greater(np.abs(a), np.abs(b)).astype(np.float32)  # 1: radius a, angle from b / a
    d = a - b
    d *= m
    r = b + d  # m ? a : b
    a -= d  # m ? b : a
    a *= r
    b = r * r
    np.maximum(b, f32(1e-30), out=b)
    a /= b  # (m ? b / a : a / b), 0 at the centre
    b = m * f32(np.pi / 2)
    b -= f32(np.pi / 4)
    a *= b  # m ? pi/4 * b/a : -pi/4 * a/b
    m -= f32(1)
    m *= f32(-np.pi / 2)
    a += m  # ... + (m ? 0 : pi/2)
    x = np.cos(a)
    x *= r
    np.sin(a, out=a)
    a *= r
    return x, a


def _cone_local(u: tuple[np.ndarray, np.ndarray],
                one_minus_cos) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit directions uniform by solid angle in a cone around local +Z.

    The concentric disk point's squared radius is the fraction of the cap's solid angle inside
    the sample, so ``cos(theta) = 1 - r^2 (1 - cos(half_angle))`` and the disk point is scaled
    by ``sin(theta) / r``.

    Parameters
    ----------
    u : tuple of numpy.ndarray
        Two ``(N,)`` float32 coordinates of points of the unit square.
    one_minus_cos : float or numpy.ndarray
        ``1 - cos(half_angle)``, scalar or ``(N,)``.

    Returns
    -------
    x, y, z : numpy.ndarray
        ``(N,)`` float32 components of the local directions.
    """
    x, y = _concentric_disk(*u)
    k = np.asarray(one_minus_cos, dtype=np.float32)
    sk = x * x
    sk += y * y
    sk *= k
    z = np.float32(1) - sk
    np.subtract(np.float32(2), sk, out=sk)
    sk *= k
    np.maximum(sk, np.float32(0), out=sk)
    np.sqrt(sk, out=sk)  # sin(theta) / r, finite as r -> 0
    x *= sk
    y *= sk
    return x, y, z


def _combine(n: int, spp: int, terms) -> np.ndarray:
    """``sum_k c_k v_k`` as ``(n * spp, 3)`` float32, without BLAS or 3-D temporaries.

    (A BLAS ``(N, 3) @ (3, 3)`` is fast alone but can stall badly when its threads compete for
    the cores; these column-wise ufuncs do not.)

    Parameters
    ----------
    n, spp : int
        Receivers and samples per receiver.
    terms : iterable of (c, v)
        ``c``: ``(n * spp,)`` float32 coefficients, or None for 1. ``v``: a ``(3,)`` vector or
        ``(n, 3)`` per-receiver vectors.
    """
    out = np.empty((n, spp, 3), np.float32)
    terms = [(c, np.asarray(v, np.float32)) for c, v in terms]
    for j in range(3):
        col = out[:, :, j]
        for i, (c, v) in enumerate(terms):
            vj = v[j] if v.ndim == 1 else v[:, j, None]
            term = vj if c is None else c.reshape(n, spp) * vj
            if i == 0:
                col[...] = term
            else:
                col += term
    return out.reshape(-1, 3)


def _onb(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing unit vectors ``w`` ``(N, 3)`` to right-handed bases.

    Uses the branchless construction of Duff et al. (2017).
    """
    sign = np.where(w[:, 2] >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + w[:, 2])
    b = w[:, 0] * w[:, 1] * a
    x = np.stack([1.0 + sign * w[:, 0] ** 2 * a, sign * b, -sign * w[:, 0]], axis=1)
    y = np.stack([b, sign + w[:, 1] ** 2 * a, -w[:, 1]], axis=1)
    return x, y


# --------------------------------------------------------------------------------------------
# Lights
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _LightShape:
    """A light's world-space geometry, as the samplers need it."""

    kind: str
    matrix: np.ndarray  # (4, 4) light_to_world
    centre: np.ndarray  # (3,) world position of the local origin
    frame: np.ndarray  # (3, 3) orthonormal rows x, y, z; z = world direction of local +Z
    one_minus_cos: float  # distant: 1 - cos(angle / 2)
    radius: float  # sphere: world radius; disk: local radius
    width: float
    height: float


def _light_shape(light: Light) -> _LightShape:
    """World-space geometry of ``light``.

    Raises
    ------
    ValueError
        For an unknown light kind or a degenerate transform.
    """
    if light.kind not in _SAMPLERS:
        raise ValueError(f"unknown light kind {light.kind!r} for {light.path}")
    m = np.asarray(light.light_to_world, dtype=np.float64).reshape(4, 4)
    axes = m[:3, :3]
    z_len = np.linalg.norm(axes[2])
    if z_len == 0.0:
        raise ValueError(f"light {light.path} has a degenerate transform")
    z = axes[2] / z_len
    x = axes[0] - np.dot(axes[0], z) * z
    if np.linalg.norm(x) < 1e-12:
        x = _onb(z[None])[0][0]
    x /= np.linalg.norm(x)
    frame = np.stack([x, np.cross(z, x), z])
    half = 0.5 * np.radians(float(light.angle))
    radius = float(light.radius)
    if light.kind == "sphere":
        scale = float(np.linalg.norm(axes, axis=1).mean())
        radius = 0.0 if light.treat_as_point else radius * scale
    return _LightShape(light.kind, m, m[3, :3].copy(), frame, 2.0 * np.sin(0.5 * half) ** 2,
                       abs(radius), float(light.width), float(light.height))


def _fixed_shadow(shape: _LightShape, points: np.ndarray) -> np.ndarray:
    """Shadow of receivers that need no rays: NaN where rays must be traced.

    Rect and disk lights emit toward local -Z only: receivers on (or in the plane of) their +Z
    side get 1. Receivers inside a sphere light get 0.

    Parameters
    ----------
    points : numpy.ndarray
        ``(N, 3)`` receiver positions (on the surface, before the offset).
    """
    fixed = np.full(len(points), np.nan)
    if shape.kind in ("rect", "disk"):
        fixed[(points - shape.centre) @ shape.frame[2] >= 0.0] = 1.0
    elif shape.kind == "sphere" and shape.radius > 0.0:
        fixed[np.linalg.norm(points - shape.centre, axis=1) <= shape.radius] = 0.0
    return fixed


class _ShadowRays(NamedTuple):
    """Shadow rays of N receivers x S samples, flattened receiver-major."""

    dirs: np.ndarray  # (N * S, 3) float32 unit directions
    tmax: np.ndarray | None  # (N * S,) float32 ray lengths, None for unbounded rays


def _sample_distant(shape: _LightShape, origins: np.ndarray, u: tuple) -> _ShadowRays:
    """Directions in the light's cone around its world +Z.

    Parameters
    ----------
    shape : _LightShape
    origins : numpy.ndarray
        ``(N, 3)`` float64 ray origins.
    u : tuple of numpy.ndarray
        Two ``(N * S,)`` float32 coordinates of stratified points of the unit square.
    """
    n = len(origins)
    local = _cone_local(u, shape.one_minus_cos)
    dirs = _combine(n, len(u[0]) // n, zip(local, shape.frame, strict=True))
    return _ShadowRays(dirs, None)


def _rays_to_points(origins: np.ndarray, base: np.ndarray, x: np.ndarray, y: np.ndarray,
                    axes: np.ndarray) -> _ShadowRays:
    """Rays from ``(N, 3)`` origins to ``base + x axes[0] + y axes[1]``, stopping just short.

    Parameters
    ----------
    origins : numpy.ndarray
        ``(N, 3)`` float64 ray origins.
    base : numpy.ndarray
        ``(3,)`` float64 world point.
    x, y : numpy.ndarray
        ``(N * S,)`` float32 coordinates along ``axes``.
    axes : numpy.ndarray
        ``(2, 3)`` world vectors.
    """
    n = len(origins)
    rel = base - origins  # float64 difference, then float32
    d = _combine(n, len(x) // n, [(x, axes[0]), (y, axes[1]), (None, rel)])
    dist = np.sqrt(np.einsum("ij,ij->i", d, d))
    d /= np.maximum(dist, np.float32(1e-30))[:, None]
    dist *= np.float32(1.0 - TFAR_SHRINK)
    return _ShadowRays(d, dist)


def _sample_rect(shape: _LightShape, origins: np.ndarray, u: tuple) -> _ShadowRays:
    """Rays to points uniform on the ``width`` x ``height`` rectangle (see _sample_distant)."""
    x = (u[0] - np.float32(0.5)) * np.float32(shape.width)
    y = (u[1] - np.float32(0.5)) * np.float32(shape.height)
    return _rays_to_points(origins, shape.centre, x, y, shape.matrix[:2, :3])


def _sample_disk(shape: _LightShape, origins: np.ndarray, u: tuple) -> _ShadowRays:
    """Rays to points uniform on the disk of ``radius`` (see _sample_distant)."""
    x, y = _concentric_disk(*u)
    return _rays_to_points(origins, shape.centre, x, y, shape.matrix[:2, :3] * shape.radius)


def _sample_sphere(shape: _LightShape, origins: np.ndarray, u: tuple) -> _ShadowRays:
    """Rays uniform in the cone the sphere subtends, ending on its near surface.

    See _sample_distant for the parameters.
    """
    n = len(origins)
    spp = len(u[0]) // n
    to_c = shape.centre - origins
    dist = np.linalg.norm(to_c, axis=1)
    w = to_c / np.maximum(dist, 1e-300)[:, None]
    x, y = _onb(w)
    sin2 = np.minimum((shape.radius / np.maximum(dist, 1e-300)) ** 2, 1.0)
    k = sin2 / (1.0 + np.sqrt(1.0 - sin2))  # 1 - cos(asin(r / dist)), without cancellation
    local = _cone_local(u, np.repeat(k.astype(np.float32), spp))
    dirs = _combine(n, spp, zip(local, (x, y, w), strict=True))
    cos_t = local[2].reshape(n, spp)
    d = dist.astype(np.float32)[:, None]
    disc = np.maximum(np.float32(shape.radius) ** 2 - d * d * (1 - cos_t * cos_t), 0)
    t_near = np.maximum(d * cos_t - np.sqrt(disc), 0) * np.float32(1.0 - TFAR_SHRINK)
    return _ShadowRays(dirs, t_near.reshape(-1))


_SAMPLERS = {"distant": _sample_distant, "rect": _sample_rect, "disk": _sample_disk,
             "sphere": _sample_sphere}


# --------------------------------------------------------------------------------------------
# Primary rays
# --------------------------------------------------------------------------------------------


def _subpixel_positions(view: View, r0: int, r1: int, subpixel: int):
    """Stratified sub-pixel positions of rows ``[r0, r1)``.

    Returns
    -------
    px, py : numpy.ndarray
        ``(r1 - r0, W, subpixel, subpixel)`` positions ``(i + (a + 0.5) / S, j + (b + 0.5) / S)``
        indexed ``[j, i, b, a]``.
    """
    off = (np.arange(subpixel) + 0.5) / subpixel
    j = np.arange(r0, r1, dtype=np.float64)[:, None, None, None]
    i = np.arange(view.width, dtype=np.float64)[None, :, None, None]
    shape = (r1 - r0, view.width, subpixel, subpixel)
    px = np.broadcast_to(i + off[None, None, None, :], shape)
    py = np.broadcast_to(j + off[None, None, :, None], shape)
    return px, py


def _primary_block(tracer: _Tracer, view: View, r0: int, r1: int, subpixel: int) -> dict:
    """Primary hits of rows ``[r0, r1)``, flattened over ``(row, column, sub-ray)``.

    Returns
    -------
    dict
        ``"mask"`` (N,) bool, ``"t"`` (N,) camera distance, ``"position"`` (N, 3), ``"normal"``
        (N, 3) unit geometric normal facing the ray origin, ``"prim"`` (N,) int32 (-1 on a miss).
        Values where ``mask`` is False are zero.
    """
    px, py = _subpixel_positions(view, r0, r1, subpixel)
    origins, dirs = view.pixel_rays(px, py)
    t, prim, position = tracer.intersect(origins, dirs)
    # The far clipping plane, as the camera pass has it: a nearest hit beyond it is no hit.
    beyond = (prim >= 0) & (-transform_points(position, view.world_to_camera)[:, 2] > view.far)
    prim = np.where(beyond, -1, prim)
    t = np.where(beyond, 0.0, t)
    position = np.where(beyond[:, None], 0.0, position)
    mask = prim >= 0
    normal = tracer.normals[np.maximum(prim, 0)] * mask[:, None]
    normal *= np.where(np.sum(normal * dirs, axis=1) > 0.0, -1.0, 1.0)[:, None]
    return {"mask": mask, "t": t, "position": position, "normal": normal, "prim": prim}


def _pixel_stats(hits: dict, n_pixels: int, subpixel: int) -> dict:
    """Coverage, mean depth and the interior flag of ``n_pixels`` pixels.

    Returns
    -------
    dict
        ``"alpha"``, ``"depth"`` (float64) and ``"interior"`` (bool), each ``(n_pixels,)``.
    """
    s2 = subpixel * subpixel
    mask = hits["mask"].reshape(n_pixels, s2)
    t = hits["t"].reshape(n_pixels, s2)
    count = mask.sum(axis=1)
    depth = np.divide(t.sum(axis=1), count, out=np.zeros(n_pixels), where=count > 0)
    n = hits["normal"].reshape(n_pixels, s2, 3)
    min_dot = np.full(n_pixels, np.inf)
    for q in range(s2 - 1):  # pairwise, without a (P, S2, S2) temporary
        dots = np.einsum("psi,pi->ps", n[:, q + 1:], n[:, q])
        min_dot = np.minimum(min_dot, dots.min(axis=1))
    t_min = t.min(axis=1)
    flat = np.divide(t.max(axis=1), t_min, out=np.full(n_pixels, np.inf), where=t_min > 0)
    interior = ((count == s2) & (flat < INTERIOR_DEPTH_RATIO)
                & (min_dot > INTERIOR_NORMAL_DOT))
    return {"alpha": count / s2, "depth": depth, "interior": interior}


def _offset_scale(scene: Scene) -> float:
    """Shadow-ray origin offset: :data:`OFFSET_SCALE` times the scene's bounds diagonal."""
    lo, hi = scene.bounds
    return OFFSET_SCALE * max(float(np.linalg.norm(hi - lo)), 1e-12)


def _offset_origins(hits: dict, eps: float) -> np.ndarray:
    """Hit positions pushed along their camera-facing normals.

    The offset is at least :data:`OFFSET_ULPS` float32 ulps of the position, so far-from-origin
    scenes do not self-shadow once Embree rounds the origin to float32.
    """
    p = hits["position"]
    step = np.maximum(eps, OFFSET_ULPS * np.finfo(np.float32).eps * np.abs(p).max(axis=1))
    return p + step[:, None] * hits["normal"]


# --------------------------------------------------------------------------------------------
# Shadow rays
# --------------------------------------------------------------------------------------------


def _jitter_batches(seed: int, r0: int, r1: int, per_row: int, spp: int, batch: int):
    """Jitter for the sub-rays of rows ``[r0, r1)`` in batches of about ``batch`` sub-rays.

    Each row draws float32 from its own Generator seeded ``(seed, row)``, in order, so the values
    do not depend on the batching. Either all rows fit one batch or there is a single row.

    Yields
    ------
    start, stop : int
        Range of flat sub-ray indices within the block.
    jitter : numpy.ndarray
        ``(stop - start, 2, spp)`` float32 uniform numbers in [0, 1).
    """
    n_rows = r1 - r0
    if n_rows * per_row <= batch:
        parts = [np.random.default_rng([seed, r]).random((per_row, 2, spp), np.float32)
                 for r in range(r0, r1)]
        yield 0, n_rows * per_row, np.concatenate(parts)
        return
    if n_rows != 1:
        raise AssertionError("a block that does not fit one batch must be a single row")
    rng = np.random.default_rng([seed, r0])
    for start in range(0, per_row, batch):
        stop = min(start + batch, per_row)
        yield start, stop, rng.random((stop - start, 2, spp), np.float32)


def _occluded_fraction(tracer: _Tracer, shape: _LightShape, points: np.ndarray,
                       origins: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Fraction of ``spp`` shadow rays blocked, per receiver.

    Parameters
    ----------
    points, origins : numpy.ndarray
        ``(N, 3)`` receiver positions and offset ray origins.
    u : numpy.ndarray
        ``(N, 2, spp)`` float32 stratified points of the unit square.

    Returns
    -------
    numpy.ndarray
        ``(N,)`` float64 in [0, 1].
    """
    frac = _fixed_shadow(shape, points)
    todo = np.flatnonzero(np.isnan(frac))
    if todo.size == 0:
        return frac
    if todo.size < len(frac):
        origins, u = origins[todo], u[todo]
    spp = u.shape[2]
    rays = _SAMPLERS[shape.kind](shape, origins, (u[:, 0].reshape(-1), u[:, 1].reshape(-1)))
    ray_origins = np.repeat(_f32(origins), spp, axis=0)
    hit = tracer.occluded(ray_origins, rays.dirs, rays.tmax)
    frac[todo] = hit.reshape(-1, spp).mean(axis=1)
    return frac


def _block_shadow(tracer: _Tracer, shape: _LightShape, hits: dict, origins: np.ndarray,
                  rows: tuple[int, int], per_row: int, spp: int, seed: int,
                  chunk_rays: int) -> np.ndarray:
    """Occluded fraction of every sub-ray of a block of rows (0 for misses)."""
    corner, size = _strata(spp)
    frac = np.zeros(hits["mask"].size)
    batch = max(1, chunk_rays // spp)
    for start, stop, u in _jitter_batches(seed, rows[0], rows[1], per_row, spp, batch):
        idx = start + np.flatnonzero(hits["mask"][start:stop])
        if idx.size == 0:
            continue
        if idx.size < stop - start:
            u = u[idx - start]
        u += corner
        u *= size
        frac[idx] = _occluded_fraction(tracer, shape, hits["position"][idx], origins[idx], u)
    return frac


# --------------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------------


def _check_rows(view: View, rows: tuple[int, int] | None) -> tuple[int, int]:
    """Validate a ``[start, stop)`` row range (the whole image when None)."""
    if rows is None:
        return 0, view.height
    r0, r1 = (int(r) for r in rows)
    if not 0 <= r0 <= r1 <= view.height:
        raise ValueError(f"rows {rows!r} outside [0, {view.height}]")
    return r0, r1


def primary_hits(scene: Scene, view: View, subpixel: int = 1,
                 rows: tuple[int, int] | None = None) -> dict:
    """Closest hits of the stratified primary rays.

    Parameters
    ----------
    scene : Scene
    view : View
    subpixel : int
        Sub-rays per pixel along each axis, at ``(i + (a + 0.5) / S, j + (b + 0.5) / S)``.
    rows : tuple of int, optional
        ``[start, stop)`` image rows to trace; the result covers only those rows.

    Returns
    -------
    dict
        Arrays shaped ``(R, W, S * S, ...)`` (sub-ray index ``b * S + a``): ``"mask"`` bool,
        ``"t"`` float64 camera distance, ``"position"`` (..., 3) float64, ``"normal"`` (..., 3)
        unit geometric normal facing the camera, ``"prim"`` int32 triangle index (-1 on a miss).
    """
    if subpixel < 1:
        raise ValueError("subpixel must be positive")
    r0, r1 = _check_rows(view, rows)
    shape = (r1 - r0, view.width, subpixel * subpixel)
    out = {"mask": np.zeros(shape, bool), "t": np.zeros(shape),
           "position": np.zeros(shape + (3,)), "normal": np.zeros(shape + (3,)),
           "prim": np.full(shape, -1, np.int32)}
    if len(scene.triangles) == 0:
        _import_embreex()
        return out
    tracer = _Tracer(scene.triangles)
    step = max(1, PRIMARY_RAYS // (view.width * subpixel * subpixel))
    for b0 in range(r0, r1, step):
        b1 = min(b0 + step, r1)
        for key, value in _primary_block(tracer, view, b0, b1, subpixel).items():
            out[key][b0 - r0:b1 - r0] = value.reshape((b1 - b0,) + shape[1:] + value.shape[1:])
    return out


class _Settings(NamedTuple):
    """Per-call constants of a trace."""

    spp: int
    subpixel: int
    seed: int
    chunk_rays: int
    eps: float


def _trace_rows(tracer: _Tracer, view: View, shape: _LightShape, r0: int, r1: int,
                cfg: _Settings) -> dict:
    """All outputs of rows ``[r0, r1)``, as ``(r1 - r0, W)`` arrays (see :func:`trace_shadow`)."""
    w, s2 = view.width, cfg.subpixel * cfg.subpixel
    out = {"shadow": np.zeros((r1 - r0, w), np.float32),
           "alpha": np.zeros((r1 - r0, w), np.float32),
           "interior": np.zeros((r1 - r0, w), bool),
           "depth": np.zeros((r1 - r0, w), np.float32)}
    per_row = w * s2
    block_rows = max(1, min(cfg.chunk_rays // (per_row * cfg.spp), PRIMARY_RAYS // per_row))
    for b0 in range(r0, r1, block_rows):
        b1 = min(b0 + block_rows, r1)
        hits = _primary_block(tracer, view, b0, b1, cfg.subpixel)
        stats = _pixel_stats(hits, (b1 - b0) * w, cfg.subpixel)
        frac = _block_shadow(tracer, shape, hits, _offset_origins(hits, cfg.eps), (b0, b1),
                             per_row, cfg.spp, cfg.seed, cfg.chunk_rays)
        out["shadow"][b0 - r0:b1 - r0] = frac.reshape(b1 - b0, w, s2).mean(axis=2)
        for key in ("alpha", "depth", "interior"):
            out[key][b0 - r0:b1 - r0] = stats[key].reshape(b1 - b0, w)
    return out


_WORKER_TRACER: _Tracer | None = None


def _worker_init(triangles: np.ndarray) -> None:
    """Build the worker process's Embree scene once."""
    global _WORKER_TRACER
    _WORKER_TRACER = _Tracer(triangles)


def _worker_rows(args) -> tuple[int, dict]:
    """Trace one row range in a worker process."""
    view, shape, r0, r1, cfg = args
    return r0, _trace_rows(_WORKER_TRACER, view, shape, r0, r1, cfg)


def _row_ranges(r0: int, r1: int, parts: int) -> list[tuple[int, int]]:
    """Split ``[r0, r1)`` into at most ``parts`` contiguous non-empty ranges."""
    edges = np.unique(np.linspace(r0, r1, max(1, parts) + 1).round().astype(int))
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def _trace_parallel(scene: Scene, view: View, shape: _LightShape, r0: int, r1: int,
                    cfg: _Settings, workers: int) -> list[tuple[int, dict]]:
    """Trace row ranges in ``workers`` spawned processes, each with its own Embree scene.

    Spawn, not fork: forking after Embree started its threads is unsafe.
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    tasks = [(view, shape, a, b, cfg) for a, b in _row_ranges(r0, r1, 4 * workers)]
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init,
                             initargs=(np.asarray(scene.triangles),)) as pool:
        return list(pool.map(_worker_rows, tasks))


def trace_shadow(scene: Scene, view: View, light: Light, spp: int = 256, subpixel: int = 4,
                 seed: int = 0, rows: tuple[int, int] | None = None,
                 chunk_rays: int = CHUNK_RAYS, workers: int = 1) -> dict:
    """Reference soft shadow of one light by distributed ray tracing.

    Parameters
    ----------
    scene : Scene
        Its ``triangles`` are both the visible surfaces and the occluders.
    view : View
        The camera bound to the image size.
    light : Light
        The light whose shadow to compute (its true shape is sampled; see the module notes).
    spp : int
        Shadow rays per primary hit, on an ``nx`` x ``ny`` stratified grid (``nx = ny =
        sqrt(spp)`` for square counts).
    subpixel : int
        Primary rays per pixel along each axis.
    seed : int
        Non-negative seed; each row uses ``numpy.random.default_rng([seed, row])``.
    rows : tuple of int, optional
        ``[start, stop)`` rows to trace; the other rows are zero. A traced row has the same
        values as in a full-image trace.
    chunk_rays : int
        About how many shadow rays to trace per Embree call (bounds memory, per process).
    workers : int
        Processes to trace in (embreex holds the GIL). The result does not depend on it. Each
        worker is spawned (so a calling script needs the usual ``if __name__ == "__main__":``
        guard) and builds its own Embree scene: worth it for large images only.

    Returns
    -------
    dict
        ``(H, W)`` arrays: ``"shadow"`` float32 occluded fraction premultiplied by coverage,
        ``"alpha"`` float32 coverage, ``"interior"`` bool (all sub-rays hit, max/min distance
        < :data:`INTERIOR_DEPTH_RATIO`, pairwise normal dots > :data:`INTERIOR_NORMAL_DOT`) and
        ``"depth"`` float32 mean camera distance of the hits (0 where none).

    Raises
    ------
    ImportError
        When embreex is not installed.
    ValueError
        For bad ``spp``, ``subpixel``, ``seed``, ``rows`` or light.
    """
    if spp < 1 or subpixel < 1 or seed < 0 or chunk_rays < 1 or workers < 1:
        raise ValueError("spp, subpixel, chunk_rays and workers must be positive, seed >= 0")
    r0, r1 = _check_rows(view, rows)
    shape = _light_shape(light)
    h, w = view.height, view.width
    out = {"shadow": np.zeros((h, w), np.float32), "alpha": np.zeros((h, w), np.float32),
           "interior": np.zeros((h, w), bool), "depth": np.zeros((h, w), np.float32)}
    if len(scene.triangles) == 0:
        _import_embreex()
        return out
    cfg = _Settings(int(spp), int(subpixel), int(seed), int(chunk_rays), _offset_scale(scene))
    if workers > 1 and r1 - r0 > 1:
        _import_embreex()  # fail here, not in the workers
        parts = _trace_parallel(scene, view, shape, r0, r1, cfg, workers)
    else:
        parts = [(r0, _trace_rows(_Tracer(scene.triangles), view, shape, r0, r1, cfg))]
    for start, part in parts:
        for key, value in part.items():
            out[key][start:start + len(value)] = value
    return out
