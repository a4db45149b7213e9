"""Each attribute on synthetic images whose answer is known."""

from __future__ import annotations

import inspect

import cv2
import numpy as np
import pytest

from bodyx_eval.attributes import (
    ATTRIBUTES,
    PAPER_ATTRIBUTES,
    CentreRegion,
    get_attribute,
)
from bodyx_eval.attributes.edge import EdgeDirection
from bodyx_eval.attributes.edge_tensor import EdgeTensor
from bodyx_eval.errors import BodyxError
from bodyx_eval.variance import CellWelford

W, H = 96, 72
REGION = CentreRegion.centred(W, H, 8)
CAMERAS = {"width": W, "height": H, "K": [[62.35, 0, 47.5], [0, 62.35, 35.5], [0, 0, 1]], "baseline": 0.08}


def rgb(grey: np.ndarray) -> np.ndarray:
    return np.repeat(np.clip(np.rint(grey), 0, 255).astype(np.uint8)[..., None], 3, axis=2)


def random_dot_pair(d: int, seed: int = 0, noise: float = 0.0) -> dict:
    """A random-dot stereo pair: the right image is the left one shifted left by d px."""
    rng = np.random.default_rng(seed)
    base = cv2.GaussianBlur(rng.uniform(0, 255, (H, W + 60)), (3, 3), 0.7)
    left = base[:, 20 : 20 + W] + rng.normal(0, noise, (H, W))
    right = base[:, 20 + d : 20 + d + W] + rng.normal(0, noise, (H, W))
    return {"left_rgb": rgb(left), "right_rgb": rgb(right)}


def uniform_frame(value: tuple[int, int, int] = (120, 130, 140)) -> dict:
    img = np.empty((H, W, 3), dtype=np.uint8)
    img[:] = value
    return {"left_rgb": img, "right_rgb": img.copy()}


def edge_frame(phi: float, contrast: float = 120.0) -> dict:
    """A smooth straight edge through the patch centre along direction phi (x right, y down)."""
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    cx, cy = (W - 1) / 2, (H - 1) / 2
    signed = -(x - cx) * np.sin(phi) + (y - cy) * np.cos(phi)  # distance across the edge
    return {"left_rgb": rgb(128 + 0.5 * contrast * np.tanh(signed / 1.5))}


def noise_pair(seed: int, sigma: float = 2.0) -> dict:
    """Sensor noise only, no texture: stereo matching must fail."""
    rng = np.random.default_rng(seed)
    return {"left_rgb": rgb(128 + rng.normal(0, sigma, (H, W))), "right_rgb": rgb(128 + rng.normal(0, sigma, (H, W)))}


def observing_variance(vectors) -> float:
    x = np.asarray(vectors, dtype=np.float64)
    return float(((x - x.mean(axis=0)) ** 2).sum(axis=1).mean())


def prepared(name: str, **params):
    attr = get_attribute(name, **params)
    attr.prepare(CAMERAS, REGION)
    return attr


# --- registry and region ---------------------------------------------------------------
def test_registry_holds_the_paper_attributes_and_at_least_two_more():
    assert set(PAPER_ATTRIBUTES) <= set(ATTRIBUTES)
    assert len(set(ATTRIBUTES) - set(PAPER_ATTRIBUTES)) >= 2
    for name, cls in ATTRIBUTES.items():
        assert cls.name == name and cls.describe() and cls.columns


@pytest.mark.parametrize("name", sorted(ATTRIBUTES))
@pytest.mark.parametrize("textured", [True, False])
def test_every_attribute_returns_a_float64_vector_of_its_dim_finite_unless_failed(name, textured):
    attr = prepared(name)
    frame = random_dot_pair(5) if textured else noise_pair(4)
    value, failed = attr.evaluate(frame, REGION)
    x = attr(frame, REGION)
    assert x.dtype == np.float64 and x.shape == (attr.dim,)
    np.testing.assert_array_equal(x, value)
    if failed:  # NaN only together with failed=True, and only for attributes that can fail
        assert attr.can_fail and np.isnan(x).all()
    else:
        assert np.isfinite(x).all()
    if textured:
        assert not failed
    assert (attr.failure_range() is None) == (not attr.can_fail)
    assert set(attr.columns) <= set(frame)


