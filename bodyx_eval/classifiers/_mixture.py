"""The two-component Gaussian mixture of observing-variance vectors (docs/METHOD.md eq. 2-5),
shared by `paper` (Fisher midpoint decision) and `gmm-map` (posterior decision).

Why not plain `GaussianMixture(n_init=...)`: the mixture likelihood has no proper
maximum. A component that sits on a set of identical cells (a spike, e.g. the posture
cells where every observation failed and z is exactly the same) can shrink its
variance towards 0 and its density, hence the likelihood, grows without bound. With
scikit-learn's `reg_covar` (1e-6) the growth stops only at that tiny variance, and with
enough EM restarts the "best likelihood" restart is exactly such a collapse: a
local-optimum artefact that describes the spike, not the body/world structure. So here
every component's variance is floored at a scale set by the data, restarts whose
component still sits at the floor (or holds fewer than ~2 cells) are rejected as
improper, and the best *proper* restart is kept. How reproducible and how strongly
supported that fit is (`fit_stability_`, `bic_gain_`, `separated_`) is reported
alongside, because a two-component fit exists for any data, structured or not.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture
from sklearn.utils import check_random_state

from bodyx_eval.classifiers._base import UnsupervisedBodyClassifier
from bodyx_eval.classifiers._shared_fit import shared_fit

SEPARATION_BIC = 10.0
"""Least BIC(1 component) − BIC(2 components) for calling the two components real.
A BIC difference above 10 is "very strong" evidence on Kass & Raftery's (1995) scale,
i.e. a Bayes factor above ~150: two components are fitted to any data, and only a
decisive gain over one Gaussian says the cells really fall into two groups."""

SEPARATION_STABILITY = 0.5
"""Least `fit_stability_` (share of proper EM restarts that label the cells like the
chosen fit) for calling the split real: the chosen labelling must be what most restarts
reach, not a lucky draw among comparable local optima. A majority, not near-unanimity:
cells that fall into more than two groups (two body parts, plain and textured world)
give a two-component mixture several local optima even when the best one is real."""

COLLAPSED = ("every EM restart collapsed a component onto identical cells: no proper "
             "two-component fit, no cell judged body")

_CONSTANT = 1e-12   # a column whose range is below this (relative to the data) has no spread


@dataclass(frozen=True)
class MixtureFit:
    """The chosen proper restart (`mixture` None when there is none) and its diagnostics."""

    mixture: GaussianMixture | None
    body: int
    world: int
    sigma_floor: float
    n_proper: int
    fit_stability: float
    bic_gain: float


def sigma_floor(X: np.ndarray, variance_floor: float) -> float:
    """The least standard deviation a component may have: `variance_floor` × the median
    over columns of the column standard deviation (the max when the median is 0).

    Relative to the data, so it is a fixed share of the attributes' own scale whatever
    their units; 0 only when no column varies (the base class handles that)."""
    std = X.std(axis=0)
    scale = float(np.median(std))
    if scale <= 0:
        scale = float(std.max())
    return variance_floor * scale


def _body_index(mixture: GaussianMixture) -> int:
    """The body: the component whose mean has the lower mean observing variance, the
    only prior the method has (docs/METHOD.md step 5)."""
    return int(np.argmin(mixture.means_.mean(axis=1)))


def _chol(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cholesky factors of a stack of covariances and which of them exist (a matrix
    that is not positive definite has none; scikit-learn would raise)."""
    try:
        return np.linalg.cholesky(cov), np.ones(cov.shape[0], bool)
    except np.linalg.LinAlgError:
        chol, ok = np.zeros_like(cov), np.ones(cov.shape[0], bool)
        for r in range(cov.shape[0]):
            try:
                chol[r] = np.linalg.cholesky(cov[r])
            except np.linalg.LinAlgError:
                ok[r] = False
                chol[r] = np.eye(cov.shape[-1])
        return chol, ok


def _weighted_log_prob(X: np.ndarray, weights: np.ndarray, means: np.ndarray,
                       chol: np.ndarray) -> np.ndarray:
    """log w_k N(x; μ_k, Σ_k) for restarts r, components k, cells n: shape (r, k, n).
    As scikit-learn's `_estimate_weighted_log_prob` (precision Cholesky factor L⁻ᵀ)."""
    eye = np.broadcast_to(np.eye(X.shape[1]), chol.shape)
    prec = np.swapaxes(np.linalg.solve(chol, eye), -1, -2)     # (L⁻¹)ᵀ, upper triangular
    log_det = np.log(np.diagonal(prec, axis1=-2, axis2=-1)).sum(-1)
    y = X @ prec - means[..., None, :] @ prec                     # (r, k, n, d)
    log_gauss = -0.5 * (X.shape[1] * np.log(2 * np.pi) + (y ** 2).sum(-1)) + log_det[..., None]
    return log_gauss + np.log(weights)[..., None]


