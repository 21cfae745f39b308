"""Small scenes built directly as ``Scene`` objects (no USD), for the node's measured tests."""

from __future__ import annotations

import numpy as np

from mdi_comp.scene import Camera, Light, Scene


def look_at(eye, target, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """Row-vector transform whose -Z looks from ``eye`` at ``target``."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = eye - target
    z /= np.linalg.norm(z)
    up = np.asarray(up, float)
    if abs(z @ up) > 0.99:
        up = np.array([0.0, 0.0, -1.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3], m[3, :3] = x, y, z, eye
    return m


def quad(p0, p1, p2, p3) -> list:
    return [[p0, p1, p2], [p0, p2, p3]]


def ground(half: float, y: float = 0.0) -> list:
    return quad([-half, y, -half], [half, y, -half], [half, y, half], [-half, y, half])


def box(center, size) -> list:
    c, s = np.asarray(center, float), 0.5 * np.asarray(size, float)
    v = [c + s * np.array([x, y, z]) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    out = []
    for a, b, cc, d in faces:
        out += quad(v[a], v[b], v[cc], v[d])
    return out


def distant(name, to_light, angle) -> Light:
    to_light = np.asarray(to_light, float)
    return Light(f"/{name}", name, "distant", look_at(to_light * 100.0, (0, 0, 0)), angle=angle)


def rect(name, center, target, width, height) -> Light:
    return Light(f"/{name}", name, "rect", look_at(center, target, up=(0, 0, -1)), width=width,
                 height=height)


def camera(eye, target, focal=35.0, hap=36.0, vap=24.0) -> Camera:
    return Camera("/cam", look_at(eye, target), focal_length=focal, horizontal_aperture=hap,
                  vertical_aperture=vap, clipping_range=(0.1, 1e4))


def make_scene(tris, cam, lights) -> Scene:
    t = np.asarray(tris, np.float32).reshape(-1, 3, 3)
    n = t.shape[0]
    return Scene(t, np.full((n, 3), 0.5, np.float32), np.zeros(n, np.int32), ["/geo"], cam,
                 list(lights))


def edge_over_plane(angle=4.0, height=10.0, elevation=60.0) -> Scene:
    """A large square plate ``height`` above the ground under a tilted distant light."""
    el = np.radians(elevation)
    sun = distant("sun", (np.cos(el), np.sin(el), 0.0), angle)
    plate = quad([-6, height, -6], [6, height, -6], [6, height, 6], [-6, height, 6])
    cam = camera((-14.0, 30.0, 0.01), (-14.0, 0.0, 0.0), focal=35.0, hap=36.0, vap=36.0)
    return make_scene(ground(60) + plate, cam, [sun])


def box_under_rect(size=4.0) -> Scene:
    """A box above the ground under a square rect light."""
    tris = ground(40) + box((0, 4, 0), (4, 2, 4))
    lt = rect("area", (1.0, 16.0, 0.5), (1.0, 0.0, 0.5), size, size)
    cam = camera((0.0, 30.0, 26.0), (0.0, 0.0, 0.0), focal=35.0)
    return make_scene(tris, cam, [lt])


def slanted_wall(tilt=5.0, angle=0.53, thickness=0.05) -> Scene:
    """The paper's Fig. 1: a thin wall tilted ``tilt`` degrees off the light direction, so that
    its depth jumps by more than a bucket per MDI pixel. Its shadow on the ground, a strip, must
    stay dark: rays that slip between the wall's depth samples are light leaks."""
    el = np.radians(50.0)
    to_light = np.array([np.cos(el), np.sin(el), 0.0])
    sun = distant("sun", to_light, angle)
    side = np.array([-np.sin(el), np.cos(el), 0.0])  # perpendicular to the light, in xy
    t = np.radians(tilt)
    up = to_light * np.cos(t) + side * np.sin(t)
    nrm = np.cross(up, [0.0, 0.0, 1.0])
    tris = []
    base = np.array([0.0, 0.5, 0.0])
    for off in (0.0, thickness):
        b = base + nrm * off
        top = b + up * 12.0
        tris += quad(b + [0, 0, -4], b + [0, 0, 4], top + [0, 0, 4], top + [0, 0, -4])
    # The strip of shadow lies around x = -0.5 .. -1.5: a close camera straight above it.
    cam = camera((-1.0, 9.0, 0.01), (-1.0, 0.0, 0.0), focal=35.0, hap=18.0, vap=18.0)
    return make_scene(ground(30) + tris, cam, [sun])


def plate_edge_under_sun(angle=28.0, height=1.0, mdi_resolution=1024, cell=16) -> Scene:
    """A flat plate (one depth: the sun is straight above it) a few buckets over the ground, its
    edge just short of a ``cell``-pixel boundary of the ``mdi_resolution`` MDI, and the camera
    close over the edge of its umbra. There the AND pyramid's cells over a receiver's filter of
    the plate's next bucket can lie inside the plate while the box of that filter's and the plate
    bucket's mean half size reaches past it: a ray of 2 to 4 pixel steps through the plate's
    bucket whose middle pixel lies past the edge is not stopped by the flat plate (only steep
    surfaces are tested elsewhere on its run), so the umbra certificate must ask the mean box.
    A pole far off the camera sets the buckets' depth range, the sun's width the rays' runs
    (about 1.75 pixels a bucket at 32 buckets)."""
    from mdi_comp.lights import light_model
    from mdi_comp.mdi import fit_view

    sun = Light("/sun", "sun", "distant", look_at((0.0, 100.0, 0.0), (0, 0, 0), up=(0, 0, -1)),
                angle=angle)
    pole = box((-8.0, 2.2, -8.0), (0.2, 4.4, 0.2))

    def make(edge):
        plate = quad([-2, height, -2], [edge, height, -2], [edge, height, 2], [-2, height, 2])
        umbra = edge - height * np.tan(np.radians(angle / 2))
        cam = camera((umbra, 1.0, 0.01), (umbra, 0.0, 0.0), focal=35.0, hap=3.0, vap=2.0)
        return make_scene(ground(10) + plate + pole, cam, [sun])

    # The window is fitted to the ground, which the plate's edge does not move.
    first = make(2.0)
    model = light_model(sun, 0.5 * (first.bounds[0] + first.bounds[1]))
    view = fit_view(model, first.triangles, mdi_resolution)
    m = model.world_to_light()

    def pixel_x(x):
        return (float((np.array([x, height, 0.0, 1.0]) @ m)[0]) - float(view["x_left"])) / float(
            view["pixel_x"])

    a, b = pixel_x(0.0), pixel_x(1.0)
    target = np.floor(pixel_x(2.0) / cell) * cell - 0.25
    return make((target - a) / (b - a))


def grazing_plane(elevation=6.0, angle=0.53) -> Scene:
    """A lit ground plane and a few boxes under a sun ``elevation`` degrees above the horizon."""
    el = np.radians(elevation)
    sun = distant("sun", (np.cos(el) * 0.8, np.sin(el), np.cos(el) * 0.6), angle)
    tris = ground(60) + box((-8, 1.5, -4), (3, 3, 3)) + box((6, 1, 5), (2, 2, 6))
    cam = camera((0.0, 25.0, 30.0), (0.0, 0.0, 0.0), focal=30.0)
    return make_scene(tris, cam, [sun])


def fence_under_rect() -> Scene:
    """Vertical slats of a fence under a rect light: many parallel penumbrae."""
    tris = ground(40)
    for i in range(9):
        x = -8.0 + 2.0 * i
        tris += box((x, 3.0, 0.0), (0.6, 6.0, 0.3))
    tris += box((0.0, 5.0, 0.0), (18.0, 0.4, 0.4))
    lt = rect("area", (2.0, 14.0, 6.0), (0.0, 0.0, -4.0), 3.0, 2.0)
    cam = camera((4.0, 22.0, -22.0), (0.0, 0.0, -6.0), focal=30.0)
    return make_scene(tris, cam, [lt])


def furrows_under_rect(period=0.8, depth=0.35) -> Scene:
    """Ploughed ground (V-shaped furrows ``depth`` deep every ``period``) and a box under a rect
    light: in a furrow's bottom the far wall lies in front of the receiver's tangent plane, by
    more than the bias a few MDI pixels off, so the z-test hits on the last surface the MDI
    holds there (what the ground's pixels settle from their last two depths elsewhere)."""
    tris = []
    xs = np.arange(-10.0, 10.0 + 1e-9, 0.5 * period)
    for i in range(len(xs) - 1):
        y0, y1 = (0.0, depth) if i % 2 else (depth, 0.0)
        tris += quad([xs[i], y0, -10.0], [xs[i], y0, 10.0], [xs[i + 1], y1, 10.0],
                     [xs[i + 1], y1, -10.0])
    tris += box((1.0, 2.0, 0.5), (2.0, 1.0, 2.0))
    lt = rect("area", (3.0, 12.0, 2.0), (0.0, 0.0, 0.0), 3.0, 3.0)
    cam = camera((-3.0, 14.0, -8.0), (0.0, 0.0, 0.0), focal=30.0)
    return make_scene(tris, cam, [lt])


def furrows_beyond_rect(period=0.8, depth=0.35, half=30.0) -> Scene:
    """Furrows under a rect light 2 above them, seen from high up: past about 11 from the
    light's foot the ground lies outside its MDI (80 degrees off its axis), and the footprints
    around that edge are partly inside it (the z-test's table covers only their part inside)."""
    tris = []
    xs = np.arange(-half, half + 1e-9, 0.5 * period)
    for i in range(len(xs) - 1):
        y0, y1 = (0.0, depth) if i % 2 else (depth, 0.0)
        tris += quad([xs[i], y0, -half], [xs[i], y0, half], [xs[i + 1], y1, half],
                     [xs[i + 1], y1, -half])
    tris += box((1.0, 1.0, 0.5), (1.0, 0.6, 1.0))
    lt = rect("area", (0.0, 2.0, 0.0), (0.0, 0.0, 0.0), 0.5, 0.5)
    cam = camera((-6.0, 24.0, -20.0), (6.0, 0.0, 4.0), focal=24.0)
    return make_scene(tris, cam, [lt])


def foliage(leaves=1500, angle=3.0, seed=7) -> Scene:
    """A ball of small random leaves on a trunk under a 3 degree sun."""
    rng = np.random.default_rng(seed)
    c = np.array([0.0, 7.0, 0.0])
    u = rng.normal(size=(leaves, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    pos = c + u * (4.0 * rng.random(leaves) ** (1 / 3))[:, None]
    a = rng.normal(size=(leaves, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(a, rng.normal(size=(leaves, 3)))
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    h = 0.35
    tris = ground(40) + box((0, 2, 0), (0.6, 4, 0.6))
    for p, x, y in zip(pos, a, b, strict=True):
        tris += [[p - h * x - h * y, p + h * x - h * y, p + h * x + h * y]]
    el = np.radians(58.0)
    sun = distant("sun", (np.cos(el) * 0.6, np.sin(el), np.cos(el) * 0.8), angle)
    cam = camera((-14.0, 22.0, -18.0), (-1.0, 0.0, -2.0), focal=30.0)
    return make_scene(tris, cam, [sun])


def canopy_under_rect(leaves=1500, light_size=5.0, seed=3) -> Scene:
    """A porous canopy of small leaves, mostly facing up, in a slab 4 to 8 units over the ground,
    under a square light wide enough that a ray toward its edge moves about two MDI pixels a
    bucket: testing each leaf along the whole run widens it by the run (steep masks keep it to
    its bucket's middle)."""
    rng = np.random.default_rng(seed)
    pos = np.column_stack([rng.uniform(-7, 7, leaves), rng.uniform(4, 8, leaves),
                           rng.uniform(-7, 7, leaves)])
    nrm = rng.normal(size=(leaves, 3)) * 0.3 + [0.0, 1.0, 0.0]
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    a = np.cross(nrm, rng.normal(size=(leaves, 3)))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(nrm, a)
    h = 0.18
    tris = ground(12)
    for p, x, y in zip(pos, a, b, strict=True):
        tris += [[p - h * x - h * y, p + h * x - h * y, p + h * x + h * y],
                 [p - h * x - h * y, p + h * x + h * y, p - h * x + h * y]]
    lt = rect("area", (0.0, 24.0, 0.0), (0.0, 0.0, 0.0), light_size, light_size)
    cam = camera((0.0, 20.0, -9.0), (0.0, 0.0, -1.0), focal=30.0)
    return make_scene(tris, cam, [lt])


def canopy_under_sphere(radius=2.5) -> Scene:
    """The canopy under a SphereLight as wide as its square light: the light's apparent disk
    turns with each receiver, whose lit receivers are decided on its exact growth (planar lights
    try a bound on it first)."""
    s = canopy_under_rect()
    s.lights = [Light("/ball", "ball", "sphere", look_at((0.0, 24.0, 0.0), (0.0, 0.0, 0.0),
                                                          up=(0, 0, -1)), radius=radius)]
    return s


def thin_wall_under_rect(tilt=3.0, thickness=0.02) -> Scene:
    """Fig. 1 under a wide light: a thin wall almost edge-on to the MDI's rays, tilted ``tilt``
    degrees, so its depth jumps by several buckets between neighbouring layered depth pixels,
    and rays toward the far side of a 6 x 6 light cross it at a steep angle. Rays tested against
    the depth pixels themselves slip between them; the blocker images stop most."""
    t = np.radians(tilt)
    up = np.array([np.sin(t), np.cos(t), 0.0])
    nrm = np.array([np.cos(t), -np.sin(t), 0.0])
    tris = []
    for off in (0.0, thickness):
        b = np.array([0.0, 0.0, 0.0]) + nrm * off
        top = b + up * 6.0
        tris += quad(b + [0, 0, -4], b + [0, 0, 4], top + [0, 0, 4], top + [0, 0, -4])
    lt = rect("area", (0.0, 12.0, 0.0), (0.0, 0.0, 0.0), 6.0, 6.0)
    cam = camera((-2.5, 9.0, 0.01), (-2.5, 0.0, 0.0), focal=35.0, hap=24.0, vap=24.0)
    return make_scene(ground(20) + tris, cam, [lt])


def louvers_under_rect(tilt=25.0, spacing=0.3) -> Scene:
    """Closed blinds: thin single-sided slats tilted ``tilt`` degrees off the MDI's rays, close
    enough that every ray to a 6 x 6 light crosses one (the ground below is in umbra). The slats
    are steep in the MDI: rays tested against the depth pixels themselves slip between them."""
    t = np.radians(tilt)
    u = np.array([np.sin(t), np.cos(t), 0.0])
    tris = ground(30)
    for i in range(-12, 13):
        b = np.array([i * spacing, 3.0, 0.0])
        top = b + 3.0 * u
        tris += quad(b + [0, 0, -4], b + [0, 0, 4], top + [0, 0, 4], top + [0, 0, -4])
    lt = rect("area", (0.0, 10.0, 0.0), (0.0, 0.0, 0.0), 6.0, 6.0)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3], m[3, :3] = [1, 0, 0], [0, 0, -1], [0, 1, 0], [0.0, 2.0, 0.0]
    cam = Camera("/cam", m, "orthographic", horizontal_aperture=30.0, vertical_aperture=30.0,
                 clipping_range=(0.01, 100.0))  # below the slats, looking down at the umbra
    return make_scene(tris, cam, [lt])


def closed_room_under_rect(half=0.5, height=4.0, light_height=30.0, light_size=24.0) -> Scene:
    """A closed room (floor, four walls, roof) under a light wider than it: the floor is in full
    umbra. Seen from the light the walls are steep (about 0.06 of depth per MDI pixel) and the
    rays toward the light's far side are shallow (tens of pixels per bucket), so a ray tested
    only where it crosses bucket boundaries, or against the depth pixels themselves, steps over
    the walls; only the roof (a tenth of the light) stops it. An orthographic camera inside
    looks down at the floor."""
    a, h = half, height
    tris = quad([-a, 0, -a], [a, 0, -a], [a, 0, a], [-a, 0, a])
    tris += quad([-a, h, -a], [a, h, -a], [a, h, a], [-a, h, a])
    for s in (-a, a):
        tris += quad([s, 0, -a], [s, 0, a], [s, h, a], [s, h, -a])
        tris += quad([-a, 0, s], [a, 0, s], [a, h, s], [-a, h, s])
    lt = rect("area", (0.0, light_height, 0.0), (0.0, 0.0, 0.0), light_size, light_size)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3], m[3, :3] = [1, 0, 0], [0, 0, -1], [0, 1, 0], [0.0, 0.5, 0.0]
    ap = 20.0 * a * 0.96  # tenths of a unit: just inside the walls
    cam = Camera("/cam", m, "orthographic", horizontal_aperture=ap, vertical_aperture=0.6 * ap,
                 clipping_range=(0.01, 100.0))
    return make_scene(tris, cam, [lt])


def slats_under_sun(roll: float = 30.0, n: int = 30) -> Scene:
    """Flat slats (a venetian blind laid flat) 2 above the ground under a 0.53 degree zenith sun,
    seen from below them straight down with the camera rolled ``roll`` degrees about its axis:
    a fine stripe pattern, each camera pixel turned in the sun's MDI."""
    tris = ground(2.5)
    for i in range(n):
        z = (i - n / 2) * 0.1
        tris += quad([-2, 2.0, z - 0.025], [2, 2.0, z - 0.025], [2, 2.0, z + 0.025],
                     [-2, 2.0, z + 0.025])
    cam = camera((0.0, 1.5, 0.01), (0.0, 0.0, 0.0), focal=20.0)
    a = np.radians(roll)
    turn = np.eye(4)
    turn[0, 0] = turn[1, 1] = np.cos(a)
    turn[0, 1], turn[1, 0] = np.sin(a), -np.sin(a)
    cam.camera_to_world = turn @ np.asarray(cam.camera_to_world)
    return make_scene(tris, cam, [distant("sun", (0.0, 1.0, 0.0), 0.53)])