def test_get_attribute_rejects_unknown_names_and_parameters():
    with pytest.raises(BodyxError, match="unknown attribute 'nope'"):
        get_attribute("nope")
    with pytest.raises(BodyxError, match="unknown parameter"):
        get_attribute("luminance", size=3)
    with pytest.raises(BodyxError, match="matcher"):
        get_attribute("disparity", matcher="magic")


def test_centre_region_is_centred_on_the_principal_point_and_refuses_to_overflow():
    r = CentreRegion.centred(96, 72, 8)
    assert (r.x0, r.y0, r.width, r.height) == (44, 32, 8, 8)
    assert r.x0 + (r.width - 1) / 2 == (96 - 1) / 2
    img = np.zeros((72, 96))
    assert r.crop(img, pad=2).shape == (12, 12)
    with pytest.raises(BodyxError):
        CentreRegion.centred(96, 72, 100)
    with pytest.raises(BodyxError):
        CentreRegion(0, 0, 8, 8).crop(img, pad=1)


# --- disparity -------------------------------------------------------------------------
@pytest.mark.parametrize("matcher", ["sgbm", "bm"])
@pytest.mark.parametrize("d", [0, 4, 9, 17, 26])
def test_disparity_of_a_shifted_random_dot_pair_is_the_shift(matcher, d):
    attr = prepared("disparity", matcher=matcher)
    value, failed = attr.evaluate(random_dot_pair(d, noise=1.0), REGION)
    assert not failed
    assert value[0] == pytest.approx(d, abs=0.25)


@pytest.mark.parametrize("matcher", ["sgbm", "bm"])
def test_disparity_reports_a_failure_on_an_untextured_pair_and_fills_nothing_in(matcher):
    frame = noise_pair(1)
    attr = prepared("disparity", matcher=matcher)
    value, failed = attr.evaluate(frame, REGION)
    assert failed and value.shape == (1,) and np.isnan(value[0])
    # the call interface and measure say the same
    assert np.isnan(attr(frame, REGION)[0]) and np.isnan(attr.measure(frame, REGION)[0])
    with pytest.raises(BodyxError, match="unknown parameter"):
        get_attribute("disparity", failed_value=0.0)


def test_disparity_failure_range_is_its_search_range_after_prepare():
    attr = get_attribute("disparity", min_depth=0.5)
    with pytest.raises(RuntimeError, match="prepare"):
        attr.failure_range()
    attr.prepare(CAMERAS, REGION)
    assert attr.failure_range() == (0.0, float(attr.num_disparities)) == (0.0, 16.0)
    assert prepared("luminance").failure_range() is None


# --- match failure ---------------------------------------------------------------------
@pytest.mark.parametrize("matcher", ["sgbm", "bm"])
def test_match_failure_is_one_on_an_untextured_pair_and_zero_on_a_textured_one(matcher):
    attr = prepared("match_failure", matcher=matcher)
    assert not attr.can_fail and attr.dim == 1 and attr.failure_range() is None
    assert attr.evaluate(noise_pair(1), REGION) == (pytest.approx([1.0]), False)
    np.testing.assert_array_equal(attr(noise_pair(1), REGION), [1.0])
    np.testing.assert_array_equal(attr(random_dot_pair(7, noise=1.0), REGION), [0.0])


def test_match_failure_follows_disparitys_rule_and_parameters():
    assert inspect.signature(ATTRIBUTES["match_failure"].__init__).parameters.keys() == \
        inspect.signature(ATTRIBUTES["disparity"].__init__).parameters.keys()
    params = {"matcher": "bm", "texture_threshold": 0.0, "min_valid_fraction": 0.3, "min_depth": 0.5}
    mf, disp = prepared("match_failure", **params), prepared("disparity", **params)
    assert mf.params == disp.params
    for frame in (noise_pair(2), noise_pair(3, sigma=6.0), random_dot_pair(4)):
        assert mf(frame, REGION)[0] == float(disp.evaluate(frame, REGION)[1])


def test_match_failure_variance_is_the_bernoulli_variance_of_the_failure_share():
    attr = prepared("match_failure")
    frames = [noise_pair(10 + k) for k in range(3)] + [random_dot_pair(k, seed=k) for k in range(7)]
    welford = CellWelford(n_cells=2, dim=1)
    for frame in frames:
        welford.update(0, attr(frame, REGION))
    for frame in frames[:3]:  # a cell on which matching always fails
        welford.update(1, attr(frame, REGION))
    f = 3 / 10
    np.testing.assert_allclose(welford.variance(), [f * (1 - f), 0.0], atol=1e-12)


