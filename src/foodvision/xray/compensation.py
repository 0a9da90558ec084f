"""Thickness compensation: the X-ray/laser mapping f_XL, the pseudo X-ray and the compensated line.

Section 4.1 of the dissertation: the range image gives the X-ray path length D
through the meat at every detector pixel; a mapping ``I_pX = f_XL(D)`` (eq. 4.2)
predicts the X-ray image of contaminant-free meat of that thickness, and the
compensated image is ``I_tc = I_X - I_pX`` (eq. 4.3).  As docs/spec-notes.md says, the
comparison is better conditioned in the log domain: with ``A = -ln(I / I0)``
(flat-fielded attenuation) we fit

    A = a0 + a1 D + a2 D^2 (+ a3 D^3)

(Beer-Lambert ``a1 = mu`` plus a beam-hardening term ``a2 < 0``: the
effective energy rises with thickness, so attenuation grows less than
linearly; ``a0`` absorbs a flat-field offset), and the compensated line is the
extra attenuation ``r = A - f(D)`` (> 0 where something denser than meat is
in the beam).  ``I_pX = I0 exp(-f(D))`` gives eq. 4.3's intensity form.

The fit is robust (iteratively re-weighted least squares with Tukey's
biweight, scale by the MAD; Holland & Welsch 1977, doi:10.1080/03610927708827533)
because the data contain the contaminants and range errors at the fillet rims.
For a stream, :class:`XLAccumulator` keeps a 2-D histogram of (D, A) -- constant
memory -- and fits the per-D-bin medians.
"""

from __future__ import annotations

from numbers import Integral, Real

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import check_is_fitted, validate_data

from foodvision._validation import as_float_array, check_positive
from foodvision.xray import _kernels as K

__all__ = ["XLMapping", "XLAccumulator", "pseudo_xray", "compensate", "attenuation"]


def _design(X: np.ndarray, degree: int, intercept: bool) -> np.ndarray:
    """[1, x_j, x_j^2, ..., x_j^degree for every column j] (additive polynomial; one column = f_XL)."""
    X = X.reshape(len(X), -1)
    cols = [np.ones(len(X))] if intercept else []
    for k in range(1, degree + 1):
        cols += [X[:, j] ** k for j in range(X.shape[1])]
    return np.stack(cols, axis=1)


