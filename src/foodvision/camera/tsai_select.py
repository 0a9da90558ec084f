"""Choosing the Tsai model the points can support: full, principal point fixed, no distortion, or both.

Sparse or badly spread points leave ``cx``, ``cy`` and ``kappa1`` undetermined
(:mod:`~foodvision.camera.tsai_diagnostics`); estimating them anyway fits the
noise and predicts new points worse -- above all away from the points, over
the rest of the frame where the camera will be used.  :func:`select_tsai_model`
fits the full model and the reduced ones (``cx``, ``cy`` held at the sensor
centre; ``kappa1 = 0``; both) and judges each by two predicted out-of-sample
errors:

* on the points: K-fold cross-validation, every point predicted by a camera
  calibrated without it.  A reduced model whose cross-validated mean squared
  error is worse than the full model's by more than ``margin`` standard
  errors of the paired per-point difference is refused: the data show that
  it misses something.
* over the frame: for image points spread over the whole frame (on the
  target plane), the predicted mean squared error of each model is its
  variance plus its squared bias.  The variance is the grouped jackknife of
  the cross-validation fits' projections, ``(K - 1)/K sum_i |p_i - p_mean|^2``
  (it sees the instability of parameters the points do not determine, where a
  linearised covariance does not); the bias is estimated from the model's
  difference ``b`` to the full model as ``|b|^2 - (V_full - V_model)`` (the
  difference of nested estimates has the difference of their variances;
  clipped at 0).  The full model has no bias term.

Among the models not refused, the one with the lowest predicted frame error
is chosen.  So the choice is never worse on held-out points than the full
model by more than noise; on data that determine every parameter (Willson's
``cc_cd.dat``) it is the full model; on a small central target it holds the
parameters the points cannot determine.

References
----------
T. Hastie, R. Tibshirani, J. Friedman, The Elements of Statistical Learning,
2nd ed., Springer, 2009, section 7.10 (cross-validation; the one-standard-error
rule). doi:10.1007/978-0-387-84858-7
"""

from __future__ import annotations

import logging
import math
import warnings

import numpy as np

from foodvision._progress import report
from foodvision._validation import as_float_array, check_same_length
from foodvision.camera.errors import CalibrationError, CalibrationWarning
from foodvision.camera.tsai_calibration import TsaiCalibration, calibrate_tsai
from foodvision.camera.tsai_model import SensorConstants

__all__ = ["select_tsai_model", "TSAI_MODELS"]

logger = logging.getLogger(__name__)

#: candidate models: name -> parameters held fixed (kappa1 at 0, cx, cy at the sensor centre)
TSAI_MODELS = {
    "full": (),
    "fixed-centre": ("cx", "cy"),
    "no-distortion": ("kappa1",),
    "fixed-centre-no-distortion": ("kappa1", "cx", "cy"),
}


def _folds(n: int, k: int, seed: int) -> list[np.ndarray]:
    order = np.random.default_rng(seed).permutation(n)
    return [order[i::k] for i in range(k)]