def _gaussian_parameters(X: np.ndarray, resp: np.ndarray, reg_covar: float):
    """M step of scikit-learn's full-covariance mixture for a stack of responsibilities
    resp (r, k, n): component masses nk, means and regularized covariances."""
    nk = resp.sum(-1) + 10 * np.finfo(resp.dtype).eps
    means = resp @ X / nk[..., None]
    diff = X - means[..., None, :]                                 # (r, k, n, d)
    cov = np.swapaxes(resp[..., None] * diff, -1, -2) @ diff / nk[..., None, None]
    cov += reg_covar * np.eye(X.shape[1])
    return nk, means, cov


@dataclass(frozen=True)
class _Restarts:
    weights: np.ndarray      # (r, 2)
    means: np.ndarray        # (r, 2, d)
    covariances: np.ndarray  # (r, 2, d, d)
    failed: np.ndarray       # (r,) a covariance lost positive definiteness


def em_restarts(X: np.ndarray, seeds: np.ndarray, *, reg_covar: float, max_iter: int,
                tol: float) -> _Restarts:
    """Every restart `GaussianMixture(n_components=2, covariance_type="full", n_init=1,
    init_params="random_from_data", reg_covar, max_iter, tol, random_state=seed).fit(X)`
    would run, for all seeds at once.

    The same algorithm step for step (initial responsibilities on two random cells drawn
    as scikit-learn draws them, E and M steps, stopping when the mean log-likelihood
    changes by less than `tol`), vectorized over the restarts: scikit-learn's per-call
    overhead makes 50 separate fits of ~150 cells cost ~10x more than the arithmetic,
    and the ablation runs thousands. tests/test_classifiers.py checks the two agree.
    """
    n, d = X.shape
    resp = np.zeros((len(seeds), 2, n))
    for r, seed in enumerate(seeds):
        cells = np.random.RandomState(int(seed)).choice(n, size=2, replace=False)
        resp[r, [0, 1], cells] = 1.0
    nk, means, cov = _gaussian_parameters(X, resp, reg_covar)
    weights = nk / n
    failed = np.zeros(len(seeds), bool)
    lower_bound = np.full(len(seeds), -np.inf)
    active = np.arange(len(seeds))
    for _ in range(max_iter):
        chol, ok = _chol(cov[active])
        failed[active[~ok]] = True
        active, chol = active[ok], chol[ok]
        if active.size == 0:
            break
        weighted = _weighted_log_prob(X, weights[active], means[active], chol)
        log_norm = np.logaddexp(weighted[:, 0], weighted[:, 1])            # (r, n)
        nk, means[active], cov[active] = _gaussian_parameters(
            X, np.exp(weighted - log_norm[:, None]), reg_covar)
        weights[active] = nk / nk.sum(-1, keepdims=True)
        bound = log_norm.mean(-1)
        going = np.abs(bound - lower_bound[active]) >= tol
        lower_bound[active] = bound
        active = active[going]
        if active.size == 0:
            break
    _, ok = _chol(cov)
    return _Restarts(weights, means, cov, failed | ~ok)


def _proper(weights: np.ndarray, covariances: np.ndarray, floor_var: float,
            varying: np.ndarray, n_cells: int) -> np.ndarray:
    """Per restart: False when it collapsed. A restart is improper when a component's
    covariance, restricted to the columns that vary at all, has an eigenvalue below
    2 × the floor variance (its own spread is below the floor: it sits on a spike of
    identical cells), or when a component holds fewer than ~2 cells. A column on which
    every cell is equal puts every component at the floor alike; that is no collapse,
    so it is left out."""
    cov = covariances[..., varying, :][..., varying]
    smallest = np.linalg.eigvalsh(cov).min(-1)                     # (r, k)
    return np.all(weights >= 2.0 / n_cells, -1) & np.all(smallest >= 2.0 * floor_var, -1)


