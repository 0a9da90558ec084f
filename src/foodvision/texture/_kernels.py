"""Compiled kernels of the texture features (numba, ``cache=True``, ``nogil=True``).

Private: the public functions in the family modules validate their input and
call these.  Every kernel works on a C-contiguous uint8 image and a boolean
foreground mask of the same shape.  :func:`core_features` computes every
non-Gabor family in one call (one histogram pass, one LBP/VAR pass, one
co-occurrence pass, one pass per wavelet level) and writes them straight into
the 56-vector, so a fragment costs one dispatch from Python; the Gabor family
uses :func:`fill_centered32`, :func:`spectrum_product` and :func:`abs_moments` around
OpenCV's DFTs (``_gabor_fft.py``).

One module, over 600 lines, because it is one concept: the compiled
per-fragment pass.  :func:`core_features` calls the family kernels in one
compiled function that shares a histogram and a crop between them, and the
kernels share their helpers (foreground interior, row codes, the 56-vector
offsets ``O_*``); apart, each family module would only hold a fragment of
that pass.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["RIU2_TABLE", "BIN_OF_GREY", "BIN_VALUES", "has_interior", "mask_bbox", "fg_histogram", "hist_mean",
           "lbp_var_pass", "glcm_counts", "glcm_counts_hist", "glcm_props", "level16_moments", "hist_stats",
           "haar_band_energies", "core_features", "core_features_by_family", "fill_centered32", "spectrum_product",
           "abs_moments"]

#: Offsets of the families in the 56-vector (FEATURE_NAMES order).
O_LBP, O_VAR, O_GABOR, O_WAVELET, O_GLCM, O_HIST = 0, 10, 21, 29, 33, 43


def _riu2_table() -> np.ndarray:
    """riu2 label of each 8-bit LBP code: number of 1 bits if U <= 2, else 9."""
    table = np.empty(256, dtype=np.uint8)
    for code in range(256):
        rot = ((code >> 1) | ((code & 1) << 7)) & 0xFF
        u = bin(code ^ rot).count("1")          # circular 0/1 transitions
        table[code] = bin(code).count("1") if u <= 2 else 9
    return table


#: riu2 mapping of the 256 codes of the 8-neighbour LBP (Ojala et al. 2002).
RIU2_TABLE: np.ndarray = _riu2_table()
#: Histogram family: bin (0..6) of each grey value, floor(7 g / 256), and the bin centres Val_k.
BIN_OF_GREY: np.ndarray = ((7 * np.arange(256)) >> 8).astype(np.int64)
BIN_VALUES: np.ndarray = (np.arange(7) + 0.5) * 256.0 / 7.0 - 0.5
_K12 = np.arange(1, 12, dtype=np.int64)


@njit(cache=True, nogil=True)
def has_interior(mask):
    """True when some pixel off the image border has its whole 3 x 3 neighbourhood in ``mask``."""
    h, w = mask.shape
    for r in range(1, h - 1):
        for c in range(1, w - 1):
            inside = True
            for dr in range(-1, 2):
                for dc in range(-1, 2):
                    if not mask[r + dr, c + dc]:
                        inside = False
            if inside:
                return True
    return False


@njit(cache=True, nogil=True)
def mask_bbox(mask):
    """``(r0, r1, c0, c1)``: the bounding box of the True pixels (``r0 = -1`` when there is none)."""
    h, w = mask.shape
    m8 = mask.view(np.uint8)
    r0 = -1
    r1 = 0
    c0 = w
    c1 = 0
    for r in range(h):
        row = m8[r]
        acc = 0
        for c in range(w):
            acc |= row[c]
        if acc == 0:
            continue
        if r0 < 0:
            r0 = r
        r1 = r + 1
        c = 0
        while c < c0 and row[c] == 0:
            c += 1
        c0 = min(c0, c)
        c = w
        while c > c1 and row[c - 1] == 0:
            c -= 1
        c1 = max(c1, c)
    return r0, r1, c0, c1


@njit(cache=True, nogil=True)
def fg_histogram(img, mask, use_mask):
    """256-bin grey histogram (int64 counts) of the foreground pixels.

    Branch-free (the mask bit is added) into 4 interleaved sub-histograms so that
    runs of equal grey values do not serialise on one counter.
    """
    h, w = img.shape
    sub = np.zeros((4, 256), dtype=np.int32)
    m8 = mask.view(np.uint8)
    for r in range(h):
        g = img[r]
        if use_mask:
            mk = m8[r]
            for c in range(w):
                sub[c & 3, g[c]] += mk[c]
        else:
            for c in range(w):
                sub[c & 3, g[c]] += 1
    hist = np.zeros(256, dtype=np.int64)
    for k in range(4):
        for g in range(256):
            hist[g] += sub[k, g]
    return hist


@njit(cache=True, nogil=True)
def hist_mean(hist256):
    """(number of foreground pixels, their mean grey value) from the 256-bin histogram (exact integer sums)."""
    n = 0
    s = 0
    for g in range(256):
        n += hist256[g]
        s += hist256[g] * g
    return n, s / n


@njit(cache=True, nogil=True)
def _row_codes(p, q, s, code, n2):
    """LBP codes of the pixels q[1 .. n2] of a row (p above, s below); bit k = neighbour k >= centre,
    neighbours in circular order (-1,-1) (-1,0) (-1,1) (0,1) (1,1) (1,0) (1,-1) (0,-1)."""
    for c in range(n2):
        gc = q[c + 1]
        code[c] = ((p[c] >= gc) * np.uint8(1) + (p[c + 1] >= gc) * np.uint8(2)
                   + (p[c + 2] >= gc) * np.uint8(4) + (q[c + 2] >= gc) * np.uint8(8)
                   + (s[c + 2] >= gc) * np.uint8(16) + (s[c + 1] >= gc) * np.uint8(32)
                   + (s[c] >= gc) * np.uint8(64) + (q[c] >= gc) * np.uint8(128))


@njit(cache=True, nogil=True, fastmath={"reassoc", "nsz", "contract"})
def _row_var(p, q, s, vn, n2):
    """VAR numerators 8 sum(g^2) - (sum g)^2 of the 8 neighbours, in float32: exact, as every
    partial sum is an integer below 2^24 (at most 8 * 255^2 * 8 = 4 161 600)."""
    for c in range(n2):
        a0 = np.float32(p[c])
        a1 = np.float32(p[c + 1])
        a2 = np.float32(p[c + 2])
        a3 = np.float32(q[c + 2])
        a4 = np.float32(s[c + 2])
        a5 = np.float32(s[c + 1])
        a6 = np.float32(s[c])
        a7 = np.float32(q[c])
        t1 = a0 + a1 + a2 + a3 + a4 + a5 + a6 + a7
        t2 = a0 * a0 + a1 * a1 + a2 * a2 + a3 * a3 + a4 * a4 + a5 * a5 + a6 * a6 + a7 * a7
        vn[c] = np.float32(8.0) * t2 - t1 * t1


@njit(cache=True, nogil=True)
def _row_interior(mp, mq, ms, inter, n2):
    """1 where the whole 3 x 3 neighbourhood of mq[1 .. n2] is foreground (uint8 masks)."""
    for c in range(n2):
        inter[c] = (mp[c] & mp[c + 1] & mp[c + 2] & mq[c] & mq[c + 1] & mq[c + 2]
                    & ms[c] & ms[c + 1] & ms[c + 2])


@njit(cache=True, nogil=True)
def lbp_var_pass(img, mask, use_mask, table, do_lbp, do_var):
    """One pass over the interior pixels: riu2 LBP histogram and the 11 VAR centiles.

    A pixel is interior when it is not on the image border and (with a mask) its
    whole 3 x 3 neighbourhood is foreground.  Returns ``(lbp_counts[10],
    centile_num[11], n)``: ``centile_num[k-1]`` is the value of rank
    ``ceil(k n / 12) - 1`` among the ``n`` interior VAR numerators
    ``8 sum(g^2) - (sum g)^2`` (VAR = numerator / 64), found by exact two-level
    counting (:func:`_select_counting`).  Each row is done by small branch-free
    loops that vectorise (codes, numerators, interior flags), then one loop that
    histograms the 256 codes (4 interleaved sub-histograms, so that runs of one
    code do not serialise); the codes' counts are mapped to riu2 labels at the end.
    """
    h, w = img.shape
    sub = np.zeros((4, 256), dtype=np.int32)
    n2 = max(w - 2, 0)
    rows = max(h - 2, 0)
    code = np.zeros(n2, dtype=np.uint8)
    vall = np.zeros(rows * n2 if do_var else 1, dtype=np.float32)
    iall = np.ones(rows * n2, dtype=np.uint8)
    m8 = mask.view(np.uint8)
    n = 0
    for r in range(1, h - 1):
        inter = iall[(r - 1) * n2:r * n2]
        if do_lbp:
            _row_codes(img[r - 1], img[r], img[r + 1], code, n2)
        if do_var:
            _row_var(img[r - 1], img[r], img[r + 1], vall[(r - 1) * n2:r * n2], n2)
        if use_mask:
            _row_interior(m8[r - 1], m8[r], m8[r + 1], inter, n2)
        if do_lbp:
            for c in range(n2):
                sub[c & 3, code[c]] += inter[c]
        for c in range(n2):
            n += inter[c]
    counts = np.zeros(10, dtype=np.int64)
    for k in range(4):
        for j in range(256):
            counts[table[j]] += sub[k, j]
    cent = np.zeros(11, dtype=np.int64)
    if do_var and n > 0:
        cent = _select_counting(vall, iall, (_K12 * n + 11) // 12 - 1)
    return counts, cent, n


@njit(cache=True, nogil=True)
def _select_counting(vals, flags, ranks):
    """Values of ascending ``ranks`` among the ``vals[i]`` with ``flags[i] = 1``, exactly, in O(n).

    ``vals`` hold non-negative integers below 2^20 (as float32, exact).  Level 1
    counts the flagged values by their high bits (v >> 8, 4096 buckets) and
    locates each rank's bucket; level 2 counts the low 8 bits of the values in
    those buckets (the others go to a spare row), so every rank is resolved by
    counting alone: no sort, no branch on the data.
    """
    nb = 4096
    h1 = np.zeros(nb + 1, dtype=np.int32)
    m = vals.shape[0]
    for i in range(m):
        h1[np.int32(vals[i]) >> 8] += flags[i]
    k = ranks.shape[0]
    bucket = np.zeros(k, dtype=np.int32)
    inner = np.zeros(k, dtype=np.int32)
    j = 0
    cum = 0
    for b in range(nb + 1):
        nxt = cum + h1[b]
        while j < k and ranks[j] < nxt:
            bucket[j] = b
            inner[j] = ranks[j] - cum
            j += 1
        cum = nxt
        if j == k:
            break
    slot = np.full(nb + 1, k, dtype=np.int32)    # k = spare row for the buckets not needed
    for j in range(k):
        slot[bucket[j]] = j                       # equal buckets share one row
    h2 = np.zeros((k + 1) * 256, dtype=np.int32)
    for i in range(m):
        v = np.int32(vals[i])
        h2[slot[v >> 8] * 256 + (v & 255)] += flags[i]
    out = np.zeros(k, dtype=np.int64)
    for j in range(k):
        row = slot[bucket[j]] * 256
        c = 0
        t = inner[j]
        for low in range(256):
            c += h2[row + low]
            if c > t:
                out[j] = (np.int64(bucket[j]) << 8) + low
                break
    return out


@njit(cache=True, nogil=True)
def glcm_counts(img, mask, use_mask, do_r1, do_r2):
    """:func:`glcm_counts_hist` without the histogram."""
    c1, c2, _ = glcm_counts_hist(img, mask, use_mask, do_r1, do_r2)
    return c1, c2


@njit(cache=True, nogil=True)
def glcm_counts_hist(img, mask, use_mask, do_r1, do_r2):
    """Ordered foreground pairs at chessboard distance 1 and 2, counted over half rings.

    The image is quantised (grey >> 4) into a uint8 copy padded by 2 pixels in
    which background and outside pixels get the extra level 16, so the inner
    loop needs no bounds or mask tests; row/column 16 of the 17 x 17 counts are
    then dropped.  Only one offset of each opposite pair is visited (4 for
    r = 1, 8 for r = 2; each into its own int32 table, and even and odd columns
    into separate tables, so that the increments of one pixel and of
    neighbouring pixels with equal levels do not wait on each other); the
    caller adds the transpose.  Returns two
    (16, 16) int64 arrays (zeros for a radius not asked for) and the 256-bin
    foreground histogram (counted in the quantisation pass).
    """
    h, w = img.shape
    W = w + 4
    q = np.full((h + 4) * W, 16, dtype=np.uint8)
    m8 = mask.view(np.uint8)
    sub = np.zeros((4, 256), dtype=np.int32)     # the foreground histogram, in the same pass
    for r in range(h):
        g = img[r]
        qr = q[(r + 2) * W + 2:]
        if use_mask:
            mk = m8[r]
            for c in range(w):
                qr[c] = (g[c] >> 4) if mk[c] else 16
            for c in range(w):
                sub[c & 3, g[c]] += mk[c]
        else:
            for c in range(w):
                qr[c] = g[c] >> 4
            for c in range(w):
                sub[c & 3, g[c]] += 1
    hist = np.zeros(256, dtype=np.int64)
    for k in range(4):
        for j in range(256):
            hist[j] += sub[k, j]
    T = 17 * 17
    acc1 = np.zeros(8 * T if do_r1 else 1, dtype=np.int32)
    acc2 = np.zeros(16 * T if do_r2 else 1, dtype=np.int32)
    for r in range(2, h + 2):
        # row slices indexed from 0 (numba then needs no negative-index handling)
        q0 = q[r * W + 2:]
        qa = q[(r + 1) * W:]             # qa[c + 2 + d] = q[r + 1, c + 2 + d]
        qb = q[(r + 2) * W:]
        for c in range(w):
            a = q0[c]
            if a == 16:
                continue
            b = np.int64(a) * 17 + (c & 1) * (4 * T)     # even and odd columns: separate tables
            if do_r1:
                acc1[b + q0[c + 1]] += 1
                acc1[T + b + qa[c + 1]] += 1
                acc1[2 * T + b + qa[c + 2]] += 1
                acc1[3 * T + b + qa[c + 3]] += 1
            if do_r2:
                b += (c & 1) * (4 * T)
                acc2[b + q0[c + 2]] += 1
                acc2[T + b + qa[c]] += 1
                acc2[2 * T + b + qa[c + 4]] += 1
                acc2[3 * T + b + qb[c]] += 1
                acc2[4 * T + b + qb[c + 1]] += 1
                acc2[5 * T + b + qb[c + 2]] += 1
                acc2[6 * T + b + qb[c + 3]] += 1
                acc2[7 * T + b + qb[c + 4]] += 1
    c1 = np.zeros((16, 16), dtype=np.int64)
    c2 = np.zeros((16, 16), dtype=np.int64)
    for i in range(16):
        for j in range(16):
            if do_r1:
                s1 = 0
                for k in range(8):
                    s1 += acc1[k * T + i * 17 + j]
                c1[i, j] = s1
            if do_r2:
                s2 = 0
                for k in range(16):
                    s2 += acc2[k * T + i * 17 + j]
                c2[i, j] = s2
    return c1, c2, hist


@njit(cache=True, nogil=True)
def glcm_props(counts, mu, sigma):
    """Entropy (bits), energy, contrast, homogeneity, correlation of symmetric-ised ``counts`` (appendix A).

    ``counts`` (16 x 16 int64) holds one offset of each opposite pair; the
    matrix used is ``(counts + counts.T) / sum``.  ``mu`` and ``sigma`` are the
    mean and population standard deviation of the quantised foreground;
    sigma = 0 gives correlation 1.
    """
    total = 0.0
    for i in range(16):
        for j in range(16):
            total += counts[i, j] + counts[j, i]
    ent = 0.0
    eng = 0.0
    con = 0.0
    hom = 0.0
    cor = 0.0
    for i in range(16):
        for j in range(16):
            p = (counts[i, j] + counts[j, i]) / total
            if p > 0.0:
                ent -= p * np.log2(p)
                eng += p * p
                d = i - j
                con += d * d * p
                hom += p / (1.0 + abs(d))
                cor += (i - mu) * (j - mu) * p
    cor = cor / (sigma * sigma) if sigma > 0.0 else 1.0
    return ent, eng, con, hom, cor


@njit(cache=True, nogil=True)
def hist_stats(hist256, bin_of_grey, values):
    """7 normalised bins and mean, variance, entropy (bits), energy, skewness, kurtosis (appendix B).

    ``bin_of_grey`` maps grey 0..255 to bin 0..6, ``values`` holds Val_k.
    Variance 0 gives skewness = kurtosis = 0.
    """
    nb = values.shape[0]
    out = np.zeros(nb + 6, dtype=np.float64)
    total = 0.0
    for g in range(256):
        out[bin_of_grey[g]] += hist256[g]
        total += hist256[g]
    mean = 0.0
    for k in range(nb):
        out[k] /= total
        mean += values[k] * out[k]
    m2 = 0.0
    m3 = 0.0
    m4 = 0.0
    ent = 0.0
    eng = 0.0
    for k in range(nb):
        p = out[k]
        d = values[k] - mean
        m2 += d * d * p
        m3 += d * d * d * p
        m4 += d * d * d * d * p
        if p > 0.0:
            ent -= p * np.log2(p)
        eng += p * p
    out[nb] = mean
    out[nb + 1] = m2
    out[nb + 2] = ent
    out[nb + 3] = eng
    if m2 > 0.0:
        out[nb + 4] = m3 / m2 ** 1.5
        out[nb + 5] = m4 / (m2 * m2) - 3.0
    return out


@njit(cache=True, nogil=True)
def level16_moments(hist256):
    """Mean and population standard deviation of grey // 16 from the 256-bin foreground histogram."""
    n = 0.0
    s1 = 0.0
    for g in range(256):
        n += hist256[g]
        s1 += hist256[g] * (g >> 4)
    mu = s1 / n
    s2 = 0.0
    for g in range(256):
        d = (g >> 4) - mu
        s2 += hist256[g] * d * d
    return mu, np.sqrt(s2 / n)


