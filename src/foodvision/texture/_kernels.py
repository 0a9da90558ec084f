"""Compiled kernels of the texture features (numba, ``cache=True``, ``nogil=True``).

Private: the public functions in the family modules validate their input and
call these.  Every kernel works on a C-contiguous uint8 image and a boolean
foreground mask of the same shape and touches each pixel once per pass.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["RIU2_TABLE", "has_interior", "fg_histogram", "lbp_var_pass", "select_ranks", "glcm_counts",
           "glcm_props", "level16_moments", "hist_stats", "fill_centered", "haar_band_energies", "gabor_moments"]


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
def fg_histogram(img, mask, use_mask):
    """256-bin grey histogram of the foreground pixels."""
    hist = np.zeros(256, dtype=np.int64)
    h, w = img.shape
    for r in range(h):
        for c in range(w):
            if (not use_mask) or mask[r, c]:
                hist[img[r, c]] += 1
    return hist


@njit(cache=True, nogil=True)
def lbp_var_pass(img, mask, use_mask, table, do_lbp, do_var):
    """One pass over the interior pixels: riu2 LBP histogram and VAR numerators.

    A pixel is interior when it is not on the image border and (with a mask) its
    whole 3 x 3 neighbourhood is foreground.  Returns ``(lbp_counts[10], var_num[n],
    n)`` where ``var_num = 8 * sum(g^2) - (sum g)^2`` (an exact integer; VAR =
    var_num / 64) for the ``n`` interior pixels in raster order.  Each row is
    done in two loops: a branch-free one (codes, numerators, interior flags;
    vectorised) and a short one that histograms the interior pixels.
    """
    h, w = img.shape
    counts = np.zeros(10, dtype=np.int64)
    cap = (h - 2) * (w - 2) if (do_var and h > 2 and w > 2) else 0
    var_num = np.empty(cap, dtype=np.int64)
    code = np.empty(w, dtype=np.uint8)
    vn = np.empty(w, dtype=np.int32)
    inter = np.ones(w, dtype=np.uint8)
    m8 = mask.view(np.uint8)
    n = 0
    for r in range(1, h - 1):
        p = img[r - 1]
        q = img[r]
        s = img[r + 1]
        for c in range(1, w - 1):
            gc = q[c]
            g0 = p[c - 1]
            g1 = p[c]
            g2 = p[c + 1]
            g3 = q[c + 1]
            g4 = s[c + 1]
            g5 = s[c]
            g6 = s[c - 1]
            g7 = q[c - 1]
            code[c] = ((g0 >= gc) | ((g1 >= gc) << 1) | ((g2 >= gc) << 2) | ((g3 >= gc) << 3)
                       | ((g4 >= gc) << 4) | ((g5 >= gc) << 5) | ((g6 >= gc) << 6) | ((g7 >= gc) << 7))
            a0 = np.int32(g0)
            a1 = np.int32(g1)
            a2 = np.int32(g2)
            a3 = np.int32(g3)
            a4 = np.int32(g4)
            a5 = np.int32(g5)
            a6 = np.int32(g6)
            a7 = np.int32(g7)
            s1 = a0 + a1 + a2 + a3 + a4 + a5 + a6 + a7
            s2 = a0 * a0 + a1 * a1 + a2 * a2 + a3 * a3 + a4 * a4 + a5 * a5 + a6 * a6 + a7 * a7
            vn[c] = 8 * s2 - s1 * s1            # <= 1 040 400: fits int32
        if use_mask:
            mp = m8[r - 1]
            mq = m8[r]
            ms = m8[r + 1]
            for c in range(1, w - 1):
                inter[c] = (mp[c - 1] & mp[c] & mp[c + 1] & mq[c - 1] & mq[c] & mq[c + 1]
                            & ms[c - 1] & ms[c] & ms[c + 1])
        for c in range(1, w - 1):
            if inter[c]:
                if do_lbp:
                    counts[table[code[c]]] += 1
                if do_var:
                    var_num[n] = vn[c]
                n += 1
    return counts, var_num[:n] if do_var else var_num[:0], n


@njit(cache=True, nogil=True)
def select_ranks(values, ranks):
    """``np.sort(values)[ranks]`` for non-negative int64 ``values`` and sorted ``ranks``, in O(n).

    A 4096-bucket histogram of the high bits locates each rank's bucket; only
    the values of those buckets are gathered and sorted.
    """
    n = values.shape[0]
    k = ranks.shape[0]
    out = np.empty(k, dtype=np.int64)
    vmax = 0
    for i in range(n):
        if values[i] > vmax:
            vmax = values[i]
    shift = 0
    while (vmax >> shift) >= 4096:
        shift += 1
    hist = np.zeros(4097, dtype=np.int64)
    for i in range(n):
        hist[values[i] >> shift] += 1
    # bucket of each rank and the rank inside its bucket
    bucket = np.empty(k, dtype=np.int64)
    inner = np.empty(k, dtype=np.int64)
    j = 0
    cum = 0
    for b in range(4097):
        nxt = cum + hist[b]
        while j < k and ranks[j] < nxt:
            bucket[j] = b
            inner[j] = ranks[j] - cum
            j += 1
        cum = nxt
        if j == k:
            break
    # gather the needed buckets (distinct, ascending) into one buffer
    slot = np.full(4097, -1, dtype=np.int64)
    start = np.zeros(k + 1, dtype=np.int64)
    m = 0
    for j in range(k):
        b = bucket[j]
        if slot[b] < 0:
            slot[b] = m
            start[m + 1] = start[m] + hist[b]
            m += 1
    buf = np.empty(start[m], dtype=np.int64)
    fill = start[:m].copy()
    for i in range(n):
        sb = slot[values[i] >> shift]
        if sb >= 0:
            buf[fill[sb]] = values[i]
            fill[sb] += 1
    for s in range(m):
        buf[start[s]:start[s + 1]] = np.sort(buf[start[s]:start[s + 1]])
    for j in range(k):
        out[j] = buf[start[slot[bucket[j]]] + inner[j]]
    return out


@njit(cache=True, nogil=True)
def glcm_counts(img, mask, use_mask, do_r1, do_r2):
    """Ordered foreground pairs at chessboard distance 1 and 2, counted over half rings.

    The image is quantised (grey >> 4) into a copy padded by 2 pixels in which
    background and outside pixels get the extra level 16, so the inner loop
    needs no bounds or mask tests; row/column 16 of the 17 x 17 counts are then
    dropped.  Only one offset of each opposite pair is visited (4 for r = 1, 8
    for r = 2); the caller adds the transpose.  Returns two (16, 16) int64
    arrays (zeros for a radius not asked for).
    """
    h, w = img.shape
    q = np.full((h + 4, w + 4), 16, dtype=np.int64)
    for r in range(h):
        for c in range(w):
            if (not use_mask) or mask[r, c]:
                q[r + 2, c + 2] = img[r, c] >> 4
    acc1 = np.zeros((4, 17 * 17), dtype=np.int64)
    acc2 = np.zeros((8, 17 * 17), dtype=np.int64)
    for r in range(2, h + 2):
        for c in range(2, w + 2):
            a = q[r, c]
            if a == 16:
                continue
            base = a * 17
            if do_r1:
                acc1[0, base + q[r, c + 1]] += 1
                acc1[1, base + q[r + 1, c - 1]] += 1
                acc1[2, base + q[r + 1, c]] += 1
                acc1[3, base + q[r + 1, c + 1]] += 1
            if do_r2:
                acc2[0, base + q[r, c + 2]] += 1
                acc2[1, base + q[r + 1, c - 2]] += 1
                acc2[2, base + q[r + 1, c + 2]] += 1
                acc2[3, base + q[r + 2, c - 2]] += 1
                acc2[4, base + q[r + 2, c - 1]] += 1
                acc2[5, base + q[r + 2, c]] += 1
                acc2[6, base + q[r + 2, c + 1]] += 1
                acc2[7, base + q[r + 2, c + 2]] += 1
    c1 = np.zeros((16, 16), dtype=np.int64)
    c2 = np.zeros((16, 16), dtype=np.int64)
    for i in range(16):
        for j in range(16):
            s1 = 0
            for k in range(4):
                s1 += acc1[k, i * 17 + j]
            c1[i, j] = s1
            s2 = 0
            for k in range(8):
                s2 += acc2[k, i * 17 + j]
            c2[i, j] = s2
    return c1, c2


@njit(cache=True, nogil=True)
def fill_centered(img, mask, use_mask, mean, out):
    """Write ``img - mean`` on the foreground and 0 elsewhere into ``out`` (top-left corner)."""
    h, w = img.shape
    for r in range(out.shape[0]):
        for c in range(out.shape[1]):
            out[r, c] = 0.0
    for r in range(h):
        for c in range(w):
            if (not use_mask) or mask[r, c]:
                out[r, c] = img[r, c] - mean


@njit(cache=True, nogil=True, fastmath={"reassoc", "nsz", "contract"})
def _haar_level(x, y, s, r0, r1, c0, c1):
    """One undecimated Haar level at dilation s on rows [r0, r1), columns [c0, c1).

    y[r, c] = low-pass of the 2 x 2 block x[r, c], x[r, c+s], x[r+s, c], x[r+s, c+s];
    returns the sum over these block positions of HL^2 + LH^2 + HH^2.
    """
    e = 0.0
    for r in range(r0, r1):
        x0 = x[r]
        x1 = x[r + s]
        yr = y[r]
        for c in range(c0, c1):
            a = x0[c]
            b = x0[c + s]
            cc = x1[c]
            d = x1[c + s]
            u0 = a + b
            u1 = cc + d
            v0 = a - b
            v1 = cc - d
            du = u0 - u1
            e += 0.5 * (v0 * v0 + v1 * v1) + 0.25 * du * du
            yr[c] = 0.5 * (u0 + u1)
    return e


@njit(cache=True, nogil=True)
def haar_band_energies(x, pad, h, w, levels):
    """Band energies of the 2-D Haar DWT averaged over every placement of the dyadic grid.

    ``x`` holds the h x w signal at offset (pad, pad), with pad >= 2**levels - 1
    zero rows/columns around it (so nothing wraps).  Level j (dilation
    s = 2**(j-1)) computes the Haar low-pass of the 2 x 2 block
    ``x[r, c], x[r, c+s], x[r+s, c], x[r+s, c+s]`` at every block position that
    touches the signal and accumulates the squared HL, LH and HH coefficients;
    dividing by 4**j gives the mean over the 4**j grid placements of the
    decimated DWT's level-j detail energy.  Returns ``[E_LL_levels, E_H1, ...,
    E_H_levels]``; they add up to ``sum(x**2)`` (Parseval).
    """
    out = np.zeros(levels + 1, dtype=np.float64)
    buf = [x, np.zeros_like(x)]
    s = 1
    scale = 1.0
    lo = pad
    for lev in range(levels):
        scale *= 0.25
        lo -= s                              # block positions touching the support start s earlier
        src = buf[lev % 2]
        dst = buf[(lev + 1) % 2]
        out[lev + 1] = _haar_level(src, dst, s, lo, pad + h, lo, pad + w) * scale
        s *= 2
    final = buf[levels % 2]
    e = 0.0
    for r in range(lo, pad + h):
        for c in range(lo, pad + w):
            e += final[r, c] * final[r, c]
    out[0] = e * scale
    return out


@njit(cache=True, nogil=True, fastmath=True)
def gabor_moments(zf, row_len, mask8):
    """Mean and population standard deviation of |z| over the foreground.

    ``zf`` is the flat float32 view of OpenCV's (P, Q, 2) complex DFT output
    (``row_len = 2 Q`` floats per row); ``mask8`` (h x w, uint8 0/1) is the
    foreground of the top-left h x w block.  Two passes (mean, then squared
    deviations) avoid the cancellation of E|z|^2 - mean^2; each row is summed in
    float32 (vectorised; 1e-7 relative) and the rows in float64.
    """
    h, w = mask8.shape
    t1 = 0.0
    n = 0
    for r in range(h):
        s1 = np.float32(0.0)
        base = r * row_len
        for c in range(w):
            re = zf[base + 2 * c]
            im = zf[base + 2 * c + 1]
            s1 += np.float32(mask8[r, c]) * np.sqrt(re * re + im * im)
            n += mask8[r, c]
        t1 += s1
    mean = t1 / n
    m32 = np.float32(mean)
    t2 = 0.0
    for r in range(h):
        s2 = np.float32(0.0)
        base = r * row_len
        for c in range(w):
            re = zf[base + 2 * c]
            im = zf[base + 2 * c + 1]
            d = np.sqrt(re * re + im * im) - m32
            s2 += np.float32(mask8[r, c]) * d * d
        t2 += s2
    var = t2 / n
    return mean, np.sqrt(var) if var > 0.0 else 0.0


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