def test_disparity_texture_threshold_is_what_rejects_noise():
    rng = np.random.default_rng(2)
    frame = {"left_rgb": rgb(128 + rng.normal(0, 2.0, (H, W))), "right_rgb": rgb(128 + rng.normal(0, 2.0, (H, W)))}
    _, valid = prepared("disparity").patch_disparity(frame, REGION)
    _, valid_ungated = prepared("disparity", texture_threshold=0.0).patch_disparity(frame, REGION)
    assert valid.sum() == 0 and valid_ungated.sum() > 0


def test_disparity_range_follows_the_calibration_and_fits_the_image():
    attr = prepared("disparity", min_depth=0.5)  # f B / Z = 62.35 * 0.08 / 0.5 = 9.98 px
    assert attr.num_disparities == 16
    attr = prepared("disparity", min_depth=0.01)  # 499 px would not fit: capped
    assert attr.num_disparities % 16 == 0 and attr.num_disparities <= REGION.x0
    wide = prepared("disparity", num_disparities=64)
    with pytest.raises(BodyxError, match="does not fit"):
        wide.evaluate(random_dot_pair(3), REGION)


# --- luminance, chroma -----------------------------------------------------------------
def test_luminance_is_the_bt601_grey_of_every_patch_pixel():
    frame = uniform_frame((200, 100, 50))
    x = prepared("luminance")(frame, REGION)
    assert x.shape == (64,)
    np.testing.assert_allclose(x, 0.299 * 200 + 0.587 * 100 + 0.114 * 50)
    assert get_attribute("luminance").output_dim(CentreRegion.centred(W, H, 16)) == 256


def test_luminance_of_a_uniform_patch_has_zero_variance_and_a_texture_does_not():
    attr = prepared("luminance")
    same = np.stack([attr(uniform_frame(), REGION) for _ in range(5)])
    assert ((same - same.mean(axis=0)) ** 2).sum(axis=1).mean() == 0.0
    shifted = np.stack([attr(random_dot_pair(0, seed=s), REGION) for s in range(5)])
    assert ((shifted - shifted.mean(axis=0)) ** 2).sum(axis=1).mean() > 100.0


def test_chroma_of_grey_is_zero_and_of_red_is_positive_v():
    attr = prepared("chroma")
    np.testing.assert_allclose(attr(uniform_frame((90, 90, 90)), REGION), [0.0, 0.0], atol=1e-9)
    u, v = attr(uniform_frame((255, 0, 0)), REGION)
    y = 0.299 * 255
    assert u == pytest.approx(0.492 * (0 - y)) and v == pytest.approx(0.877 * (255 - y))


# --- edge direction (edge: the paper's mean orientation; edge_tensor: coherence-weighted) ---
EDGES = ("edge", "edge_tensor")


@pytest.mark.parametrize("name", EDGES)
@pytest.mark.parametrize("phi", np.deg2rad([0, 20, 45, 90, 133, 170]))
def test_edge_direction_recovers_the_angle_and_ignores_pi(name, phi):
    attr = prepared(name)
    e = attr(edge_frame(phi), REGION)
    e_flipped = attr(edge_frame(phi + np.pi), REGION)
    np.testing.assert_allclose(e, e_flipped, atol=1e-9)  # phi and phi + pi: the same edge
    assert np.linalg.norm(e) > 0.9  # a single straight edge is fully coherent
    err = abs((ATTRIBUTES[name].angle(e) - phi + np.pi / 2) % np.pi - np.pi / 2)
    assert err < np.deg2rad(2.0)


@pytest.mark.parametrize("phi", np.deg2rad([0, 20, 45, 90, 133, 170]))
def test_edge_is_the_unit_doubled_angle_vector_of_a_straight_edge(phi):
    attr = prepared("edge")
    e = attr(edge_frame(phi), REGION)
    assert np.linalg.norm(e) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(e, [np.cos(2 * phi), np.sin(2 * phi)], atol=0.05)
    np.testing.assert_allclose(attr(edge_frame(phi + np.pi), REGION), e, atol=1e-9)


@pytest.mark.parametrize("phi", np.deg2rad([0, 20, 45, 90, 133, 170]))
def test_edge_does_not_depend_on_contrast(phi):
    attr = prepared("edge")
    low, high = attr(edge_frame(phi, contrast=30.0), REGION), attr(edge_frame(phi, contrast=240.0), REGION)
    assert np.linalg.norm(low) == pytest.approx(1.0) and np.linalg.norm(high) == pytest.approx(1.0)
    np.testing.assert_allclose(low, high, atol=0.05)  # equal up to the 8-bit rounding of the edge


