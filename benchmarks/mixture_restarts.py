"""The guarded mixture fit: 50 EM restarts run together against 50 scikit-learn fits, one run.

    python benchmarks/mixture_restarts.py            # synthetic z like a paper table (150 cells)
    python benchmarks/mixture_restarts.py --table reports/paper/cache/paper-seed0-<key>.npz

The ablation fits the paper's mixture a few thousand times, each with 50 restarts, so
`bodyx_eval.classifiers._mixture.em_restarts` runs scikit-learn's EM step for step for
all restarts at once instead of calling `GaussianMixture(n_init=1)` 50 times. This
measures both on the same cells in the same process, alternating rounds (the machine is
noisy), and prints the wall times, their ratio and whether the two pick the same fit;
the record goes to reports/bench/mixture_restarts.json.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from sklearn.mixture import GaussianMixture
from sklearn.utils import check_random_state
from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bodyx_eval.cells import CellTable  # noqa: E402
from bodyx_eval.classifiers._mixture import _proper, em_restarts, sigma_floor  # noqa: E402
from _record import default_out, relative, write_record  # noqa: E402

N_INIT, MAX_ITER, TOL = 50, 500, 1e-4


def synthetic_z(seed: int = 0) -> np.ndarray:
    """150 cells × 4 attributes: a spike of identical cells, a body and a world group."""
    rng = np.random.default_rng(seed)
    body = rng.normal(0.3, 0.08, (40, 4))
    world = rng.normal(0.65, 0.12, (100, 4))
    spike = np.zeros((10, 4))
    spike[:, 1:] = rng.normal(0.5, 0.1, (10, 3))
    return np.clip(np.vstack([body, world, spike]), 0, 1)


def sklearn_loop(X: np.ndarray, seeds: np.ndarray, reg_covar: float) -> float:
    """Best proper log-likelihood of 50 separate scikit-learn fits."""
    best = -np.inf
    varying = np.ptp(X, axis=0) > 0
    for seed in seeds:
        gm = GaussianMixture(2, covariance_type="full", n_init=1, init_params="random_from_data",
                             reg_covar=reg_covar, max_iter=MAX_ITER, tol=TOL, random_state=int(seed)).fit(X)
        if _proper(gm.weights_[None], gm.covariances_[None], reg_covar, varying, len(X))[0]:
            best = max(best, gm.score(X) * len(X))
    return best


def batched(X: np.ndarray, seeds: np.ndarray, reg_covar: float) -> float:
    runs = em_restarts(X, seeds, reg_covar=reg_covar, max_iter=MAX_ITER, tol=TOL)
    varying = np.ptp(X, axis=0) > 0
    proper = ~runs.failed & _proper(runs.weights, runs.covariances, reg_covar, varying, len(X))
    best = -np.inf
    for r in np.flatnonzero(proper):
        gm = GaussianMixture(2, covariance_type="full")
        gm.weights_, gm.means_, gm.covariances_ = runs.weights[r], runs.means[r], runs.covariances[r]
        gm.precisions_cholesky_ = np.linalg.cholesky(np.linalg.inv(runs.covariances[r]))
        best = max(best, gm.score(X) * len(X))
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--table", type=Path, help="a cached cell table; its four paper attributes are used")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--out", type=Path, default=default_out(__file__))
    args = parser.parse_args()
    if args.table:
        table = CellTable.load(args.table)
        X = table.subset(["disparity", "luminance", "chroma", "edge"])
    else:
        X = synthetic_z()
    seeds = check_random_state(0).randint(np.iinfo(np.int32).max, size=N_INIT)
    reg = sigma_floor(X, 0.05) ** 2
    times = {"scikit-learn, 50 fits": [], "batched restarts": []}
    with threadpool_limits(limits=1):
        for _ in range(args.rounds):
            for name, fn in (("scikit-learn, 50 fits", sklearn_loop), ("batched restarts", batched)):
                start = time.perf_counter()
                best = fn(X, seeds, reg)
                times[name].append(time.perf_counter() - start)
                times[name + " best"] = best
    base, fast = np.median(times["scikit-learn, 50 fits"]), np.median(times["batched restarts"])
    print(f"mixture fit of {X.shape[0]} cells x {X.shape[1]} attributes, {N_INIT} restarts, one thread, "
          f"median of {args.rounds} alternating rounds")
    print(f"  scikit-learn, 50 fits : {base * 1000:8.1f} ms   best proper log-likelihood "
          f"{times['scikit-learn, 50 fits best']:.4f}")
    print(f"  batched restarts      : {fast * 1000:8.1f} ms   best proper log-likelihood "
          f"{times['batched restarts best']:.4f}")
    print(f"  ratio batched / scikit-learn: {fast / base:.3f}  (speed-up x{base / fast:.1f})")
    write_record(args.out, {
        "table": relative(args.table) if args.table else "synthetic_z(0)", "cells": X.shape[0],
        "attributes": X.shape[1], "restarts": N_INIT, "rounds": args.rounds, "threads": 1,
        "sklearn_s": times["scikit-learn, 50 fits"], "batched_s": times["batched restarts"],
        "ratio_batched_sklearn": fast / base, "speedup": base / fast,
        "sklearn_best_loglik": times["scikit-learn, 50 fits best"],
        "batched_best_loglik": times["batched restarts best"],
        "same_best_fit": bool(np.isclose(times["scikit-learn, 50 fits best"], times["batched restarts best"])),
    })


if __name__ == "__main__":
    main()