@njit(cache=True, nogil=True, fastmath={"reassoc", "nsz", "contract"})
def _ll_level(x, y, s, lo, r1, c1):
    """y[r, c] = Haar low-pass (a + b + c + d) / 2 of the 2 x 2 block x[r, c], x[r, c+s], x[r+s, c],
    x[r+s, c+s] for lo <= r < r1, lo <= c < c1; returns the sum of y^2 over these positions.

    (Row slices indexed from 0, so that numba's negative-index handling does not
    stop the loop from vectorising.)
    """
    e = 0.0
    n = c1 - lo
    for r in range(lo, r1):
        a0 = x[r, lo:]
        a1 = x[r, lo + s:]
        b0 = x[r + s, lo:]
        b1 = x[r + s, lo + s:]
        yr = y[r, lo:]
        for c in range(n):
            v = 0.5 * ((a0[c] + a1[c]) + (b0[c] + b1[c]))
            yr[c] = v
            e += v * v
    return e


@njit(cache=True, nogil=True, fastmath={"reassoc", "nsz", "contract"})
def _ll_energy(x, s, lo, r1, c1):
    """:func:`_ll_level` without storing the low-pass (the last level needs only its energy)."""
    e = 0.0
    n = c1 - lo
    for r in range(lo, r1):
        a0 = x[r, lo:]
        a1 = x[r, lo + s:]
        b0 = x[r + s, lo:]
        b1 = x[r + s, lo + s:]
        for c in range(n):
            v = 0.5 * ((a0[c] + a1[c]) + (b0[c] + b1[c]))
            e += v * v
    return e