def test_noise_has_a_random_mean_orientation_under_edge_but_a_small_vector_under_edge_tensor():
    # A patch without structure: `edge` sees a random orientation per draw (world-like),
    # `edge_tensor` a near-zero vector per draw, i.e. a low variance (the difference
    # that made `edge` follow the paper's unweighted mean).
    rng = np.random.default_rng(5)
    draws = [{"left_rgb": rgb(128 + rng.normal(0, 20.0, (H, W)))} for _ in range(60)]
    edge, tensor = prepared("edge"), prepared("edge_tensor")
    assert observing_variance([edge(f, REGION) for f in draws]) > 0.5
    assert observing_variance([tensor(f, REGION) for f in draws]) < 0.15


def test_edge_skips_pixels_without_gradient():
    # A vertical step in one corner of the patch: the flat rest of the patch has no
    # orientation, so the mean is the step's orientation at full length.
    g = np.full((H, W), 100.0)
    g[:, REGION.x0 + 6 :] = 160.0
    e = prepared("edge")({"left_rgb": rgb(g)}, REGION)
    np.testing.assert_allclose(e, [np.cos(np.pi), np.sin(np.pi)], atol=1e-12)  # phi = 90 deg


@pytest.mark.parametrize("name", EDGES)
def test_edge_variance_is_zero_across_pi_and_large_for_random_directions(name):
    attr = prepared(name)
    same = np.stack([attr(edge_frame(0.3 + k * np.pi), REGION) for k in range(4)])
    assert ((same - same.mean(axis=0)) ** 2).sum(axis=1).mean() < 1e-12
    angles = np.linspace(0, np.pi, 8, endpoint=False)
    spread = np.stack([attr(edge_frame(a), REGION) for a in angles])
    assert ((spread - spread.mean(axis=0)) ** 2).sum(axis=1).mean() > 0.8


@pytest.mark.parametrize("name", EDGES)
def test_edge_of_a_uniform_patch_is_no_direction(name):
    np.testing.assert_array_equal(prepared(name)(uniform_frame(), REGION), [0.0, 0.0])


def test_edge_classes_keep_the_angle_helper_and_period():
    for cls in (EdgeDirection, EdgeTensor):
        assert cls.period == np.pi and cls.fixed_dim == 2
        assert cls.angle(np.array([np.cos(2.4), np.sin(2.4)])) == pytest.approx(1.2)


# --- extensions ------------------------------------------------------------------------
def test_colour_histogram_is_normalized_soft_and_one_hot_at_a_bin_centre():
    attr = prepared("colour_histogram", bins=8)
    x = attr(random_dot_pair(0), REGION).reshape(3, 8)
    np.testing.assert_allclose(x.sum(axis=1), 1.0)
    centre = int((2 + 0.5) * 32)  # bin 2's centre, 80
    one_hot = attr(uniform_frame((centre, centre, centre)), REGION).reshape(3, 8)
    np.testing.assert_allclose(one_hot[:, 2], 1.0)
    between = attr(uniform_frame((96, 96, 96)), REGION).reshape(3, 8)  # halfway between bins 2 and 3
    np.testing.assert_allclose(between[:, 2:4], 0.5)


def test_gradient_energy_of_a_ramp_is_its_slope_and_of_a_flat_patch_zero():
    attr = prepared("gradient_energy")
    x = np.arange(W, dtype=np.float64)[None, :].repeat(H, axis=0)
    assert attr({"left_rgb": rgb(3.0 * x)}, REGION)[0] == pytest.approx(3.0)
    assert attr(uniform_frame(), REGION)[0] == 0.0


def test_lbp_is_a_histogram_invariant_to_monotonic_grey_changes():
    attr = prepared("lbp")
    rng = np.random.default_rng(3)
    grey = rng.integers(0, 100, (H, W)).astype(np.float64)
    x = attr({"left_rgb": rgb(grey)}, REGION)
    assert x.shape == (10,) and x.sum() == pytest.approx(1.0)
    np.testing.assert_array_equal(x, attr({"left_rgb": rgb(2 * grey + 10)}, REGION))
    flat = attr(uniform_frame(), REGION)  # every neighbour >= centre: all ones, label 8
    np.testing.assert_array_equal(flat, np.eye(10)[8])