def fit_body_world_mixture(
    X: np.ndarray, *, n_init: int, variance_floor: float, max_iter: int, tol: float,
    agreement: float, random_state: int | np.random.RandomState | None,
) -> MixtureFit:
    """Fit p(z) = w_b N(μ_b, Σ_b) + w_e N(μ_e, Σ_e) by EM (full covariances): `n_init`
    independent restarts from random cells, each with covariances regularized by the
    floor variance σ_floor² (which bounds the likelihood), keeping the proper restart
    with the highest log-likelihood; it is re-fitted by scikit-learn's GaussianMixture
    with that restart's seed, so `mixture` is scikit-learn's own fit.

    Diagnostics: `n_proper` (proper restarts), `fit_stability` (share of the proper
    restarts whose MAP body/world labelling of the cells agrees with the chosen fit's
    on at least `agreement` of the cells) and `bic_gain` (BIC of one Gaussian minus BIC
    of the chosen mixture; positive = two components preferred).
    """
    if int(n_init) < 1 or int(max_iter) < 1 or not variance_floor > 0 or not 0 < agreement <= 1:
        raise ValueError(f"need n_init >= 1, max_iter >= 1, variance_floor > 0 and "
                         f"0 < agreement <= 1; got {n_init=}, {max_iter=}, "
                         f"{variance_floor=}, {agreement=}")
    n = X.shape[0]
    floor = sigma_floor(X, variance_floor)
    floor_var = floor ** 2
    scale = max(1.0, float(np.max(np.abs(X))))
    varying = np.ptp(X, axis=0) > _CONSTANT * scale
    seeds = check_random_state(random_state).randint(np.iinfo(np.int32).max, size=int(n_init))

    runs = em_restarts(X, seeds, reg_covar=floor_var, max_iter=int(max_iter), tol=tol)
    proper = np.flatnonzero(~runs.failed & _proper(runs.weights, runs.covariances,
                                                   floor_var, varying, n))
    if proper.size == 0:
        return MixtureFit(None, -1, -1, floor, 0, float("nan"), float("nan"))
    weighted = _weighted_log_prob(X, runs.weights[proper], runs.means[proper],
                                  np.linalg.cholesky(runs.covariances[proper]))
    log_lik = np.logaddexp(weighted[:, 0], weighted[:, 1]).sum(-1)
    body = np.argmin(runs.means[proper].mean(-1), axis=1)
    labels = weighted.argmax(1) == body[:, None]                   # MAP: is the cell body

    mixture = None
    for best in np.argsort(-log_lik, kind="stable"):   # the first is used but for rounding
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ConvergenceWarning)
            candidate = GaussianMixture(
                n_components=2, covariance_type="full", n_init=1,
                init_params="random_from_data", reg_covar=floor_var, max_iter=int(max_iter),
                tol=tol, random_state=int(seeds[proper[best]]),
            ).fit(X)
        if _proper(candidate.weights_[None], candidate.covariances_[None], floor_var,
                   varying, n)[0]:
            mixture = candidate
            break
    if mixture is None:   # pragma: no cover - only if rounding made every re-fit collapse
        return MixtureFit(None, -1, -1, floor, 0, float("nan"), float("nan"))
    for w in caught:
        warnings.warn(w.message, w.category, stacklevel=3)
    b = _body_index(mixture)
    chosen = mixture.predict(X) == b
    stability = float(np.mean((labels == chosen).mean(-1) >= agreement))
    one = GaussianMixture(n_components=1, covariance_type="full", reg_covar=floor_var).fit(X)
    return MixtureFit(mixture, b, 1 - b, floor, int(proper.size), stability,
                      float(one.bic(X) - mixture.bic(X)))


class MixtureBodyClassifier(UnsupervisedBodyClassifier):
    """Base of the classifiers that fit the body/world mixture; they differ only in the
    decision (`_fit_decision`, `_score`).

    Parameters: `n_init` EM restarts; `variance_floor`, the least component standard
    deviation as a share of the median column standard deviation of z (it replaces
    `reg_covar`: it bounds the likelihood and defines a collapsed restart); `max_iter`,
    `tol` of each EM run; `agreement`, the share of cells on which a restart must label
    like the chosen fit to count as reproducing it; `random_state` seeds the restarts.

    Fitted attributes: `mixture_` (sklearn GaussianMixture, the best proper restart),
    `body_component_`, `world_component_`, `sigma_floor_`, `n_proper_` (proper restarts
    of `n_init`), `fit_stability_` in [0, 1], `bic_gain_`, and `separated_`: whether the
    two components are well supported (bic_gain_ ≥ SEPARATION_BIC and fit_stability_ ≥
    SEPARATION_STABILITY). When no restart is proper the classifier is degenerate
    (`degenerate_`, DegenerateInputWarning, no cell body), `mixture_` is None.
    """

    def __init__(self, n_init: int = 50, variance_floor: float = 0.05, max_iter: int = 500,
                 tol: float = 1e-4, agreement: float = 0.95, random_state=None):
        self.n_init = n_init
        self.variance_floor = variance_floor
        self.max_iter = max_iter
        self.tol = tol
        self.agreement = agreement
        self.random_state = random_state

    def _fit_cells(self, X: np.ndarray) -> str | None:
        params = dict(n_init=self.n_init, variance_floor=self.variance_floor, max_iter=self.max_iter,
                      tol=self.tol, agreement=self.agreement, random_state=self.random_state)
        # `paper` and `gmm-map` fit this same mixture: fitted once (bodyx_eval.classifiers._shared_fit)
        fit = shared_fit(lambda: fit_body_world_mixture(X, **params), "mixture", (X,), params)
        self.mixture_ = fit.mixture
        self.body_component_, self.world_component_ = fit.body, fit.world
        self.sigma_floor_ = fit.sigma_floor
        self.n_proper_ = fit.n_proper
        self.fit_stability_ = fit.fit_stability
        self.bic_gain_ = fit.bic_gain
        self.separated_ = bool(fit.bic_gain >= SEPARATION_BIC
                               and fit.fit_stability >= SEPARATION_STABILITY)
        if fit.mixture is None:
            self.n_iter_ = 0
            return COLLAPSED
        self.n_iter_ = fit.mixture.n_iter_
        self._fit_decision(X)
        return None

    def _fit_decision(self, X: np.ndarray) -> None:
        """Fit the decision rule on top of `mixture_` (nothing for the posterior rule)."""