@njit(cache=True, nogil=True, fastmath={"reassoc", "nsz", "contract"})
def haar_band_energies(img, mask, use_mask, mean, levels):
    """Band energies of the 2-D Haar DWT averaged over every placement of the dyadic grid.

    The signal is ``img - mean`` on the foreground, 0 elsewhere, placed in a
    zero grid with pad = 2**levels - 1 rows/columns around it (so nothing
    wraps).  Level j (dilation s = 2**(j-1)) computes the undecimated Haar
    low-pass LL_j of the 2 x 2 block ``x[r, c], x[r, c+s], x[r+s, c],
    x[r+s, c+s]`` at every block position that touches the support of
    LL_{j-1} (LL_0 = x).  The Haar block transform is orthonormal, so at each
    position HL^2 + LH^2 + HH^2 = (a^2 + b^2 + c^2 + d^2) - LL^2 and, as every
    pixel of the support lies in exactly 4 blocks, the summed level-j detail
    energy is ``4 E_{j-1} - E_j`` with ``E_j = sum LL_j^2``.  Dividing by 4**j
    (the mean over the 4**j grid placements of the decimated DWT) gives, with
    ``F_j = E_j / 4**j``: ``E_Hj = F_{j-1} - F_j`` and ``E_LL = F_levels``.
    Returns ``[E_LL_levels, E_H1, ..., E_H_levels]``; they add up to
    ``sum(x**2)`` (Parseval).
    """
    h, w = img.shape
    pad = (1 << levels) - 1
    a = np.zeros((h + 2 * pad, w + 2 * pad), dtype=np.float64)
    b = np.zeros((h + 2 * pad, w + 2 * pad), dtype=np.float64)
    m8 = mask.view(np.uint8)
    e0 = 0.0
    for r in range(h):
        g = img[r]
        ar = a[r + pad, pad:]
        if use_mask:
            mk = m8[r]
            for c in range(w):
                v = (g[c] - mean) * mk[c]
                ar[c] = v
                e0 += v * v
        else:
            for c in range(w):
                v = g[c] - mean
                ar[c] = v
                e0 += v * v
    out = np.zeros(levels + 1, dtype=np.float64)
    f_prev = e0
    scale = 1.0
    s = 1
    lo = pad
    for lev in range(levels):
        scale *= 0.25
        lo -= s                              # block positions touching the support start s earlier
        if lev == levels - 1:
            e = _ll_energy(a if lev % 2 == 0 else b, s, lo, pad + h, pad + w)   # last level: energy only
        elif lev % 2 == 0:
            e = _ll_level(a, b, s, lo, pad + h, pad + w)
        else:
            e = _ll_level(b, a, s, lo, pad + h, pad + w)
        f = e * scale
        out[lev + 1] = max(f_prev - f, 0.0)
        f_prev = f
        s *= 2
    out[0] = f_prev
    return out