class XLMapping(RegressorMixin, BaseEstimator):
    """Robust polynomial f_XL: attenuation ``A = -ln(I/I0)`` as a function of path length D (mm).

    Parameters
    ----------
    degree : int, default 2
        Polynomial degree in D (1: Beer-Lambert; 2: with a beam-hardening term).
    fit_intercept : bool, default True
        Fit ``a0`` (a flat-field offset); otherwise ``f(0) = 0``.
    loss : {"tukey", "huber", "squared"}, default "tukey"
        Robust loss of the IRLS.
    c : float, default 4.685
        Tuning constant in units of the robust scale (4.685: 95 % Gaussian
        efficiency for Tukey; use 1.345 for Huber).
    max_iter : int, default 50
    tol : float, default 1e-8
        Relative change of the coefficients that stops the IRLS.

    Attributes
    ----------
    coef_ : ndarray, shape (degree + 1,)
        ``[a0, a1, ..., a_degree]`` (``a0 = 0`` without intercept); with p
        input columns ``[a0, a1_1..a1_p, a2_1..a2_p, ...]``.
    scale_ : float
        Robust residual scale (1.4826 MAD), units of A.
    n_iter_ : int
    outlier_fraction_ : float
        Weighted fraction of samples with zero (Tukey) or reduced weight.
    coef_std_ : ndarray
        Standard deviations of ``coef_`` from the final weighted solve.

    Examples
    --------
    >>> import numpy as np
    >>> D = np.linspace(0, 30, 200)[:, None]
    >>> A = 0.038 * D[:, 0] - 0.0001 * D[:, 0] ** 2
    >>> m = XLMapping().fit(D, A)
    >>> bool(abs(m.coef_[1] - 0.038) < 1e-6)
    True

    References
    ----------
    *Machine Vision Technology for Food Quality and Safety Inspections* (dissertation), eq. 4.1-4.3;
    Holland & Welsch (1977), Robust regression using iteratively reweighted least-squares,
    doi:10.1080/03610927708827533.
    """

    _parameter_constraints: dict = {
        "degree": [Interval(Integral, 1, 4, closed="both")],
        "fit_intercept": ["boolean"],
        "loss": [StrOptions({"tukey", "huber", "squared"})],
        "c": [Interval(Real, 0, None, closed="neither")],
        "max_iter": [Interval(Integral, 1, None, closed="left")],
        "tol": [Interval(Real, 0, None, closed="left")],
    }

    def __init__(self, degree=2, fit_intercept=True, loss="tukey", c=4.685, max_iter=50, tol=1e-8):
        self.degree = degree
        self.fit_intercept = fit_intercept
        self.loss = loss
        self.c = c
        self.max_iter = max_iter
        self.tol = tol

    def fit(self, X, y, sample_weight=None):
        """Fit f_XL.

        Parameters
        ----------
        X : array_like, shape (n_samples, 1)
            Path lengths D (mm).  (Several columns give an additive polynomial
            in each; f_XL uses one.)
        y : array_like, shape (n_samples,)
            Attenuation ``-ln(I/I0)``.
        sample_weight : array_like, shape (n_samples,), optional
            E.g. counts of a histogram bin.

        Returns
        -------
        self
        """
        self._validate_params()
        X, y = validate_data(self, X, y, y_numeric=True)
        w0 = np.ones_like(y) if sample_weight is None else as_float_array(sample_weight, "sample_weight",
                                                                          shape=(len(y),))
        if np.any(w0 < 0):
            raise ValueError("sample_weight must be >= 0")
        P = _design(X, self.degree, self.fit_intercept)
        if np.count_nonzero(w0) == 0:
            raise ValueError("sample_weight is zero for every sample: give at least one sample positive weight")
        # column scaling for conditioning
        sc = np.maximum(np.abs(P[w0 > 0]).max(axis=0), 1e-12)  # zero-weight rows must not matter
        Ps = P / sc
        w = w0.copy()
        beta = np.zeros(P.shape[1])
        scale = 0.0
        n_iter = 0
        for n_iter in range(1, int(self.max_iter) + 1):  # noqa: B007 (the count is kept: n_iter_)
            sw = np.sqrt(w)
            beta_new, *_ = np.linalg.lstsq(Ps * sw[:, None], y * sw, rcond=None)
            res = y - Ps @ beta_new
            if self.loss == "squared":
                beta = beta_new
                break
            pos = w0 > 0
            scale = _weighted_mad(res[pos], w0[pos])
            # an exact fit: the residuals are rounding noise, whose MAD would make the
            # robust weights (and then the fit) depend on the CPU's last bits
            if scale <= 64 * np.finfo(float).eps * max(float(np.max(np.abs(y[pos]))), 1e-300):
                beta = beta_new
                break
            u = res / (self.c * scale)
            if self.loss == "tukey":
                rw = np.where(np.abs(u) < 1, (1 - u ** 2) ** 2, 0.0)
            else:
                au = np.abs(u)
                rw = np.where(au <= 1, 1.0, 1.0 / np.maximum(au, 1e-12))
            w = w0 * rw
            done = np.linalg.norm(beta_new - beta) <= self.tol * (np.linalg.norm(beta_new) + 1e-30)
            beta = beta_new
            if done:
                break
        res = y - Ps @ beta
        if scale == 0.0:
            scale = _weighted_mad(res[w0 > 0], w0[w0 > 0])
        coef = beta / sc
        if not self.fit_intercept:
            coef = np.concatenate([[0.0], coef])
        self.coef_ = coef
        self.scale_ = float(scale)
        self.n_iter_ = int(n_iter)
        self.outlier_fraction_ = float(1.0 - np.sum(w) / max(np.sum(w0), 1e-300)) if self.loss != "squared" else 0.0
        # covariance of the weighted solve (residual variance from the weighted residuals)
        sw = np.sqrt(w)
        Aw = Ps * sw[:, None]
        dof = max(np.count_nonzero(w > 0) - P.shape[1], 1)
        s2 = float(np.sum(w * res ** 2) / dof)
        try:
            cov = np.linalg.inv(Aw.T @ Aw) * s2
            std = np.sqrt(np.clip(np.diag(cov), 0, None)) / sc
        except np.linalg.LinAlgError:
            std = np.full(P.shape[1], np.nan)
        self.coef_std_ = std if self.fit_intercept else np.concatenate([[0.0], std])
        return self

    def predict(self, X):
        """f_XL(D): predicted attenuation of contaminant-free meat, shape (n_samples,)."""
        check_is_fitted(self)
        X = validate_data(self, X, reset=False)
        c = self.coef_
        return c[0] + _design(X, self.degree, False) @ c[1:]

    def attenuation(self, D) -> np.ndarray:
        """f_XL at path lengths of any shape (one-feature fits; no sklearn input checks; NaN passes through)."""
        check_is_fitted(self)
        if self.n_features_in_ != 1:
            raise ValueError(f"attenuation() needs a one-feature f_XL (path length), this one has "
                             f"{self.n_features_in_} features: use predict()")
        D = np.asarray(D, dtype=np.float64)
        out = np.full(D.shape, self.coef_[-1])
        for a in self.coef_[-2::-1]:
            out = out * D + a
        return out

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.allow_nan = False
        return tags


