"""The node against ground truth: distributed ray tracing against the real triangles.

Tolerances (interior pixels, 160 x 96, MDI 1024^2, 32 buckets, 36 rays):
mean absolute error <= 0.02, light leaks (truth >= 0.98, ours <= 0.5) <= 0.2 %, acne (truth <=
0.02, ours >= 0.5) <= 0.2 %, and the same with 64 buckets (64-bit bitmasks, a path of its own
through the culling and the rays). The issue's acceptance bound is 0.03 MAE at 480 x 270.
"""

from __future__ import annotations

import pytest
import scenes

from mdi_comp.metrics import interior_pixels

MAE, LEAKS, ACNE = 0.02, 0.002, 0.002

CASES = ["edge_over_plane", "box_under_rect", "slanted_wall", "grazing_plane", "fence_under_rect",
         "foliage"]


@pytest.mark.parametrize("buckets", [32, 64])
@pytest.mark.parametrize("name", CASES)
def test_matches_ground_truth(measure, name, buckets):
    figures, result, _ = measure(name, getattr(scenes, name)(), buckets=buckets)
    assert result.lights[0].stats["buckets"] == buckets
    assert figures["pixels"] > 5000
    assert figures["mae"] <= MAE, figures
    assert figures["leak_rate"] <= LEAKS, figures
    assert figures["acne_rate"] <= ACNE, figures


def test_shadow_is_visible_in_every_case(measure):
    """Each case must hold real shadow, or the bounds above would prove nothing."""
    for name in CASES:
        _, result, truth = measure(name, getattr(scenes, name)())
        shadowed = (truth["shadow"] > 0.5).mean()
        assert 0.01 < shadowed < 0.9, (name, shadowed)


def test_slanted_wall_does_not_leak_at_low_mdi_resolution(measure):
    """Fig. 1: at a 256^2 MDI the wall's depth jumps over several buckets per pixel; the
    bucket boundaries must still stop the rays."""
    figures, _, _ = measure("slanted_wall", scenes.slanted_wall(), mdi_resolution=256)
    assert figures["leak_rate"] <= LEAKS, figures


def test_grazing_light_has_no_acne(measure):
    figures, _, truth = measure("grazing_plane_2deg", scenes.grazing_plane(elevation=2.0))
    assert figures["acne_rate"] <= ACNE, figures


def test_more_samples_do_not_hurt(measure):
    coarse, _, _ = measure("fence_under_rect", scenes.fence_under_rect(), samples=9)
    fine, _, _ = measure("fence_under_rect", scenes.fence_under_rect(), samples=64)
    assert fine["mae"] <= coarse["mae"] + 1e-3, (coarse, fine)


def test_denoise_lowers_penumbra_error_at_few_samples(measure):
    """The opt-in wavelet post-process (measured: 0.0125 -> 0.0115 MAE at 9 rays on the fence)."""
    raw, _, _ = measure("fence_under_rect", scenes.fence_under_rect(), samples=9)
    den, res, _ = measure("fence_under_rect", scenes.fence_under_rect(), samples=9, denoise=True)
    assert den["mae"] < raw["mae"], (raw, den)
    one = measure("fence_under_rect", scenes.fence_under_rect(), samples=9, denoise=True)
    assert one[1].lights[0].flat.tobytes() == res.lights[0].flat.tobytes()
    assert (res.lights[0].flat[res.alpha == 0] == 0).all()


def test_slab_sides_keep_a_wide_light_out_of_a_closed_room(measure):
    """The paper's §5 leak, measured: under a light wider than a closed room, rays that move
    tens of MDI pixels per bucket step over the steep walls when only the boundary crossings
    (the paper's §3.2) or the depth pixels themselves (nobuckets) are tested. Testing every
    voxel the ray passes keeps the floor dark (measured at 160 x 96: leaks 0 against 100 % for
    both, MAE 0.022 against 0.76 and 0.83; the residual is the floor next to the walls, where a
    ray meets the wall inside the receiver's own two buckets)."""
    scene = scenes.closed_room_under_rect()
    ours, _, truth = measure("closed_room", scene)
    paper, _, _ = measure("closed_room", scene, slab_sides=False)
    raw, _, _ = measure("closed_room", scene, method="nobuckets")
    assert (truth["shadow"] >= 0.98).mean() > 0.99  # the whole floor is umbra
    assert ours["leak_rate"] == 0.0 and ours["mae"] < 0.04
    assert paper["leak_rate"] > 0.9 and raw["leak_rate"] > 0.9


