"""An independent, straightforward implementation of the 56 features, for the tests.

Written from the definitions (docs/spec-notes.md, docs/texture.md) with plain numpy,
scipy.signal and PyWavelets, sharing no code with foodvision.texture.
"""

from __future__ import annotations

import math

import numpy as np
import pywt
from scipy import signal


def interior(mask: np.ndarray) -> np.ndarray:
    h, w = mask.shape
    out = np.zeros_like(mask)
    for r in range(1, h - 1):
        for c in range(1, w - 1):
            out[r, c] = mask[r - 1:r + 2, c - 1:c + 2].all()
    return out


def riu2(bits: list[int]) -> int:
    u = sum(bits[i] != bits[(i + 1) % 8] for i in range(8))
    return sum(bits) if u <= 2 else 9


def lbp_var(img: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    g = img.astype(np.int64)
    inn = interior(mask)
    ring = [(-1, -1), (-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1)]
    labels, variances = [], []
    for r, c in zip(*np.nonzero(inn)):
        nb = [g[r + dr, c + dc] for dr, dc in ring]
        labels.append(riu2([int(v >= g[r, c]) for v in nb]))
        variances.append(np.var(np.array(nb, dtype=np.float64)))
    hist = np.bincount(labels, minlength=10) / len(labels)
    v = np.sort(variances)
    n = len(v)
    cent = np.array([v[math.ceil(k * n / 12) - 1] for k in range(1, 12)])
    return hist, cent


def glcm_matrix(img: np.ndarray, mask: np.ndarray, r: int) -> np.ndarray:
    q = img.astype(np.int64) // 16
    h, w = q.shape
    c = np.zeros((16, 16), dtype=np.int64)
    ring = [(dr, dc) for dr in range(-r, r + 1) for dc in range(-r, r + 1) if max(abs(dr), abs(dc)) == r]
    for y in range(h):
        for x in range(w):
            if not mask[y, x]:
                continue
            for dr, dc in ring:
                yy, xx = y + dr, x + dc
                if 0 <= yy < h and 0 <= xx < w and mask[yy, xx]:
                    c[q[y, x], q[yy, xx]] += 1
    return c / c.sum()


def glcm_props(img: np.ndarray, mask: np.ndarray, r: int) -> np.ndarray:
    c = glcm_matrix(img, mask, r)
    q = (img.astype(np.int64) // 16)[mask].astype(np.float64)
    mu, sd = q.mean(), q.std()
    i, j = np.meshgrid(np.arange(16), np.arange(16), indexing="ij")
    nz = c > 0
    ent = -np.sum(c[nz] * np.log2(c[nz]))
    eng = np.sum(c ** 2)
    con = np.sum((i - j) ** 2 * c)
    hom = np.sum(c / (1 + np.abs(i - j)))
    cor = np.sum((i - mu) * (j - mu) * c) / sd ** 2 if sd > 0 else 1.0
    return np.array([ent, eng, con, hom, cor])


def histogram(img: np.ndarray, mask: np.ndarray) -> np.ndarray:
    g = img[mask].astype(np.int64)
    edges = [math.ceil(256 * k / 7) for k in range(8)]     # integer g in bin k iff edges[k] <= g < edges[k+1]
    nh = np.array([np.mean((g >= edges[k]) & (g < edges[k + 1])) for k in range(7)])
    val = np.array([(k + 0.5) * 256 / 7 - 0.5 for k in range(7)])
    mean = np.sum(val * nh)
    var = np.sum((val - mean) ** 2 * nh)
    nz = nh > 0
    ent = -np.sum(nh[nz] * np.log2(nh[nz]))
    eng = np.sum(nh ** 2)
    ske = np.sum((val - mean) ** 3 * nh) / var ** 1.5 if var > 0 else 0.0
    kur = np.sum((val - mean) ** 4 * nh) / var ** 2 - 3 if var > 0 else 0.0
    return np.concatenate([nh, [mean, var, ent, eng, ske, kur]])


def gabor(img: np.ndarray, mask: np.ndarray) -> np.ndarray:
    x = np.where(mask, img - img[mask].mean(), 0.0)
    out = []
    fsig = math.sqrt(2 * math.log(2)) / (2 * math.pi) * 3
    for k in (4, 8, 16, 32):
        f = math.sqrt(2) / k
        sigma = fsig / f
        rad = math.ceil(3 * sigma)
        yy, xx = np.mgrid[-rad:rad + 1, -rad:rad + 1]
        rho = np.sqrt(xx ** 2 + yy ** 2)
        kern = np.exp(-rho ** 2 / (2 * sigma ** 2)) / (2 * math.pi * sigma ** 2) * np.exp(2j * math.pi * f * rho)
        mag = np.abs(signal.convolve2d(x, kern, mode="same", boundary="fill", fillvalue=0))[mask]
        out += [mag.mean(), mag.std()]
    return np.array(out)


def wavelet(img: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Mean over the 64 placements of the dyadic grid of the decimated Haar DWT band energies."""
    rows = np.nonzero(mask.any(axis=1))[0]
    cols = np.nonzero(mask.any(axis=0))[0]
    sub = img[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1].astype(np.float64)
    m = mask[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
    x = np.where(m, sub - sub[m].mean(), 0.0)
    h, w = x.shape
    e = np.zeros(4)
    for oy in range(8):
        for ox in range(8):
            y = np.pad(x, ((oy, (-(h + oy)) % 8), (ox, (-(w + ox)) % 8)))
            coeffs = pywt.wavedec2(y, "haar", mode="periodization", level=3)
            e += [np.sum(coeffs[0] ** 2)] + [sum(np.sum(d ** 2) for d in coeffs[lev]) for lev in (3, 2, 1)]
    return e / e.sum() if e.sum() > 0 else np.zeros(4)


def all_features(img: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    if mask is None:
        mask = np.ones(img.shape, dtype=bool)
    hist, cent = lbp_var(img, mask)
    return np.concatenate([hist, cent, gabor(img, mask), wavelet(img, mask),
                           glcm_props(img, mask, 1), glcm_props(img, mask, 2), histogram(img, mask)])
