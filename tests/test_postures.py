"""Head postures (generate/postures.py): uniform sampling is unchanged, the lattice mode
visits cell centres, gaze jitter stays in its box and, at the cell width, is uniform.

Pure numpy: nothing is rendered."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from generate.camera import intrinsics
from generate.config import ConfigError, build_config
from generate.postures import cell_width_px, head_posture
from generate.robot import HEAD_JOINTS

PAN, TILT = HEAD_JOINTS


def focal(cfg) -> float:
    return float(intrinsics(cfg.camera)[1, 1])


def lattice_cfg(jitter_px: float, lattice=(12, 12)):
    return build_config("paper", overrides={"robot.postures": "lattice", "robot.lattice": list(lattice),
                                            "robot.gaze_jitter_px": jitter_px})


def centres(lo: float, hi: float, n: int) -> np.ndarray:
    width = (hi - lo) / n
    return np.array([lo + (k + 0.5) * width for k in range(n)])


def draw(cfg, n: int, seed: int = 0) -> np.ndarray:
    """(n, 2) pan, tilt of n consecutive frames from one seeded stream."""
    rng = np.random.default_rng(seed)
    out = np.empty((n, 2))
    for i in range(n):
        posture = head_posture(cfg, rng)
        assert set(posture) == {PAN, TILT}
        out[i] = posture[PAN], posture[TILT]
    return out


def test_uniform_consumes_the_rng_exactly_as_before():
    """`uniform` = pan then tilt from the episode stream, frame after frame: old datasets stay valid."""
    cfg = build_config("paper")
    assert cfg.robot.postures == "uniform"
    r = cfg.robot
    for seed in (0, 1, 12345):
        rng, rng2 = np.random.default_rng(seed), np.random.default_rng(seed)
        for _ in range(500):
            expected = {PAN: rng2.uniform(*r.pan_range), TILT: rng2.uniform(*r.tilt_range)}
            assert head_posture(cfg, rng) == expected
        # and the streams are still in step afterwards (nothing extra was consumed)
        assert rng.random() == rng2.random()


def test_lattice_without_jitter_visits_exactly_the_cell_centres():
    cfg = lattice_cfg(0)
    r = cfg.robot
    pan_c, tilt_c = centres(*r.pan_range, 12), centres(*r.tilt_range, 12)
    p = draw(cfg, 5000, seed=1)
    assert set(p[:, 0]) <= set(pan_c), "a pan value is not a lattice centre"
    assert set(p[:, 1]) <= set(tilt_c), "a tilt value is not a lattice centre"
    cells = {(float(a), float(b)) for a, b in p}
    assert cells == {(float(a), float(b)) for a in pan_c for b in tilt_c}  # all 144 centres appear


@pytest.mark.parametrize("jitter_px", [2.0, 10.0])
def test_lattice_jitter_stays_in_its_box_and_fills_it(jitter_px):
    cfg = lattice_cfg(jitter_px)
    r, f = cfg.robot, focal(cfg)
    half = jitter_px / 2 / f
    for axis, (lo, hi) in enumerate((r.pan_range, r.tilt_range)):
        width = (hi - lo) / 12
        assert jitter_px / f < width  # the case under test: jitter smaller than a cell
        c = centres(lo, hi, 12)
        values = draw(cfg, 4000, seed=2)[:, axis]
        offset = values - c[np.argmin(np.abs(values[:, None] - c[None, :]), axis=1)]
        assert np.abs(offset).max() <= half + 1e-12
        assert np.abs(offset).max() > 0.98 * half  # the offsets use the box ...
        assert np.mean(offset > 0) == pytest.approx(0.5, abs=0.05)  # ... symmetrically
        assert np.all(values >= lo) and np.all(values <= hi)


@pytest.mark.parametrize("jitter_px", ["width", 1000.0])
def test_lattice_jitter_at_cell_width_is_uniform_over_the_range(jitter_px):
    base = build_config("paper")
    f = focal(base)
    if jitter_px == "width":  # the larger of the two cell widths: both axes capped at their width
        jitter_px = max(cell_width_px(base))
    cfg = lattice_cfg(jitter_px)
    r = cfg.robot
    p = draw(cfg, 20000, seed=3)
    for axis, (lo, hi) in enumerate((r.pan_range, r.tilt_range)):
        assert jitter_px / f >= (hi - lo) / 12 - 1e-12
        res = stats.kstest(p[:, axis], stats.uniform(loc=lo, scale=hi - lo).cdf)
        assert res.pvalue > 1e-3, (axis, res)
        assert p[:, axis].min() >= lo and p[:, axis].max() <= hi


def test_lattice_without_jitter_is_not_uniform():
    """The contrast that gives the KS test above its teeth."""
    cfg = lattice_cfg(0)
    r = cfg.robot
    p = draw(cfg, 20000, seed=3)
    for axis, (lo, hi) in enumerate((r.pan_range, r.tilt_range)):
        res = stats.kstest(p[:, axis], stats.uniform(loc=lo, scale=hi - lo).cdf)
        assert res.pvalue < 1e-6, (axis, res)


def test_cell_width_px_paper_preset():
    cfg = build_config("paper")
    r, f = cfg.robot, focal(cfg)
    expected = ((r.pan_range[1] - r.pan_range[0]) / r.lattice[0] * f,
                (r.tilt_range[1] - r.tilt_range[0]) / r.lattice[1] * f)
    assert cell_width_px(cfg) == pytest.approx(expected, rel=1e-12)
    # also follows the lattice setting
    coarse = build_config("paper", overrides={"robot.lattice": [6, 3]})
    assert cell_width_px(coarse) == pytest.approx((expected[0] * 2, expected[1] * 4), rel=1e-12)


@pytest.mark.parametrize("overrides, key", [
    ({"robot.postures": "spiral"}, "robot.postures"),
    ({"robot.postures": "lattice", "robot.gaze_jitter_px": -1}, "robot.gaze_jitter_px"),
    ({"robot.gaze_jitter_px": -1}, "robot.gaze_jitter_px"),
    ({"robot.gaze_jitter_px": 4}, "robot.gaze_jitter_px"),  # jitter while postures is uniform
    ({"robot.postures": "lattice", "robot.lattice": [0, 12]}, "robot.lattice"),
    ({"robot.lattice": [0, 12]}, "robot.lattice"),
])
def test_config_validation_names_the_key(overrides, key):
    with pytest.raises(ConfigError, match=f"'{key}'"):
        build_config("paper", overrides=overrides)


def test_valid_lattice_config_is_accepted():
    cfg = build_config("paper", overrides={"robot.postures": "lattice", "robot.gaze_jitter_px": 4,
                                           "robot.lattice": [1, 1]})
    assert cfg.robot.postures == "lattice" and cfg.robot.gaze_jitter_px == 4.0 and cfg.robot.lattice == (1, 1)
