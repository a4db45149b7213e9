"""Posture cells from an uninterpreted joint matrix."""

from __future__ import annotations

import inspect
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bodyx_eval.cells import PostureCells
from bodyx_eval.dataset import Dataset
from bodyx_eval.errors import BodyxError
from bodyx_eval.quantizer import (
    QUANTIZERS,
    GridQuantizer,
    detect_varying,
    get_quantizer,
)


def joints_with(varying_at: list[int], n_joints: int = 6, n: int = 500, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    joints = np.tile(rng.uniform(-1, 1, n_joints), (n, 1))  # held still ...
    joints += rng.normal(0, 1e-4, joints.shape)  # ... up to encoder noise
    for j in varying_at:
        joints[:, j] = rng.uniform(-0.9, 0.9, n)
    return joints


@pytest.mark.parametrize("varying_at", [[0, 1], [2, 5], [1, 3, 4]])
def test_varying_joints_are_found_from_the_data_wherever_they_are(varying_at):
    joints = joints_with(varying_at)
    assert detect_varying(joints) == varying_at
    perm = np.random.default_rng(1).permutation(joints.shape[1])
    assert detect_varying(joints[:, perm]) == sorted(int(np.flatnonzero(perm == j)[0]) for j in varying_at)
    assert get_quantizer("grid").fit(joints).varying_joints == varying_at


def test_the_quantizer_never_sees_joint_names(tiny_dataset, tmp_path):
    """Behaviour, not source text: the same dataset with its joints renamed and their
    names permuted in the manifest (the column order unchanged) gets the same posture cell
    for every frame, from the dataset all the way to the cells."""
    copy = Path(shutil.copytree(tiny_dataset, tmp_path / "renamed"))
    manifest = json.loads((copy / "manifest.json").read_text())
    joints = manifest["robot"]["joints"]
    names = [j["name"] for j in joints][::-1]
    for joint, name in zip(joints, names):
        joint["name"] = f"j_{name}"
    (copy / "manifest.json").write_text(json.dumps(manifest))
    original = PostureCells.learn(Dataset.open(tiny_dataset), "grid", None, None)
    renamed = PostureCells.learn(Dataset.open(copy), "grid", None, None)
    assert Dataset.open(copy).joint_names != Dataset.open(tiny_dataset).joint_names
    np.testing.assert_array_equal(renamed.ids, original.ids)
    np.testing.assert_array_equal(renamed.frame_cell, original.frame_cell)
    for _, cls in QUANTIZERS.items():   # and no quantizer takes names as a parameter
        for method in (cls.__init__, cls.fit, cls.transform):
            assert not any("name" in p for p in inspect.signature(method).parameters)


@pytest.mark.parametrize("varying_at", [[0, 1], [2, 5], [1, 3, 4]])
def test_the_same_joints_in_another_column_order_give_the_same_cells(varying_at):
    """Where a joint sits in the matrix (its name's slot in the manifest) does not matter:
    the columns permuted give every frame the same cell coordinates, in the permuted joint
    order, and each is the hand-computed bin of 12 over that joint's observed range."""
    joints = joints_with(varying_at)
    perm = np.random.default_rng(2).permutation(joints.shape[1])
    original, permuted = get_quantizer("grid").fit(joints), get_quantizer("grid").fit(joints[:, perm])
    by_hand = np.column_stack([
        np.clip(np.floor((x - x.min()) / (x.max() - x.min()) * 12), 0, 11) for x in joints[:, varying_at].T])
    np.testing.assert_array_equal(original.cell_coords(original.transform(joints)), by_hand)
    moved = [varying_at.index(int(perm[k])) for k in permuted.varying_joints]   # permuted -> original order
    np.testing.assert_array_equal(permuted.cell_coords(permuted.transform(joints[:, perm])), by_hand[:, moved])


def test_grid_bins_every_varying_joint_uniformly_over_its_range():
    joints = np.zeros((4, 3))
    joints[:, 1] = [-1.0, -0.49, 0.51, 1.0]
    joints[:, 2] = [0.0, 0.0, 2.0, 1.99]
    q = GridQuantizer(bins=[4, 2]).fit(joints)
    assert q.varying_joints == [1, 2] and q.grid_shape == (4, 2)
    ids = q.transform(joints)
    coords = q.cell_coords(ids)
    np.testing.assert_array_equal(coords, [[0, 0], [1, 0], [3, 1], [3, 1]])
    np.testing.assert_array_equal(ids, np.ravel_multi_index(tuple(coords.T), (4, 2)))
    centres = q.cell_centres(ids)
    np.testing.assert_allclose(centres[0], [-0.75, 0.5])
    # outside the learned range: the edge cells
    np.testing.assert_array_equal(q.cell_coords(q.transform(np.array([[0.0, 5.0, -5.0]]))), [[3, 0]])


def test_grid_cell_width_and_bad_bins():
    joints = joints_with([0, 1])  # both span about 1.8 rad
    q = GridQuantizer(bins=12, cell_width=0.3).fit(joints)
    assert q.grid_shape == (6, 6)
    with pytest.raises(BodyxError, match="2 joints vary"):
        GridQuantizer(bins=[4, 4, 4]).fit(joints)
    with pytest.raises(BodyxError):
        GridQuantizer(bins=0)


def test_grid_config_round_trips_through_get_quantizer():
    joints = joints_with([0, 1])
    q = get_quantizer({"name": "grid", "bins": [5, 3]}).fit(joints)
    again = get_quantizer(q.config()).fit(joints)
    np.testing.assert_array_equal(q.transform(joints), again.transform(joints))


def test_kmeans_learns_k_cells_reproducibly_without_a_grid():
    joints = joints_with([0, 3], n=400)
    a = get_quantizer({"name": "kmeans", "k": 10, "seed": 3, "n_init": 1})
    ids = a.fit_transform(joints)
    assert set(ids.tolist()) == set(range(10))
    b = get_quantizer({"name": "kmeans", "k": 10, "seed": 3, "n_init": 1})
    np.testing.assert_array_equal(ids, b.fit_transform(joints))
    assert a.grid_shape is None and a.cell_coords(np.arange(10)).shape == (10, 0)
    assert a.cell_centres(np.arange(10)).shape == (10, 2)


@pytest.mark.parametrize("n, expected", [(100, 10), (19, 2), (3600, 144), (1440, 144), (1439, 143)])
def test_kmeans_without_k_chooses_it_from_the_frames(n, expected):
    """k = clamp(n // visits_per_cell, 2, 144): the expected visits per cell n / k reach
    visits_per_cell (10), and a long dataset gets the 12 x 12 grid's 144 cells."""
    q = get_quantizer({"name": "kmeans", "n_init": 1})
    ids = q.fit_transform(joints_with([0, 1, 2, 3, 4, 5], n=n))
    assert len(set(ids.tolist())) == expected == len(q.centres)
    assert n / expected >= min(10, n / 2)
    assert q.config()["k"] is None   # rebuilt from its config, it chooses again from the same frames


def test_kmeans_visits_per_cell_sets_the_chosen_k():
    q = get_quantizer({"name": "kmeans", "visits_per_cell": 25, "n_init": 1})
    q.fit(joints_with([0, 1], n=500))
    assert len(q.centres) == 20


def test_quantizer_input_errors_are_one_line():
    with pytest.raises(BodyxError, match="no joint varies"):
        get_quantizer("grid").fit(np.ones((10, 4)))
    with pytest.raises(BodyxError, match="NaN"):
        get_quantizer("grid").fit(np.full((3, 2), np.nan))
    with pytest.raises(BodyxError, match="unknown quantizer"):
        get_quantizer("voronoi")
    with pytest.raises(BodyxError, match="frames"):
        get_quantizer({"name": "kmeans", "k": 50}).fit(joints_with([0], n=10))


@pytest.mark.parametrize("spec, field", [
    ({"name": "grid", "bins": "x"}, "bins"), ({"name": "grid", "bins": [3, "4"]}, "bins"),
    ({"name": "grid", "bins": 2.5}, "bins"), ({"name": "grid", "bins": True}, "bins"), ({"name": "grid", "bins": []}, "bins"),
    ({"name": "grid", "cell_width": "wide"}, "cell_width"), ({"name": "grid", "cell_width": float("nan")}, "cell_width"),
    ({"name": "grid", "varying_tol": None}, "varying_tol"), ({"name": "kmeans", "k": "many"}, "k"),
    ({"name": "kmeans", "n_init": 0}, "n_init"), ({"name": "grid", "binz": 3}, "binz"),
    ({"name": "kmeans", "k": 1}, "k"), ({"name": "kmeans", "visits_per_cell": 0}, "visits_per_cell"),
])
def test_bad_quantizer_parameters_are_one_error_naming_the_field(spec, field):
    with pytest.raises(BodyxError, match=field):
        get_quantizer(spec)


def test_ablate_refuses_a_bad_quantizer_in_one_line(tiny_dataset, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "bodyx_eval.cli", "ablate", str(tiny_dataset), "--out",
                           str(tmp_path / "r"), "--quantizer", '{"name":"grid","bins":"x"}'],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and "bins" in proc.stderr
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("command", ["ablate", "dense"])
def test_a_grid_of_one_cell_is_refused_in_one_line(tiny_dataset, tmp_path, command, capsys):
    """One posture cell leaves nothing to tell apart: both commands say so, exit 2, no traceback."""
    from bodyx_eval.cli import main

    code = main([command, str(tiny_dataset), "--out", str(tmp_path / "r"), "--classifiers", "paper",
                 "--quantizer", '{"name":"grid","bins":[1,1]}'])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    lines = [line for line in err.strip().splitlines() if "error" in line]
    assert len(lines) == 1 and "only 1 posture cell(s) kept" in lines[0], err