@njit(cache=True, nogil=True)
def core_features(img, mask, use_mask, do_lbp, do_var, do_wav, do_g1, do_g2, do_hist, out):
    """Every non-Gabor family of one (cropped) fragment, written into the 56-vector ``out``.

    Entries of families not asked for are left untouched.  Returns ``(n, mean)``:
    the number of foreground pixels and their mean grey value (for the Gabor
    family's background treatment).
    """
    do_glcm = do_g1 or do_g2
    if do_glcm:                  # the co-occurrence pass also counts the grey histogram
        c1, c2, hist = glcm_counts_hist(img, mask, use_mask, do_g1, do_g2)
    else:
        hist = fg_histogram(img, mask, use_mask)
    n, mean = hist_mean(hist)
    if do_lbp or do_var:
        counts, cent, n_in = lbp_var_pass(img, mask, use_mask, RIU2_TABLE, do_lbp, do_var)
        if do_lbp:
            for k in range(10):
                out[O_LBP + k] = counts[k] / n_in
        if do_var:                                   # ranks ceil(k n / 12) - 1, exact integer arithmetic
            for k in range(11):
                out[O_VAR + k] = cent[k] / 64.0
    if do_wav:
        e = haar_band_energies(img, mask, use_mask, mean, 3)
        total = e[0] + e[1] + e[2] + e[3]
        for k in range(4):
            out[O_WAVELET + k] = e[k] / total if total > 0.0 else 0.0
    if do_glcm:
        mu, sigma = level16_moments(hist)
        if do_g1:
            p = glcm_props(c1, mu, sigma)
            for k in range(5):
                out[O_GLCM + k] = p[k]
        if do_g2:
            p = glcm_props(c2, mu, sigma)
            for k in range(5):
                out[O_GLCM + 5 + k] = p[k]
    if do_hist:
        st = hist_stats(hist, BIN_OF_GREY, BIN_VALUES)
        for k in range(13):
            out[O_HIST + k] = st[k]
    return n, mean


