"""The unfiltered matchers (disparity_bm, disparity_sgbm) on a synthetic rectified pair whose
answer is known: a random-dot background at a known disparity with a large uniform block
over the image centre, and fresh sensor noise on every visit. Real OpenCV, small images."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from bodyx_eval.attributes import ATTRIBUTES, CentreRegion, PatchGrid, get_attribute
from bodyx_eval.errors import BodyxError

W, H = 320, 240
REGION = CentreRegion.centred(W, H, 8)   # (156, 116): 36 px inside an 80 px block at the centre
# f B / min_depth = 200 * 0.08 / 0.2 = 80 px: the default range is 80 for every stereo attribute.
CAMERAS = {"width": W, "height": H, "K": [[200.0, 0, 159.5], [0, 200.0, 119.5], [0, 0, 1]], "baseline": 0.08}
D = 8          # the scene's disparity, px
BLOCK = 80     # side of the uniform block, px
NOISE = 2.0    # sensor noise, grey levels
VISITS = 30
OFFSET, MARGIN = 20, 60   # the left image starts OFFSET columns into a scene MARGIN columns wider
SCENE = cv2.GaussianBlur(np.random.default_rng(0).uniform(0, 255, (H, W + MARGIN)), (3, 3), 0.7)


def rgb(grey: np.ndarray) -> np.ndarray:
    return np.repeat(np.clip(np.rint(grey), 0, 255).astype(np.uint8)[..., None], 3, axis=2)


def visit(n: int, block: bool = True, d: int = D) -> dict:
    """One visit of the rectified pair: the right image is the scene shifted by d px (the
    block, pasted into the scene, lies at the same disparity as its surround); the block
    moves by up to 4 px between visits and the noise is drawn afresh for each image."""
    rng = np.random.default_rng(1000 + n)
    scene = SCENE.copy()
    if block:
        dx, dy = rng.integers(-4, 5, 2)
        x0, y0 = OFFSET + (W - BLOCK) // 2 + dx, (H - BLOCK) // 2 + dy
        scene[y0:y0 + BLOCK, x0:x0 + BLOCK] = 128.0
    o = OFFSET
    left = scene[:, o:o + W] + rng.normal(0, NOISE, (H, W))
    right = scene[:, o + d:o + d + W] + rng.normal(0, NOISE, (H, W))
    return {"left_rgb": rgb(left), "right_rgb": rgb(right)}


def prepared(name: str, **params):
    attr = get_attribute(name, **params)
    attr.prepare(CAMERAS, REGION)
    return attr


def visits(name: str, block: bool, n: int = VISITS) -> tuple[np.ndarray, np.ndarray]:
    """((n,) values, (n,) failed) of the attribute over n visits."""
    attr = prepared(name)
    results = [attr.evaluate(visit(k, block), REGION) for k in range(n)]
    return np.array([v[0] for v, _ in results]), np.array([f for _, f in results])


def test_the_raw_matchers_are_registered_never_fail_and_share_disparitys_range():
    filtered = prepared("disparity")
    for name in ("disparity_bm", "disparity_sgbm"):
        attr = prepared(name)
        assert ATTRIBUTES[name].name == name and not attr.can_fail and attr.dim == 1
        assert attr.failure_range() is None
        assert attr.num_disparities == filtered.num_disparities == 80
        assert attr.params == {"num_disparities": 80, "min_depth": 0.2, "block_size": 5}   # after prepare
    with pytest.raises(BodyxError, match="block_size"):
        get_attribute("disparity_bm", block_size=3)   # StereoBM's smallest window is 5


def test_unfiltered_bm_on_a_uniform_block_returns_spread_out_disparities_not_a_failure():
    """The issue's test. Inside the block the SAD cost is sensor noise only, so its minimum
    lands anywhere in the 80 px range: the values spread over many px from visit to visit
    (~8 px std here), against ~0.02 px on the textured scene. The filtered `disparity`
    reports the same visits as failed matches instead."""
    block, failed = visits("disparity_bm", block=True)
    textured, failed_textured = visits("disparity_bm", block=False)
    assert not failed.any() and not failed_textured.any()
    assert np.isfinite(block).all() and np.isfinite(textured).all()
    spread, reference = block.std(ddof=1), textured.std(ddof=1)
    assert spread > 1.0 and spread > 4 * reference, (spread, reference)
    assert np.ptp(block) > 10.0   # spread over the range, not a few outliers around D
    _, filtered_failed = visits("disparity", block=True)
    assert filtered_failed.sum() >= 0.9 * VISITS


@pytest.mark.parametrize("name", ["disparity_bm", "disparity_sgbm"])
def test_no_patch_pixel_is_invalid_even_on_the_uniform_block(name):
    """With these settings OpenCV has no rule left that returns its invalid code (-16, -1 px)
    inside the region of interest: every patch pixel is a real match. (SGBM with
    disp12MaxDiff = -1 would fail this: OpenCV turns it into 1, a left-right check.)"""
    attr = prepared(name)
    for k in range(VISITS):
        disparity, valid = attr.patch_disparity(visit(k), REGION)
        assert valid.all() and (disparity >= 0).all()


def test_unfiltered_sgbm_never_fails_on_the_uniform_block_either():
    values, failed = visits("disparity_sgbm", block=True)
    assert not failed.any() and np.isfinite(values).all()
    assert ((values >= 0) & (values <= 80)).all()


@pytest.mark.parametrize("name", ["disparity_bm", "disparity_sgbm", "disparity"])
@pytest.mark.parametrize("d", [3, 8, 21])
def test_on_a_textured_patch_every_matcher_returns_the_shift(name, d):
    attr = prepared(name)
    for k in range(3):
        value, failed = attr.evaluate(visit(k, block=False, d=d), REGION)
        assert not failed and abs(value[0] - d) < 1.0, value


@pytest.mark.parametrize("name", ["disparity_bm", "disparity_sgbm"])
def test_measure_grid_of_a_raw_matcher_is_nan_outside_its_support_and_never_fails(name):
    attr, grid = prepared(name), PatchGrid(W, H, 8, 8)
    frame = visit(0)
    values, failed = attr.measure_grid(frame, grid)
    support = attr.grid_support(grid)
    assert values.shape == (grid.n, 1) and failed.shape == (grid.n,) and not failed.any()
    assert 0 < support.sum() < grid.n
    assert np.isnan(values[~support]).all() and np.isfinite(values[support]).all()
    centre = next(p for p in range(grid.n) if grid.region(p) == REGION)
    if name == "disparity_bm":   # BM is local: the whole-image match equals the region's one
        assert values[centre, 0] == attr.evaluate(frame, REGION)[0][0]


def test_raw_and_filtered_matches_kept_on_a_frame_never_share_an_entry():
    """The frame's memo of whole-image matches is keyed by rule and parameters: the two raw
    matchers have equal parameters and must not reuse each other's match, while
    match_failure reuses disparity's."""
    grid = PatchGrid(W, H, 8, 8)
    frame = visit(1)
    bm, sgbm = prepared("disparity_bm"), prepared("disparity_sgbm")
    disp, fail = prepared("disparity"), prepared("match_failure")
    shared = {name: a.measure_grid(frame, grid)[0] for name, a in
              (("bm", bm), ("sgbm", sgbm), ("disparity", disp), ("match_failure", fail))}
    assert len(frame["_stereo_matches"]) == 3   # bm, sgbm, and one for disparity + match_failure
    for name, a in (("bm", bm), ("sgbm", sgbm), ("disparity", disp)):
        fresh = {k: v for k, v in frame.items() if k != "_stereo_matches"}
        np.testing.assert_array_equal(shared[name], a.measure_grid(fresh, grid)[0])
    assert not np.array_equal(shared["bm"], shared["sgbm"], equal_nan=True)
