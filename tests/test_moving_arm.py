"""The `moving-arm` preset can be evaluated: the README's commands for it (its "Evaluating
`moving-arm`" paragraph), run on a tiny moving-arm dataset (`tiny` with
`robot.arm_moves=true`, 2 episodes x 30 frames: six varying joints, 60 frames)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT, generate_dataset

README = ROOT / "README.md"


def eval_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bodyx_eval.cli", *args], capture_output=True, text=True, cwd=ROOT)


@pytest.fixture(scope="module")
def moving_arm(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("datasets") / "moving-arm"
    generate_dataset("--preset", "tiny", "--seed", "0", "--set", "robot.arm_moves=true", "--set", "episodes=2",
                 "--set", "frames_per_episode=30", "--out", str(out))
    return out


@pytest.mark.integration   # a whole command end to end
def test_the_default_grid_keeps_no_cell_and_says_how_out(moving_arm, tmp_path):
    proc = eval_cli("ablate", str(moving_arm), "--out", str(tmp_path / "r"), "--classifiers", "paper",
                    "--figures", "none")
    assert proc.returncode == 2
    assert "no posture cell has >= 5 visits" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.integration   # a whole command end to end
def test_the_readme_commands_for_moving_arm_work(moving_arm, tmp_path):
    text = README.read_text(encoding="utf-8")
    for line in ("bodyx-eval ablate datasets/moving-arm --out reports/moving-arm --quantizer kmeans",
                 "bodyx-eval dense datasets/moving-arm --out reports/moving-arm/dense --quantizer kmeans"):
        assert line in text   # the command this test runs is the README's
    report = tmp_path / "moving-arm"
    proc = eval_cli("ablate", str(moving_arm), "--out", str(report), "--quantizer", "kmeans",
                    "--classifiers", "paper", "chance", "--failure-policy", "zero", "--normalization", "minmax",
                    "--figures", "none")
    assert proc.returncode == 0, proc.stderr[-2000:]
    md = (report / "ablation.md").read_text(encoding="utf-8")
    # 60 frames // 10 visits per cell = 6 cells learned: kept + excluded in the datasets table
    row = next(line.split(" | ") for line in md.splitlines() if line.startswith("| tiny | moving-arm | 60 |"))
    assert int(row[3]) + int(row[8].split()[0]) == 6
    dense = eval_cli("dense", str(moving_arm), "--out", str(report / "dense"), "--quantizer", "kmeans",
                     "--classifiers", "paper", "chance", "--no-figures")
    assert dense.returncode == 0, dense.stderr[-2000:]
    kept = (report / "dense" / "dense.md").read_text(encoding="utf-8")
    assert "Posture cells kept (≥ 5 visits), per dataset: moving-arm " in kept
    # few cells kept: said on stderr, with the way out
    assert "dense: moving-arm keeps only" in dense.stderr and "--min-visits" in dense.stderr


@pytest.mark.integration   # a whole command end to end
def test_min_visits_is_an_option_and_checked(moving_arm, tmp_path):
    proc = eval_cli("ablate", str(moving_arm), "--out", str(tmp_path / "r"), "--quantizer", "kmeans",
                    "--classifiers", "chance", "--failure-policy", "zero", "--normalization", "minmax",
                    "--figures", "none", "--min-visits", "1")
    assert proc.returncode == 0, proc.stderr[-2000:]
    md = (tmp_path / "r" / "ablation.md").read_text(encoding="utf-8")
    assert "posture cells kept with ≥ 1 visits" in md
    bad = eval_cli("dense", str(moving_arm), "--out", str(tmp_path / "d"), "--min-visits", "0")
    assert bad.returncode == 2 and "--min-visits" in bad.stderr and "Traceback" not in bad.stderr