def core_features_by_family(img, mask, use_mask, do_lbp, do_var, do_wav, do_g1, do_g2, do_hist, out):
    """:func:`core_features` composed in Python: the same kernels and the same arithmetic, one compiled
    call per family asked for.

    Only the families asked for are ever compiled: with an empty numba cache,
    a model using the co-occurrence and wavelet families compiles those kernels
    (and the histogram's) and not the LBP/VAR pass or the histogram statistics,
    which halves the first run's compile time; it costs one Python-to-compiled
    dispatch per family per fragment (a few microseconds).  Same results as
    :func:`core_features` (the tests compare them).
    """
    do_glcm = do_g1 or do_g2
    if do_glcm:
        c1, c2, hist = glcm_counts_hist(img, mask, use_mask, do_g1, do_g2)
    else:
        hist = fg_histogram(img, mask, use_mask)
    n, mean = hist_mean(hist)
    if do_lbp or do_var:
        counts, cent, n_in = lbp_var_pass(img, mask, use_mask, RIU2_TABLE, do_lbp, do_var)
        if do_lbp:
            out[O_LBP:O_LBP + 10] = counts[:10] / n_in
        if do_var:
            out[O_VAR:O_VAR + 11] = cent[:11] / 64.0
    if do_wav:
        e = haar_band_energies(img, mask, use_mask, mean, 3)
        total = e[0] + e[1] + e[2] + e[3]
        out[O_WAVELET:O_WAVELET + 4] = e[:4] / total if total > 0.0 else 0.0
    if do_glcm:
        mu, sigma = level16_moments(hist)
        if do_g1:
            out[O_GLCM:O_GLCM + 5] = glcm_props(c1, mu, sigma)[:5]
        if do_g2:
            out[O_GLCM + 5:O_GLCM + 10] = glcm_props(c2, mu, sigma)[:5]
    if do_hist:
        out[O_HIST:O_HIST + 13] = hist_stats(hist, BIN_OF_GREY, BIN_VALUES)[:13]
    return n, mean


