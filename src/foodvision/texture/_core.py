"""``extract`` and ``extract_batch``: the 56 features of section 5.3, or any subset."""

from __future__ import annotations

import os
import threading
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from foodvision._progress import Progress, report
from foodvision.texture import _kernels
from foodvision.texture._fragment import prepare
from foodvision.texture._gabor_fft import moments_into
from foodvision.texture.request import FeatureRequest, resolve_features

__all__ = ["extract", "extract_batch", "resolve_features", "FeatureRequest"]

def _extract_resolved(image: Any, mask: Any, request: FeatureRequest) -> np.ndarray:
    frag = prepare(image, mask)
    img, m, use_mask = frag.image, frag.mask, frag.use_mask
    full = np.zeros(56)
    # one compiled call per family asked for among LBP/VAR, wavelet, CS-GLCM and histogram (only those are
    # compiled on a cold start); also the foreground size and mean the Gabor family needs
    n, mean = _kernels.core_features_by_family(img, m, use_mask, *request.core_flags, full)
    if request.gabor is not None:
        moments_into(img, m, use_mask, mean, n, request.gabor, full, _kernels.O_GABOR)
    return full if request.order is None else full[request.order]


def extract(image: Any, mask: Any = None, features: Sequence[str] | None = None) -> np.ndarray:
    """The rotation-invariant texture features of section 5.3 of one fragment.

    Parameters
    ----------
    image : (H, W) uint8 ndarray
        Grey image of the fragment (8-bit; convert floats with
        ``skimage.util.img_as_ubyte``).
    mask : (H, W) bool ndarray, optional
        Foreground (True) of the fragment; None means the whole image.  It
        must contain at least one interior pixel (whole 3 x 3 neighbourhood
        in the foreground).
    features : sequence of str, optional
        Subset of :data:`FEATURE_NAMES` (family names of
        :data:`FEATURE_FAMILIES` are expanded); None means all 56 in the
        order of FEATURE_NAMES.  With a subset only the work those features
        need is done (e.g. one Gabor frequency, one co-occurrence radius, no
        VAR sort when only LBP bins are asked for).

    Returns
    -------
    values : (n_features,) float64 ndarray
        The features in the order of ``features`` (or FEATURE_NAMES).

    Raises
    ------
    ValueError, TypeError
        For an image that is not 2-D uint8, a mask of another shape or dtype,
        a foreground without an interior pixel, or an unknown feature name.

    Notes
    -----
    Definitions: :mod:`foodvision.texture.lbp`, :mod:`~foodvision.texture.gabor`,
    :mod:`~foodvision.texture.wavelet`, :mod:`~foodvision.texture.glcm`,
    :mod:`~foodvision.texture.histogram` and docs/texture.md.

    References
    ----------
    The feature set of section 5.3 of the dissertation (docs/texture.md);
    Ojala et al. 2002, doi:10.1109/TPAMI.2002.1017623 (LBP, VAR); Haralick et
    al. 1973, doi:10.1109/TSMC.1973.4309314 (co-occurrence statistics).

    Examples
    --------
    >>> import numpy as np
    >>> from foodvision.texture import extract, FEATURE_NAMES
    >>> img = np.random.default_rng(0).integers(0, 256, (64, 64), dtype=np.uint8)
    >>> extract(img).shape
    (56,)
    >>> extract(img, features=["lbp_9", "gabor_mean_f8"]).shape
    (2,)
    """
    return _extract_resolved(image, mask, resolve_features(features))


def _n_workers(n_jobs: int | None, n_items: int) -> int:
    if n_jobs is None:
        n_jobs = 1
    if not isinstance(n_jobs, (int, np.integer)) or n_jobs == 0:
        raise ValueError(f"n_jobs must be a non-zero integer (-1 = all cores) or None, got {n_jobs!r}")
    n = (os.cpu_count() or 1) + 1 + n_jobs if n_jobs < 0 else n_jobs    # (cpu_count only when needed: a syscall)
    return max(1, min(int(n), max(n_items, 1)))


def extract_batch(images: Sequence[Any], masks: Sequence[Any] | None = None,
                  features: Sequence[str] | None = None, n_jobs: int | None = 1, *,
                  errors: str = "raise", progress: Progress | None = None) -> np.ndarray:
    """:func:`extract` for many fragments, optionally on several threads.

    Parameters
    ----------
    images : sequence of (H_i, W_i) uint8 ndarrays
        The fragments; sizes may differ.
    masks : sequence of (H_i, W_i) bool ndarrays (or None entries), optional
        One foreground per image; None means whole images.
    features : sequence of str, optional
        Subset of FEATURE_NAMES, as in :func:`extract`.
    n_jobs : int, optional
        Number of threads (the compiled kernels and the FFTs release the GIL);
        -1 means all cores.  Default 1.
    errors : {"raise", "nan"}
        "raise": the first bad fragment raises (with its index).  "nan": a bad
        fragment gets a row of NaN and the batch goes on (check with
        ``np.isnan(out).any(axis=1)``).
    progress : callable, optional
        ``progress(done, total)`` (:mod:`foodvision._progress`): called after
        every fragment with the number finished so far and ``len(images)``
        (from the worker threads, under a lock, so ``done`` only grows).

    Returns
    -------
    values : (n_images, n_features) float64 ndarray
    """
    if errors not in ("raise", "nan"):
        raise ValueError(f"errors must be 'raise' or 'nan', got {errors!r}")
    if isinstance(images, np.ndarray) and images.ndim == 2:
        raise ValueError("images must be a sequence of 2-D images (or a 3-D stack), got one 2-D image; "
                         "use extract() for a single image or wrap it in a list")
    images = list(images)
    if masks is None:
        masks = [None] * len(images)
    else:
        masks = list(masks)
        if len(masks) != len(images):
            raise ValueError(f"masks must have one entry per image: got {len(masks)} masks for "
                             f"{len(images)} images")
    resolved = resolve_features(features)
    out = np.empty((len(images), len(resolved.names)), dtype=np.float64)

    def work(i: int) -> None:
        try:
            out[i] = _extract_resolved(images[i], masks[i], resolved)
        except (ValueError, TypeError) as exc:
            if errors == "raise":
                raise type(exc)(f"images[{i}]: {exc}") from exc
            out[i] = np.nan

    lock = threading.Lock()
    done = [0]

    def run_chunk(lo: int, hi: int) -> None:
        for i in range(lo, hi):
            work(i)
            if progress is not None:
                with lock:
                    done[0] += 1
                    report(progress, done[0], len(images))

    n_workers = _n_workers(n_jobs, len(images))
    if n_workers == 1:
        run_chunk(0, len(images))
        return out
    step = max(1, min(64, len(images) // (4 * n_workers) or 1))
    with ThreadPoolExecutor(max_workers=n_workers) as pool:
        futures = [pool.submit(run_chunk, lo, min(lo + step, len(images))) for lo in range(0, len(images), step)]
        for f in futures:
            f.result()
    return out