def _weighted_mad(r: np.ndarray, w: np.ndarray) -> float:
    if r.size == 0:
        return 0.0
    med = _weighted_median(r, w)
    return 1.4826 * _weighted_median(np.abs(r - med), w)


def _weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    o = np.argsort(x)
    cw = np.cumsum(w[o])
    if cw[-1] <= 0:
        return float(np.median(x))
    return float(x[o][np.searchsorted(cw, 0.5 * cw[-1])])


class XLAccumulator:
    """Constant-memory (D, A) statistics of a stream, and the f_XL fitted to them.

    A 2-D histogram of path length (``d_step`` mm bins up to ``d_max``) against
    attenuation (``a_step`` bins over ``a_range``).  :meth:`fit` takes the
    median attenuation of every D bin with at least ``min_count`` samples and
    fits :class:`XLMapping` to these medians weighted by their counts (capped
    at ``weight_cap`` so that the belt bin D = 0 does not dominate).  The
    per-bin median is already robust to the few contaminant pixels; the
    Tukey IRLS then discards bins spoilt by range errors.

    Parameters
    ----------
    d_step, d_max : float
        Path-length bins (mm).
    a_range : (float, float)
        Attenuation range of the histogram.
    a_step : float
        Attenuation bin width.
    """

    def __init__(self, d_step: float = 0.25, d_max: float = 80.0, a_range=(-0.2, 4.0), a_step: float = 0.002,
                 min_count: int = 30, weight_cap: float = 5000.0) -> None:
        self.d_step = check_positive(d_step, "d_step")
        self.d_max = check_positive(d_max, "d_max")
        lo, hi = (float(v) for v in a_range)
        if not lo < hi:
            raise ValueError(f"a_range must be (low, high) with low < high, got {a_range!r}")
        self.a_lo = lo
        self.a_step = check_positive(a_step, "a_step")
        self.hist = np.zeros((int(self.d_max / self.d_step) + 1, int((hi - lo) / self.a_step) + 1), np.int64)
        self.min_count = int(min_count)
        self.weight_cap = float(weight_cap)

    @property
    def n_samples(self) -> int:
        return int(self.hist.sum())

    def add(self, D, A, valid=None) -> None:
        """Accumulate samples (any shape; ``valid`` a boolean mask of those to use)."""
        D = np.ascontiguousarray(np.asarray(D, np.float64).ravel())
        A = np.ascontiguousarray(np.asarray(A, np.float64).ravel())
        if D.shape != A.shape:
            raise ValueError(f"D and A must have the same size, got {D.size} and {A.size}")
        v = np.isfinite(D) & np.isfinite(A)
        if valid is not None:
            v &= np.asarray(valid, bool).ravel()
        K.hist2d_add(D, A, np.ascontiguousarray(v), self.d_step, self.a_lo, self.a_step, self.hist)

    def bin_medians(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(D centres, median A, counts) of the bins with at least ``min_count`` samples."""
        cnt = self.hist.sum(axis=1)
        ok = cnt >= self.min_count
        cs = np.cumsum(self.hist[ok], axis=1)
        idx = np.argmax(cs >= 0.5 * cs[:, -1:], axis=1)
        med = self.a_lo + (idx + 0.5) * self.a_step
        d = np.nonzero(ok)[0] * self.d_step
        return d, med, cnt[ok].astype(float)

    def fit(self, degree: int = 2) -> XLMapping:
        """Fit f_XL to the accumulated data (raises if fewer than degree + 2 populated D bins)."""
        d, med, cnt = self.bin_medians()
        if d.size < degree + 2:
            raise ValueError(f"the f_XL accumulator has {d.size} populated path-length bins; at least "
                             f"{degree + 2} are needed: feed more product through the line before fitting")
        return XLMapping(degree=degree).fit(d[:, None], med, sample_weight=np.minimum(cnt, self.weight_cap))


def attenuation(adu, dark, bright, floor: float = 1e-4) -> np.ndarray:
    """Flat-fielded attenuation ``A = -ln((I - dark) / (bright - dark))``.

    Parameters
    ----------
    adu : array_like, shape (..., n_pixels)
        Raw detector lines (ADU).
    dark, bright : array_like, shape (n_pixels,)
        Dark and bright (open beam) reference lines.
    floor : float
        Transmissions are clipped to ``[floor, 10]`` before the log.

    Returns
    -------
    ndarray, float64, same shape as ``adu``.
    """
    x = np.asarray(adu, np.float64)
    d = np.asarray(dark, np.float64)
    b = np.asarray(bright, np.float64)
    if d.shape != (x.shape[-1],) or b.shape != (x.shape[-1],):
        raise ValueError(f"dark and bright must have shape ({x.shape[-1]},) like the lines, "
                         f"got {d.shape} and {b.shape}")
    den = b - d
    if np.any(den <= 0):
        bad = int(np.argmax(den <= 0))
        raise ValueError(f"bright reference must exceed dark at every pixel; pixel {bad} has bright - dark = "
                         f"{den[bad]}: re-acquire the references")
    return -np.log(np.clip((x - d) / den, floor, 10.0))


def pseudo_xray(mapping: XLMapping, D, psf_sigma_px: float = 0.0) -> dict[str, np.ndarray]:
    """Pseudo X-ray line(s) of contaminant-free meat from path lengths (eq. 4.2).

    Parameters
    ----------
    mapping : XLMapping
        Fitted f_XL.
    D : array_like, shape (..., n_pixels)
        Path length (mm) on the detector grid.
    psf_sigma_px : float
        Detector blur (Gaussian sigma, detector pixels) applied to the pseudo
        transmission along the line so that it matches the real line's blur.

    Returns
    -------
    dict
        ``attenuation`` f_XL(D) (blurred in the intensity domain) and
        ``intensity`` I_pX / I0 = exp(-attenuation).
    """
    from scipy.ndimage import gaussian_filter1d

    check_positive(psf_sigma_px, "psf_sigma_px", strict=False)
    D = np.asarray(D, np.float64)
    a = mapping.attenuation(D)
    if psf_sigma_px > 0:
        t = np.exp(-a)
        t = gaussian_filter1d(t, psf_sigma_px, axis=-1, mode="nearest")
        a = -np.log(np.clip(t, 1e-12, None))
    return {"attenuation": a, "intensity": np.exp(-a)}


def compensate(A, mapping: XLMapping, D, psf_sigma_px: float = 0.0) -> dict[str, np.ndarray]:
    """Thickness-compensated line(s): log domain ``A - f_XL(D)`` and eq. 4.3 ``I_X - I_pX``.

    Parameters
    ----------
    A : array_like, shape (..., n_pixels)
        Measured attenuation ``-ln(I/I0)``.
    mapping : XLMapping
    D : array_like, same shape
        Path length (mm).
    psf_sigma_px : float
        See :func:`pseudo_xray`.

    Returns
    -------
    dict
        ``log`` (extra attenuation, > 0 for denser inclusions), ``intensity``
        (``I_X/I0 - I_pX/I0``, < 0 for denser inclusions), ``pseudo``
        (f_XL(D)).
    """
    A = np.asarray(A, np.float64)
    D = np.asarray(D, np.float64)
    if A.shape != D.shape:
        raise ValueError(f"A and D must have the same shape, got {A.shape} and {D.shape}")
    p = pseudo_xray(mapping, D, psf_sigma_px)
    return {"log": A - p["attenuation"], "intensity": np.exp(-A) - p["intensity"], "pseudo": p["attenuation"]}