@njit(cache=True, nogil=True)
def fill_centered32(img, mask, use_mask, mean, out):
    """``out`` (P x 2Q float32 view of a complex DFT grid) = img - mean on the foreground (top-left
    h x w block, real parts), 0 elsewhere (all imaginary parts)."""
    h, w = img.shape
    P = out.shape[0]
    m8 = mask.view(np.uint8)
    m32 = np.float32(mean)
    for r in range(h):
        o = out[r]
        g = img[r]
        if use_mask:
            mk = m8[r]
            for c in range(w):
                o[2 * c] = (np.float32(g[c]) - m32) * np.float32(mk[c])
                o[2 * c + 1] = 0.0
        else:
            for c in range(w):
                o[2 * c] = np.float32(g[c]) - m32
                o[2 * c + 1] = 0.0
        o2 = out[r, 2 * w:]
        for c in range(o2.shape[0]):
            o2[c] = 0.0
    for r in range(h, P):
        o = out[r]
        for c in range(o.shape[0]):
            o[c] = 0.0


@njit(cache=True, nogil=True, fastmath={"nsz", "contract"})
def spectrum_product(xf, qa, qb, zf):
    """Z = X H for a (P, Q) complex64 spectrum X and a filter spectrum H = A + jB stored by half.

    ``xf``, ``zf``: (P, 2 Q) float32 views (re, im interleaved).  A and B are real
    and even in the row index (the sampled kernel's real and imaginary parts are
    even in y), so only rows 0 .. P/2 are stored: ``qa[k'] = A[k']``,
    ``qb[k'] = B[k']`` (P/2 + 1, Q) float32, row k reads row min(k, P - k).
    """
    P = xf.shape[0]
    Q = qa.shape[1]
    hp = P // 2
    for k in range(P):
        kq = k if k <= hp else P - k
        xr_ = xf[k]
        ar = qa[kq]
        br = qb[kq]
        zr = zf[k]
        for l in range(Q):
            xr = xr_[2 * l]
            xi = xr_[2 * l + 1]
            a = ar[l]
            b = br[l]
            zr[2 * l] = xr * a - xi * b
            zr[2 * l + 1] = xr * b + xi * a


