"""Which work each feature family needs for a set of requested feature names.

Private: :func:`foodvision.texture.resolve_features` turns a request into a
:class:`~foodvision.texture.FeatureRequest` with these; the family modules use
them for their own full-family calls.  Each function returns None when the
family is not needed at all.
"""

from __future__ import annotations

from foodvision.texture._names import FEATURE_FAMILIES, GABOR_LABELS

__all__ = ["plan_lbp_var", "plan_gabor", "plan_wavelet", "plan_glcm", "plan_histogram"]

_LBP_NAMES = FEATURE_FAMILIES["lbp_var"][:10]
_VAR_NAMES = FEATURE_FAMILIES["lbp_var"][10:]
_GLCM_R1 = tuple(n for n in FEATURE_FAMILIES["cs_glcm"] if n.endswith("_r1"))
_GLCM_R2 = tuple(n for n in FEATURE_FAMILIES["cs_glcm"] if n.endswith("_r2"))


def plan_lbp_var(want: frozenset[str]) -> tuple[bool, bool] | None:
    """(do_lbp, do_var) for the requested names, or None when the family is not needed."""
    do_lbp = any(n in want for n in _LBP_NAMES)
    do_var = any(n in want for n in _VAR_NAMES)
    return (do_lbp, do_var) if (do_lbp or do_var) else None


def plan_gabor(want: frozenset[str]) -> tuple[int, ...] | None:
    """Indices of the Gabor frequencies asked for (ascending kernel radius), or None."""
    which = tuple(i for i, k in enumerate(GABOR_LABELS)
                  if f"gabor_mean_f{k}" in want or f"gabor_std_f{k}" in want)
    return which or None


def plan_wavelet(want: frozenset[str]) -> bool | None:
    """True when any wavelet feature is asked for, else None."""
    return True if any(n in want for n in FEATURE_FAMILIES["wavelet"]) else None


def plan_glcm(want: frozenset[str]) -> tuple[bool, bool] | None:
    """(do_r1, do_r2) of the co-occurrence radii, or None when the family is not needed."""
    do1 = any(n in want for n in _GLCM_R1)
    do2 = any(n in want for n in _GLCM_R2)
    return (do1, do2) if (do1 or do2) else None


def plan_histogram(want: frozenset[str]) -> bool | None:
    """True when any histogram feature is asked for, else None."""
    return True if any(n in want for n in FEATURE_FAMILIES["histogram"]) else None
