"""Each attribute on synthetic images whose answer is known."""

from __future__ import annotations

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
from bodyx_eval.errors import BodyxError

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
def test_every_attribute_returns_a_finite_float64_vector_of_its_dim(name):
    attr = prepared(name)
    frame = random_dot_pair(5)
    x = attr(frame, REGION)
    assert x.dtype == np.float64 and x.shape == (attr.dim,) and np.isfinite(x).all()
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
def test_disparity_fails_explicitly_on_an_untextured_pair(matcher):
    rng = np.random.default_rng(1)
    frame = {
        "left_rgb": rgb(128 + rng.normal(0, 2.0, (H, W))),  # sensor noise only, no texture
        "right_rgb": rgb(128 + rng.normal(0, 2.0, (H, W))),
    }
    attr = prepared("disparity", matcher=matcher, failed_value=0.0)
    value, failed = attr.evaluate(frame, REGION)
    assert failed and value[0] == 0.0
    # the call interface returns the same sentinel
    assert attr(frame, REGION)[0] == 0.0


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


# --- edge direction --------------------------------------------------------------------
@pytest.mark.parametrize("phi", np.deg2rad([0, 20, 45, 90, 133, 170]))
def test_edge_direction_recovers_the_angle_and_ignores_pi(phi):
    attr = prepared("edge")
    e = attr(edge_frame(phi), REGION)
    e_flipped = attr(edge_frame(phi + np.pi), REGION)
    np.testing.assert_allclose(e, e_flipped, atol=1e-9)  # phi and phi + pi: the same edge
    assert np.linalg.norm(e) > 0.9  # a single straight edge is fully coherent
    err = abs((EdgeDirection.angle(e) - phi + np.pi / 2) % np.pi - np.pi / 2)
    assert err < np.deg2rad(2.0)


def test_edge_variance_is_zero_across_pi_and_large_for_random_directions():
    attr = prepared("edge")
    same = np.stack([attr(edge_frame(0.3 + k * np.pi), REGION) for k in range(4)])
    assert ((same - same.mean(axis=0)) ** 2).sum(axis=1).mean() < 1e-12
    angles = np.linspace(0, np.pi, 8, endpoint=False)
    spread = np.stack([attr(edge_frame(a), REGION) for a in angles])
    assert ((spread - spread.mean(axis=0)) ** 2).sum(axis=1).mean() > 0.8


def test_edge_of_a_uniform_patch_is_no_direction():
    np.testing.assert_array_equal(prepared("edge")(uniform_frame(), REGION), [0.0, 0.0])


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
