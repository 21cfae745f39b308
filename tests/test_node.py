"""The node's contracts: determinism, seeds, the memory formula, the finite-light filter growth,
settings and bad values."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scenes

from mdi_comp import _core
from mdi_comp.errors import MdiCompError
from mdi_comp.mdi import mdi_bytes, steep_bytes
from mdi_comp.native import RECEIVER_DTYPE, filter_weights, make_view
from mdi_comp.node import samples_per_axis
from mdi_comp.pipeline import RenderOptions, render_scene

RES = (96, 64)


def run(scene, **kw):
    return render_scene(scene, RenderOptions(resolution=RES, **kw))


@pytest.mark.parametrize("independent", [False, True])
@pytest.mark.parametrize("buckets", [32, 64])
@pytest.mark.parametrize("name", ["fence_under_rect", "foliage"])
def test_identical_for_any_thread_count(name, buckets, independent):
    scene = getattr(scenes, name)()
    kw = {"buckets": buckets, "independent_rays": independent}
    one = run(scene, threads=1, **kw).lights[0].flat
    two = run(scene, threads=2, **kw).lights[0].flat
    five = run(scene, threads=5, **kw).lights[0].flat
    assert one.tobytes() == two.tobytes() == five.tobytes()


@pytest.mark.parametrize("name", ["fence_under_rect", "foliage", "closed_room_under_rect"])
def test_image_kernel_equals_receiver_kernel(name):
    """mdi_shadow_image (receivers made inside the kernel, the pipeline's path) gives the same
    bits as mdi_footprints + mdi_shadow over a receiver array, fragment by fragment, and the flat
    AOV is the coverage-weighted sum of the fragments in float32."""
    from mdi_comp import node

    result = run(scenes.closed_room_under_rect() if name.startswith("closed") else
                 getattr(scenes, name)(), threads=2, coverage_samples=False)
    lr, frags = result.lights[0], result.fragments
    valid = frags.valid
    rcv = node.receivers(frags, result.view, lr.mdi, 2)
    ids = np.flatnonzero(valid).astype(np.uint64)
    alone = node.shade(lr.mdi, lr.model, rcv, ids, node.NodeSettings(), 2)
    assert lr.per_fragment[valid].tobytes() == alone.tobytes()
    flat = (lr.per_fragment * frags.coverage).sum(axis=2, dtype=np.float32)
    assert flat.tobytes() == lr.flat.tobytes()


@pytest.mark.parametrize("name", ["fence_under_rect", "foliage"])
def test_coverage_samples_are_the_coarser_grids(name):
    """With coverage samples (the default) a fragment of coverage c is shaded exactly as a
    receiver array run with m x m samples, m = coverage_samples(6, c), and the filter weights
    resampled to m x m: fully covered fragments keep their 36 samples and their bits."""
    from mdi_comp import node
    from mdi_comp.native import coverage_samples, resample_weights

    result = run(getattr(scenes, name)(), threads=2)
    full = run(getattr(scenes, name)(), threads=2, coverage_samples=False)
    lr, frags = result.lights[0], result.fragments
    valid = frags.valid
    cov = frags.coverage[valid]
    rcv = node.receivers(frags, result.view, lr.mdi, 2)
    ids = np.flatnonzero(valid).astype(np.uint64)
    m = np.array([coverage_samples(6, c) for c in cov])
    assert set(np.unique(m)) > {6}  # partial fragments on coarser grids
    assert np.all(m[cov == 1.0] == 6) and np.all(m >= 2)
    weights = node.node_params(lr.mdi, lr.model, node.NodeSettings())[1]
    got = lr.per_fragment[valid]
    for k in np.unique(m):
        sel = m == k
        settings = node.NodeSettings(samples=int(k * k), weights=resample_weights(weights, k))
        alone = node.shade(lr.mdi, lr.model, rcv[sel], ids[sel], settings, 2)
        assert got[sel].tobytes() == alone.tobytes(), k
    whole = cov == 1.0
    assert got[whole].tobytes() == full.lights[0].per_fragment[valid][whole].tobytes()
    # Fewer rays where the fragments are partial, and the flat AOV as close as its noise allows.
    assert result.lights[0].stats["receivers"]["rays"] < full.lights[0].stats["receivers"]["rays"]
    assert np.abs(result.lights[0].flat - full.lights[0].flat).mean() < 0.01


def test_resampled_weights_keep_the_filter():
    """A box stays all ones on every grid; a disk's weights keep their area (sum / m^2) to float
    rounding and stay symmetric; m = n copies; m outside 1 .. n is refused."""
    from mdi_comp.native import coverage_samples, filter_weights, resample_weights

    for m in range(1, 7):
        assert np.all(resample_weights(filter_weights("box", 6), m) == 1.0)
        d = resample_weights(filter_weights("disk", 6), m)
        assert abs(d.sum() / m**2 - filter_weights("disk", 6).sum() / 36) < 1e-6
        assert np.allclose(d, d[::-1]) and np.allclose(d, d.T)
    line = resample_weights(filter_weights("line", 6), 3)
    assert line[1].min() > 0 and line[0].max() == 0  # the centre row alone
    w = filter_weights("corners", 8)
    assert resample_weights(w, 8).tobytes() == w.tobytes()
    for bad in (0, 7):
        with pytest.raises(ValueError):
            resample_weights(filter_weights("box", 6), bad)
    assert [coverage_samples(6, c) for c in (1.0, 0.5, 0.25, 0.2500001, 1 / 16, 0.0)] == \
        [6, 5, 3, 3, 2, 2]
    assert coverage_samples(6, float("nan")) == 6 and coverage_samples(1, 0.1) == 1


@pytest.mark.parametrize("name", ["fence_under_rect", "closed_room_under_rect"])
def test_any_receiver_order_gives_the_same_bits(name):
    """The culling memo (each thread's last answers, per bucket and per quadrant of the rays)
    only saves work: shading the receivers shuffled, in 1 or 2 threads, gives the same bits."""
    from mdi_comp import node

    result = run(getattr(scenes, name)(), threads=2)
    lr, frags = result.lights[0], result.fragments
    rcv = node.receivers(frags, result.view, lr.mdi, 2)
    ids = np.flatnonzero(frags.valid).astype(np.uint64)
    counts: dict = {}
    ordered = node.shade(lr.mdi, lr.model, rcv, ids, node.NodeSettings(), 1, counts)
    perm = np.random.default_rng(3).permutation(len(ids))
    for threads in (1, 2):
        again: dict = {}
        shuffled = node.shade(lr.mdi, lr.model, rcv[perm], ids[perm], node.NodeSettings(), threads,
                              again)
        back = np.empty_like(shuffled)
        back[perm] = shuffled
        assert back.tobytes() == ordered.tobytes()
        assert again == counts  # each receiver took the same path


def test_counts_tell_how_receivers_were_decided():
    """The node's counts partition the receivers; the certain ones have the values they claim
    (lit 0, umbra and facing away 1), every fractional value was sampled, and a tiled frame's
    counts add up to the whole frame's."""
    from mdi_comp import node

    result = run(scenes.fence_under_rect(), threads=2)
    lr, frags = result.lights[0], result.fragments
    c = lr.stats["receivers"]
    assert set(c) == set(node.COUNTS)
    assert c["receivers"] == int(frags.valid.sum())
    assert c["receivers"] == c["facing_away"] + c["lit"] + c["umbra"] + c["sampled"]
    values = lr.per_fragment[frags.valid]
    assert (values == 0).sum() >= c["lit"] > 0
    assert (values == 1).sum() >= c["umbra"] + c["facing_away"]
    assert ((values > 0) & (values < 1)).sum() <= c["sampled"]
    assert c["sampled"] < c["receivers"] and c["rays"] <= 36 * c["sampled"]
    halves: dict = {}
    for rows in ((0, 20), (20, RES[1])):
        node.shadow_aov(lr.mdi, lr.model, frags, result.view, node.NodeSettings(), 2, rows, halves)
    assert halves == c


# Scenes whose receivers the certificates decide in every way (umbra: the box's shadow, the
# slanted wall's at a 1024^2 MDI; the edge's with 32 buckets), and ones with wide lights (nothing
# certain in the closed room, whose light is wider than it). The plate's edge is where the umbra
# certificate's box must be the mean of two filters' (with the next bucket's alone, 313 of its
# pixels differ).
CERTIFIED = [("edge_over_plane", 512, "lit"), ("box_under_rect", 512, "umbra"),
             ("slanted_wall", 1024, "umbra"), ("fence_under_rect", 512, "lit"),
             ("foliage", 512, "facing_away"), ("canopy_under_rect", 512, "lit"),
             ("canopy_under_sphere", 512, "lit"), ("furrows_under_rect", 512, "lit"),
             ("furrows_beyond_rect", 512, "lit"),
             ("closed_room_under_rect", 512, None), ("plate_edge_under_sun", 1024, "umbra")]


def aov_and_counts(result, settings):
    """The frame's first light shaded again with ``settings`` on 2 threads: (flat, per-fragment
    bytes, how its receivers were decided)."""
    from mdi_comp import node

    lr = result.lights[0]
    counts = {k: 0 for k in node.COUNTS}
    flat, per = node.shadow_aov(lr.mdi, lr.model, result.fragments, result.view, settings, 2,
                                counts=counts)
    return flat.tobytes(), per.tobytes(), counts


@pytest.mark.parametrize("independent", [False, True])
@pytest.mark.parametrize("buckets", [32, 64])
@pytest.mark.parametrize("name,mdi_res,decided", CERTIFIED)
def test_certificates_give_what_the_samples_give(name, mdi_res, decided, buckets, independent):
    """Facing away, lit and umbra are decided without samples; sampling every receiver instead
    must give the same bits (the umbra certificate with steep masks looks at the middle of each
    run, the ray test's bucket order depends on the receivers sampled before, and receivers
    whose rays have no bucket to test get a z-test loop of their own only with certificates)."""
    from mdi_comp import node

    result = run(getattr(scenes, name)(), threads=2, buckets=buckets, mdi_resolution=mdi_res)
    assert result.lights[0].mdi.steep is not None
    st = node.NodeSettings(independent_rays=independent)
    flat, per, certain = aov_and_counts(result, st)
    flat_all, per_all, every = aov_and_counts(result, replace(st, certificates=False))
    assert every["sampled"] == every["receivers"] == certain["receivers"]
    if decided:
        assert certain[decided] > 0, certain
    assert per == per_all and flat == flat_all


@pytest.mark.parametrize("name,mdi_res", [(n, r) for n, r, _ in CERTIFIED])
def test_squares_answer_what_the_pyramid_answers(name, mdi_res):
    """The culling asks the receiver's reach and each bucket's filter of the OR pyramid, or of
    the squares once built (whose answer, the OR of every bucket over the filter, also settles
    the receiver's narrower filters): squares never built and built before the first receiver
    give the same bits."""
    from mdi_comp import node

    result = run(getattr(scenes, name)(), threads=2, mdi_resolution=mdi_res)
    outs = {sq: aov_and_counts(result, node.NodeSettings(squares=sq))
            for sq in ("never", "first", "auto")}
    assert outs["never"] == outs["first"] == outs["auto"]
    with pytest.raises(MdiCompError, match="squares"):
        aov_and_counts(result, node.NodeSettings(squares="x"))


def test_seed_changes_noise_not_picture():
    scene = scenes.fence_under_rect()
    a = run(scene, seed=1).lights[0].flat
    b = run(scene, seed=1).lights[0].flat
    c = run(scene, seed=2).lights[0].flat
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() != c.tobytes()
    assert np.abs(a - c).mean() < 0.02


@pytest.mark.parametrize("buckets", [32, 64])
def test_memory_formula(buckets):
    scene = scenes.foliage(leaves=300)
    res = run(scene, buckets=buckets, mdi_resolution=256)
    st = res.lights[0].stats
    assert st["bytes"] == mdi_bytes(256, 256, buckets, st["depth_pixels"])
    assert st["bytes"] == 256 * 256 * (buckets // 8 + 8) + 4 * st["depth_pixels"]
    # The slopes (a float a depth pixel) and the steep masks (a mask a pixel).
    assert st["steep_bytes"] == steep_bytes(256, 256, buckets, st["depth_pixels"])
    assert st["steep_bytes"] == 256 * 256 * (buckets // 8) + 4 * st["depth_pixels"]
    assert st["max_layers"] >= 2 and st["mean_layers"] >= 1.0


def test_depths_that_would_not_fit_are_refused_before_allocating(monkeypatch):
    """The scan keeps the depth pixels it finds within 12 in 20 bytes of the memory left, and
    once counted the MDI's arrays are checked against what is left then: either way one line
    naming the flag, before the arrays exist."""
    from mdi_comp import memory
    from mdi_comp.lights import light_model
    from mdi_comp.mdi import build_mdi, fit_view

    sc = scenes.foliage(leaves=300)
    view = fit_view(light_model(sc.lights[0], np.zeros(3)), sc.triangles, 256)
    assert build_mdi(sc.triangles, view).depth.size > 1000
    monkeypatch.setattr(memory, "available_memory", lambda: 4000)
    with pytest.raises(MdiCompError, match=r"--mdi-resolution 256: the depth pixels need more "
                                           r"than 0\.0 GiB to scan"):
        build_mdi(sc.triangles, view)
    left = iter([1 << 40, 4000, 4000])  # plenty for the scan, then nothing for the arrays
    monkeypatch.setattr(memory, "available_memory", lambda: next(left))
    with pytest.raises(MdiCompError, match=r"--mdi-resolution 256 \(\d+ depth pixels\): needs"):
        build_mdi(sc.triangles, view)


def test_the_mdi_is_the_same_for_any_thread_count():
    """The scan's threads keep the depth pixels they find in any order; the placing sorts each
    layered depth pixel, so depths, slopes and masks come out bit for bit the same."""
    from mdi_comp.lights import light_model
    from mdi_comp.mdi import build_mdi, fit_view

    sc = scenes.foliage(leaves=600)
    view = fit_view(light_model(sc.lights[0], np.zeros(3)), sc.triangles, 256)
    one = build_mdi(sc.triangles, view, 32, 1)
    for threads in (2, 5):
        other = build_mdi(sc.triangles, view, 32, threads)
        for field in ("offset", "count", "mask", "depth", "slope", "steep"):
            assert np.array_equal(getattr(one, field), getattr(other, field)), (threads, field)
    assert (one.count > 1).sum() > 100  # deep pixels, whose order the sort restores


def test_foliage_makes_deep_layered_depth_pixels():
    res = run(scenes.foliage(leaves=600), mdi_resolution=256)
    assert res.lights[0].stats["max_layers"] >= 6


def test_samples_must_be_square():
    assert samples_per_axis(36) == 6
    for bad in (0, -4, 10, 35):
        with pytest.raises(MdiCompError, match="--samples"):
            samples_per_axis(bad)


def test_filter_weights_shapes():
    disk = filter_weights("disk", 8)
    assert disk.sum() / 64 == pytest.approx(np.pi / 4, abs=0.01)
    corners = filter_weights("corners", 8)
    assert corners[0, 0] == 1 and corners[4, 4] == 0 and corners.sum() == 36
    line = filter_weights("line", 7)
    assert line[3].sum() == 7 and line[0].sum() == 0
    assert filter_weights("box", 5).sum() == 25


def _growth(lx, ly, lz, half, base, size, nb):
    v = make_view(np.eye(4), -2.0, 2.0, 0.01, 0.01, 400, 400, True, 1e-3)
    r = np.zeros((), RECEIVER_DTYPE)
    r["lx"], r["ly"], r["lz"] = lx, ly, lz
    r["dist"] = np.sqrt(lx * lx + ly * ly + lz * lz)
    gx, gy = np.zeros(nb), np.zeros(nb)
    _core.growth_finite(r, v, half, half, 0, base, size, nb, gx, gy)
    return gx, gy


@pytest.mark.parametrize("theta_deg", [0.0, 20.0, 38.5])
def test_paper_closed_form_against_shell_intersection(theta_deg):
    """NOTES.md: the paper's screensize uses cos(theta); projecting exactly gives 1/cos(theta).
    The exact shell crossing must match the closed form times 1/cos^2(theta)."""
    t = np.radians(theta_deg)
    dx = 20.0
    gx, _ = _growth(dx * np.sin(t), 0.0, -dx * np.cos(t), 0.5, 4.0, 4.0, 4)
    for k in range(1, 4):
        dk = 4.0 + 4.0 * k
        paper = _core.growth_paper(1.0, np.tan(t), dx, dk, 0.01)
        assert gx[k] == pytest.approx(paper / np.cos(t) ** 2, rel=0.03), (k, gx[k], paper)


def test_growth_shrinks_toward_the_receiver():
    gx, gy = _growth(0.0, 0.0, -20.0, 1.0, 2.0, 2.0, 10)
    assert np.all(np.diff(gx[1:]) < 0) and np.allclose(gx, gy)


def test_buckets_must_be_32_or_64():
    with pytest.raises(MdiCompError, match="--buckets"):
        run(scenes.fence_under_rect(), buckets=16)


def test_receivers_behind_a_rect_light_are_dark():
    scene = scenes.box_under_rect()
    # Turn the light to face up: the ground now lies behind it.
    lt = scene.lights[0]
    m = lt.light_to_world.copy()
    m[1:3] = -m[1:3]
    lt.light_to_world = m
    res = run(scene)
    flat, alpha = res.lights[0].flat, res.alpha
    covered = alpha > 0.999
    assert np.allclose(flat[covered], 1.0)
