"""Ray paths through a fillet's height field, shared by the phantom, the X-ray lines and the stripe.

Private helpers around :mod:`foodvision.sim.poultry._kernels`; ``f`` is a
:class:`foodvision.sim.poultry.phantom.Fillet` (scene mm, ``docs/conventions.md``).
"""

import numpy as np

import foodvision.sim.poultry._kernels as K


def slice_extents(f, zs: np.ndarray, margin: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per slice z (mm): max height + 0.5 mm and x-extent of fillet ``f`` widened by ``margin`` (mm).

    Returns ``(hmax, xlo, xhi)``, each (len(zs),); a slice that misses the
    fillet has ``hmax = 0``, ``xlo = inf``, ``xhi = -inf``.
    """
    x0, x1, _, _ = f.bbox_xz()
    xs = np.arange(x0, x1 + 1e-9, 0.5)
    h = f.height(xs[None, :] + 0 * zs[:, None], zs[:, None] + 0 * xs[None, :])
    hmax = h.max(axis=1)
    pos = h > 0
    any_ = pos.any(axis=1)
    first = np.argmax(pos, axis=1)
    last = xs.size - 1 - np.argmax(pos[:, ::-1], axis=1)
    xlo = np.where(any_, xs[first] - margin, np.inf)
    xhi = np.where(any_, xs[last] + margin, -np.inf)
    return np.where(any_, hmax + 0.5, 0.0), xlo, xhi


def accumulate_meat_paths(meat: np.ndarray, f, zs: np.ndarray, src: np.ndarray, dirs: np.ndarray,
                          pad_mm: float = 1.0) -> bool:
    """``meat[t] = max(meat[t], path through fillet f)`` for the slices ``zs`` (mm) that ``f`` spans.

    ``meat`` is ``(len(zs), len(dirs))`` mm, updated in place; a slice is
    spanned when it lies within the fillet's bounding box widened by ``pad_mm``
    along z.  Returns False (and leaves ``meat`` alone) when ``f`` spans none
    of the slices.
    """
    _, _, z0, z1 = f.bbox_xz()
    sel = (zs >= z0 - pad_mm) & (zs <= z1 + pad_mm)
    if not sel.any():
        return False
    zz = np.ascontiguousarray(zs[sel])
    meat[sel] = np.maximum(meat[sel], K.meat_paths(f.grid, f.params(), zz, *slice_extents(f, zz),
                                                   src[0], src[1], dirs))
    return True


def layer_grids(f) -> dict:
    """Height fields (mm above the belt) bounding the fillet's layers, from the top down.

    ``top`` (the surface), ``skin`` (bottom of the skin), ``fat`` (bottom of the fat under it) and, for a
    fold, ``gap_hi`` / ``gap_lo`` (the air gap between the folded flap and the base).  Absent layers are
    left out.
    """
    out = {"top": f.grid}
    below = f.grid
    if getattr(f, "skin_mm", 0.0) > 0:
        below = np.maximum(below - f.skin_mm, 0.0)
        out["skin"] = np.ascontiguousarray(below)
    if getattr(f, "fat", None) is not None:
        below = np.maximum(below - f.fat, 0.0)
        out["fat"] = np.ascontiguousarray(below)
    if getattr(f, "gap_lo", None) is not None:
        out["gap_hi"] = np.ascontiguousarray(f.gap_hi)
        out["gap_lo"] = np.ascontiguousarray(f.gap_lo)
    return out


def fillet_layer_paths(f, zs: np.ndarray, src: np.ndarray, dirs: np.ndarray, pad_mm: float = 1.0):
    """Path lengths (mm) of each ray through each layer of fillet ``f`` for the slices it spans.

    Returns ``(sel, paths)``: ``sel`` the boolean mask of the slices ``zs`` spanned (None when none),
    ``paths`` {``total`` (surface to belt), ``meat``, and ``skin``, ``fat``, ``air`` where present}, each
    ``(sel.sum(), len(dirs))``.  A layer between two height fields ``a <= b`` has path ``P(b) - P(a)`` with
    ``P(h)`` the path below ``h`` (exact for the near-vertical fan beam through stacked height fields).
    """
    _, _, z0, z1 = f.bbox_xz()
    sel = (zs >= z0 - pad_mm) & (zs <= z1 + pad_mm)
    if not sel.any():
        return None, {}
    zz = np.ascontiguousarray(zs[sel])
    ext = slice_extents(f, zz)
    prm = f.params()
    grids = layer_grids(f)
    P = {k: K.meat_paths(np.ascontiguousarray(g, dtype=np.float64), prm, zz, *ext, src[0], src[1], dirs)
         for k, g in grids.items()}
    total = P["top"]
    out = {"total": total}
    meat = total.copy()
    if "skin" in P:
        out["skin"] = np.clip(total - P["skin"], 0.0, None)
        meat -= out["skin"]
    if "fat" in P:
        upper = P["skin"] if "skin" in P else total
        out["fat"] = np.clip(upper - P["fat"], 0.0, None)
        meat -= out["fat"]
    if "gap_hi" in P:
        out["air"] = np.clip(P["gap_hi"] - P["gap_lo"], 0.0, None)
        meat -= out["air"]
    out["meat"] = np.clip(meat, 0.0, None)
    return sel, out