def select_tsai_model(world_points, pixels, sensor: SensorConstants, cx0: float, cy0: float, *,
                      objective: str = "pixel", n_folds: int = 10, margin: float = 2.0, seed: int = 0,
                      models: tuple[str, ...] = tuple(TSAI_MODELS), image_size: tuple[int, int] | None = None,
                      progress=None) -> TsaiCalibration:
    """Calibrate with the model that predicts held-out points best (full unless a reduced one is clearly better).

    Parameters
    ----------
    world_points : array_like, shape (N, 3)
        Target points on Zw = 0, mm.
    pixels : array_like, shape (N, 2)
        Their images, (col, row) px.
    sensor : SensorConstants
    cx0, cy0 : float
        Sensor centre, px: the initial principal point, and where the
        reduced models hold it.
    objective : {"pixel", "tsai"}
        Passed to :func:`~foodvision.camera.tsai_calibration.calibrate_tsai`.
    n_folds : int, default 10
        Folds of the cross-validation over points (``N`` folds, leave-one-out,
        when ``N < n_folds``).
    margin : float, default 2.0
        A reduced model must beat the full model's cross-validated mean
        squared error by more than ``margin`` standard errors of the paired
        per-point difference.
    seed : int
        Seed of the fold assignment (the choice is deterministic).
    models : tuple of str
        Candidates among :data:`TSAI_MODELS` (``"full"`` is always included).
    image_size : (int, int), optional
        (width, height) of the frame, px; default ``Nfx`` by ``2 cy0 + 1``.
    progress : callable, optional
        ``progress(done, total)`` after each fit (:mod:`foodvision._progress`).

    Returns
    -------
    TsaiCalibration
        The calibration with the chosen model; its ``model_selection``
        holds ``chosen``, ``fixed``, ``method``, ``reason`` and per candidate
        ``cv_rms_px`` (held-out RMS distance on the points), ``cv_se_px2``
        (standard error of its paired difference to the full model, px^2),
        ``frame_pred_rms_px`` (predicted RMS error over the frame),
        ``frame_bias_rms_px``, ``fit_rms_px`` and ``n_params``;
        ``full_undetermined`` lists what the full model left undetermined.

    Raises
    ------
    CalibrationError
        The full model cannot be calibrated from the points.
    ValueError
        Unknown model names, bad ``n_folds`` / ``margin``, malformed input.
    """
    unknown = [m for m in models if m not in TSAI_MODELS]
    if unknown:
        raise ValueError(f"models must be among {tuple(TSAI_MODELS)}, got {unknown!r}")
    models = ("full",) + tuple(m for m in models if m != "full")
    if int(n_folds) < 2:
        raise ValueError(f"n_folds must be >= 2, got {n_folds!r}")
    if not (margin >= 0 and math.isfinite(margin)):
        raise ValueError(f"margin must be a finite number >= 0, got {margin!r}")
    P = as_float_array(world_points, "world_points", shape=(None, 3))
    px = as_float_array(pixels, "pixels", shape=(None, 2))
    n = check_same_length(world_points=P, pixels=px)
    k = min(int(n_folds), n)
    folds = _folds(n, k, seed)
    total = len(models) * (k + 1)
    done = 0
    fits: dict[str, TsaiCalibration] = {}
    sq: dict[str, np.ndarray] = {}
    fvar: dict[str, float] = {}
    given_size = image_size  # the frame check of calibrate_tsai uses only a size the caller knows
    if image_size is None:
        image_size = (int(round(sensor.nfx)), int(round(2 * cy0 + 1)))
    w, h = int(image_size[0]), int(image_size[1])
    Pf = None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CalibrationWarning)
        for name in models:
            fixed = TSAI_MODELS[name]
            try:
                fits[name] = calibrate_tsai(P, px, sensor, cx0, cy0, objective=objective, fixed=fixed,
                                             image_size=given_size)
            except CalibrationError:
                if name == "full":
                    raise
                continue
            finally:
                done += 1
                report(progress, done, total)
            if Pf is None:
                # frame points: pixels over the whole frame back-projected onto the target plane by the full camera
                gc, gr = np.meshgrid(np.linspace(0, w - 1, 15), np.linspace(0, h - 1, 15))
                xy = fits["full"].camera.unproject_to_plane(np.column_stack([gc.ravel(), gr.ravel()]))
                Pf = np.column_stack([xy, np.zeros(len(xy))])[np.isfinite(xy).all(axis=1)]
            e2 = np.full(n, np.nan)
            frame_preds = []
            for test in folds:
                train = np.setdiff1d(np.arange(n), test)
                try:
                    cal = calibrate_tsai(P[train], px[train], sensor, cx0, cy0, objective=objective, fixed=fixed,
                                         image_size=given_size)
                    pred = cal.camera.project(P[test])
                    e2[test] = np.sum((pred - px[test]) ** 2, axis=1)
                    frame_preds.append(cal.camera.project(Pf))
                except CalibrationError:
                    pass  # this fold cannot be fitted: the model is not supported by the points
                done += 1
                report(progress, done, total)
            sq[name] = np.where(np.isfinite(e2), e2, np.inf)
            # grouped-jackknife variance of the projection over the frame, (k - 1)/k sum (pred_i - mean)^2
            if len(frame_preds) >= 2 and len(Pf):
                F = np.stack(frame_preds)
                dev = np.sum((F - np.nanmean(F, axis=0)) ** 2, axis=2)
                v = (len(F) - 1) / len(F) * np.nansum(dev, axis=0)
                fvar[name] = float(np.nanmean(v)) if np.isfinite(v).any() else math.inf
            else:
                fvar[name] = math.inf
    full = sq["full"]
    cam_f = fits["full"].camera
    v_full = fvar["full"]
    pf_full = cam_f.project(Pf)
    mse_full = float(np.mean(full)) if np.all(np.isfinite(full)) else math.inf
    table = {}
    best, best_pred = "full", v_full
    refused = []
    for name in fits:
        e2 = sq[name]
        mse = float(np.mean(e2)) if np.all(np.isfinite(e2)) else math.inf
        if np.all(np.isfinite(e2)) and np.all(np.isfinite(full)) and n > 1:
            se = float(np.std(e2 - full, ddof=1) / math.sqrt(n))
        else:
            se = math.inf
        if name == "full" or not len(Pf):
            pred, bias2 = v_full, 0.0
        else:
            v = fvar[name]
            b2 = float(np.nanmean(np.sum((fits[name].camera.project(Pf) - pf_full) ** 2, axis=1)))
            bias2 = max(b2 - (v_full - v), 0.0) if math.isfinite(v_full) else b2
            pred = v + bias2
        table[name] = {"fixed": list(TSAI_MODELS[name]), "n_params": 10 - len(TSAI_MODELS[name]),
                       "cv_rms_px": math.sqrt(mse) if math.isfinite(mse) else None,
                       "cv_se_px2": se if math.isfinite(se) else None,
                       "fit_rms_px": fits[name].errors["px"]["rms"],
                       "frame_pred_rms_px": math.sqrt(pred) if math.isfinite(pred) else None,
                       "frame_bias_rms_px": math.sqrt(bias2) if math.isfinite(bias2) else None}
        if name == "full":
            continue
        if not (math.isfinite(mse) and math.isfinite(mse_full)) or mse - mse_full > margin * se:
            refused.append(name)
            continue
        if math.isfinite(pred) and not pred >= best_pred:
            best, best_pred = name, pred
    full_rms = table["full"]["cv_rms_px"]
    if best == "full":
        reason = ("the full model predicts best: " + (
            f"no reduced model lowers the predicted error over the frame below the full model's "
            f"{table['full']['frame_pred_rms_px']:.3g} px" if len(Pf) else "no frame points to compare on")
            + (f"; refused by cross-validation (held-out error worse by more than {margin:g} standard errors): "
               f"{', '.join(refused)}" if refused else ""))
    else:
        reason = (f"{best} ({', '.join(TSAI_MODELS[best])} fixed): predicted error over the frame "
                  f"{table[best]['frame_pred_rms_px']:.3g} px against {table['full']['frame_pred_rms_px']:.3g} px "
                  f"for the full model, whose extra parameters the points do not determine; held-out error on the "
                  f"points {table[best]['cv_rms_px']:.4g} px (full {full_rms:.4g} px)")
    chosen = fits[best]
    chosen.model_selection = {
        "method": f"{k}-fold cross-validation over the {n} points (seed {seed}; a reduced model worse by more "
                  f"than {margin:g} standard errors is refused), then the lowest predicted error (variance + bias^2) "
                  f"over a {w} x {h} px frame",
        "chosen": best, "fixed": list(TSAI_MODELS[best]), "reason": reason, "candidates": table,
        "full_undetermined": [dict(u) for u in fits["full"].undetermined]}
    if best != "full":
        chosen.warnings.append(f"model selection: {reason}")
    logger.info("Tsai model selection: %s (%s)", best, reason)
    for w in chosen.warnings:
        warnings.warn(w, CalibrationWarning, stacklevel=2)
    return chosen
