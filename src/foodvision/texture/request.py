"""A checked, planned request for texture features (:class:`FeatureRequest`, :func:`resolve_features`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from foodvision.texture._names import FEATURE_FAMILIES, FEATURE_NAMES
from foodvision.texture._plan import (
    plan_gabor,
    plan_glcm,
    plan_histogram,
    plan_lbp_var,
    plan_wavelet,
)

__all__ = ["FeatureRequest", "resolve_features"]

_INDEX = {n: i for i, n in enumerate(FEATURE_NAMES)}


@dataclass(frozen=True)
class FeatureRequest:
    """Which features to compute, and the work that takes.

    Made by :func:`resolve_features` (which also expands family names and
    caches requests); equal requests have equal ``names``.

    Parameters
    ----------
    names : tuple of str
        Distinct names from :data:`~foodvision.texture.FEATURE_NAMES`, in the
        order of the output columns.

    Attributes
    ----------
    core_flags : tuple of 6 bool
        What the compiled pass computes: LBP histogram, VAR centiles, wavelet
        energies, CS-GLCM r = 1, CS-GLCM r = 2, histogram statistics.
    do_core : bool
        Whether the compiled pass runs at all.
    gabor : tuple of int or None
        Indices into :data:`~foodvision.texture.GABOR_FREQUENCIES` to filter
        with (None: no Gabor feature asked for).
    order : ndarray of intp or None
        Positions of ``names`` in the 56-vector (read-only); None when
        ``names`` is all of FEATURE_NAMES in order.

    Raises
    ------
    ValueError
        ``names`` is empty, has an unknown name or a name twice (use
        :func:`resolve_features` for family names).
    """

    names: tuple[str, ...]
    core_flags: tuple[bool, bool, bool, bool, bool, bool] = field(init=False, repr=False, compare=False)
    do_core: bool = field(init=False, repr=False, compare=False)
    gabor: tuple[int, ...] | None = field(init=False, repr=False, compare=False)
    order: np.ndarray | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        names = tuple(self.names)
        unknown = [n for n in names if not isinstance(n, str) or n not in _INDEX]
        if not names or unknown or len(set(names)) != len(names):
            raise ValueError(f"names must be distinct names from FEATURE_NAMES, at least one; got {names!r}"
                             + (f" (unknown: {unknown})" if unknown else ""))
        want = frozenset(names)
        do_lbp, do_var = plan_lbp_var(want) or (False, False)
        do_g1, do_g2 = plan_glcm(want) or (False, False)
        flags = (do_lbp, do_var, bool(plan_wavelet(want)), do_g1, do_g2, bool(plan_histogram(want)))
        order = None if names == FEATURE_NAMES else np.array([_INDEX[n] for n in names], dtype=np.intp)
        if order is not None:
            order.setflags(write=False)     # requests are cached and shared (resolve_features)
        for k, v in (("names", names), ("core_flags", flags), ("do_core", any(flags)), ("gabor", plan_gabor(want)),
                     ("order", order)):
            object.__setattr__(self, k, v)


_ALL = FeatureRequest(FEATURE_NAMES)


def resolve_features(features: Any) -> FeatureRequest:
    """Check a feature subset and plan its work.

    Parameters
    ----------
    features : None, str or iterable of str
        None (all 56), or names from :data:`~foodvision.texture.FEATURE_NAMES`
        and/or family names from :data:`~foodvision.texture.FEATURE_FAMILIES`
        (expanded to their members, in family order).

    Returns
    -------
    FeatureRequest
        Its ``names`` are the output columns of :func:`~foodvision.texture.extract`
        for this request.  Requests are cached: the same items give the same
        (immutable) object.

    Raises
    ------
    TypeError
        ``features`` is not iterable, or an item is not a string.
    ValueError
        An unknown name, an empty request, or a name given twice.

    Examples
    --------
    >>> from foodvision.texture import resolve_features
    >>> resolve_features(["hist_mean", "wavelet"]).names
    ('hist_mean', 'wavelet_L3', 'wavelet_H1', 'wavelet_H2', 'wavelet_H3')
    """
    if features is None:
        return _ALL
    if isinstance(features, str):
        features = (features,)
    try:
        items = tuple(features)
    except TypeError:
        raise TypeError(f"features must be None or a sequence of feature names, got {type(features).__name__}") \
            from None
    try:                                   # a request seen before: its checked plan (no re-validation)
        hit = _REQUESTS.get(items)
    except TypeError:                      # unhashable items: the checks below raise the clear error
        hit = None
    if hit is not None:
        return hit
    request = _resolve(items)
    if len(_REQUESTS) >= 1024:             # bound the cache (callers normally use a handful of subsets)
        _REQUESTS.clear()
    _REQUESTS[items] = request
    return request


#: Checked requests by the caller's tuple of items (only valid ones are stored).
_REQUESTS: dict[tuple, FeatureRequest] = {}


def _resolve(items: tuple) -> FeatureRequest:
    names: list[str] = []
    for item in items:
        try:
            known = item in _INDEX
        except TypeError:                  # unhashable (e.g. a nested list)
            raise TypeError(f"features: {item!r} ({type(item).__name__}) is not a feature name; expected "
                            "names (str) from foodvision.texture.FEATURE_NAMES or families from "
                            "FEATURE_FAMILIES") from None
        if known:
            names.append(item)
        elif item in FEATURE_FAMILIES:
            names.extend(FEATURE_FAMILIES[item])
        else:
            raise ValueError(f"features: unknown feature {item!r}; expected names from "
                             f"foodvision.texture.FEATURE_NAMES (e.g. 'lbp_0', 'gabor_mean_f4') or a family "
                             f"from FEATURE_FAMILIES ({', '.join(FEATURE_FAMILIES)})")
    if not names:
        raise ValueError("features is empty: pass None for all 56 features or at least one name")
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ValueError(f"features lists {dup} more than once; give each feature once")
    if tuple(names) == FEATURE_NAMES:
        return _ALL
    return FeatureRequest(tuple(names))