@njit(cache=True, nogil=True, fastmath={"reassoc", "nsz", "contract"})
def abs_moments(zf, mask, use_mask, h, w, n):
    """Mean and population standard deviation of |z| over the foreground, in one pass.

    ``zf`` is the (P, 2 Q) float32 view of OpenCV's complex DFT output (re, im
    interleaved); ``mask`` (h x w) is the foreground of its top-left h x w block
    and ``n`` its number of True pixels.  |z| is evaluated in float32 and
    accumulated, with its square, in float64, so the variance
    ``mean(a^2) - mean(a)^2`` is that of the float32 values up to float64
    rounding (no cancellation at float32 precision).
    """
    m8 = mask.view(np.uint8)
    s1 = 0.0
    s2 = 0.0
    for r in range(h):
        zr = zf[r]
        a1 = 0.0
        a2 = 0.0
        if use_mask:
            mr = m8[r]
            for c in range(w):
                re = zr[2 * c]
                im = zr[2 * c + 1]
                a = np.float64(np.sqrt(re * re + im * im) * np.float32(mr[c]))
                a1 += a
                a2 += a * a
        else:
            for c in range(w):
                re = zr[2 * c]
                im = zr[2 * c + 1]
                a = np.float64(np.sqrt(re * re + im * im))
                a1 += a
                a2 += a * a
        s1 += a1
        s2 += a2
    mean = s1 / n
    var = s2 / n - mean * mean
    return mean, np.sqrt(var) if var > 0.0 else 0.0