def test_buckets_keep_light_out_of_the_umbra_better_than_raw_depth_pixels(measure):
    """The paper's Fig. 1 claim, measured: under closed blinds of steep slats, rays tested
    against the depth pixels directly (nobuckets) let light into the umbra; the blocker images
    do not (measured at 160 x 96: umbra light 0.0004 against 0.0124; MAE 0.0192 against
    0.0361). No pixel falls below 0.5 (the strict leak rate stays 0 for both)."""
    scene = scenes.louvers_under_rect()
    mdi, _, truth = measure("louvers", scene)
    raw, _, _ = measure("louvers", scene, method="nobuckets")
    assert (truth["shadow"] >= 0.98).mean() > 0.5  # mostly umbra
    assert mdi["umbra_light"] < 0.002 < raw["umbra_light"]
    assert mdi["mae"] < raw["mae"]


def test_steep_masks_keep_leaves_from_widening(measure):
    """A porous canopy under a square light whose edge rays move about two MDI pixels a bucket.
    Testing every surface at every pixel of a run widens each leaf by the run (the shadow too
    dark); with the MDI's steep masks a flat leaf is tested at the run's middle pixel only.
    Measured at 160 x 96: bias +0.035 -> +0.009, MAE 0.051 -> 0.044 (the rest is the penumbra
    noise of 36 rays), no leak either way."""
    scene = scenes.canopy_under_rect()
    steep, result, truth = measure("canopy_under_rect", scene)
    every, _, _ = measure("canopy_under_rect", scene, steep_masks=False)
    assert result.lights[0].stats["steep_bytes"] > 0
    assert (truth["shadow"] > 0.5).mean() > 0.2
    assert every["bias"] > 0.025, every
    assert abs(steep["bias"]) < 0.5 * every["bias"], (steep, every)
    assert steep["mae"] < every["mae"] - 0.003, (steep, every)
    assert steep["leak_rate"] <= LEAKS and every["leak_rate"] <= LEAKS


def _slats_mae(measure, roll, **options):
    """The node's MAE on the slats against an area-sampled truth (8 x 8 primary rays a pixel, as
    the node's footprint samples the pixel's area), at 96 x 64."""
    figures, result, truth = measure(f"slats_roll_{roll:g}", scenes.slats_under_sun(roll=roll),
                                     truth_rays=(16, 8), resolution=(96, 64), **options)
    assert figures["pixels"] > 4000
    mask = interior_pixels(result.alpha, truth["interior"])
    assert 0.3 < truth["shadow"][mask].mean() < 0.7  # stripes: about half in shadow
    return figures["mae"]


def test_samples_cover_the_transformed_pixel_not_its_box(measure):
    """A camera pixel seen turned in the MDI is sampled on its own parallelogram: the paper's
    bounding box, up to twice its area, blurred fine stripes (flat slats under a sun, camera
    rolled 30 degrees: MAE 0.097 against an area-sampled truth; 0.050 on the parallelogram)."""
    assert _slats_mae(measure, 30.0) <= 0.07


def test_independent_rays_sharpen_stripes_as_wide_as_a_pixel(measure):
    """The paper's correlated rays spread a pixel's crossings over its footprint plus the
    penumbra, not the two convolved: stripes under two pixels wide under a sun whose penumbra is
    two thirds of a pixel measured 0.060 (correlated) and 0.032 (independent)."""
    correlated = _slats_mae(measure, 0.0)  # the two share one truth
    independent = _slats_mae(measure, 0.0, independent_rays=True)
    assert independent <= 0.045 and independent < 0.75 * correlated, (correlated, independent)
