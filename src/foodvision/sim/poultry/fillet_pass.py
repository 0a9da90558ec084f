"""The pass of a fillet layout through the rig twin: block by block (live) or into a recording.

:func:`iter_fillet_pass` yields the blocks a live source serves (X-ray lines,
stripe profiles, optionally the raw column windows);
:func:`simulate_fillets` writes the ``"profiles"`` segment of a recording
(``docs/recording.md``, "Fillet pass") and the truth ``fillets_truth.json``.
Data flows one way: the pipeline in :mod:`foodvision.xray` reads the recording,
never the truth.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
import tifffile

from foodvision._progress import Progress, report
from foodvision.io.recording import ROW_MISSING, ROW_SCALE, encode_rows
from foodvision.sim.poultry.phantom import CATEGORIES, FILLET_FORMAT_VERSION, FilletLayout, make_layout
from foodvision.sim.poultry.stripe import StripeOptics, render_stripe_windows, stripe_cameras
from foodvision.sim.poultry.xray_lines import render_xray_lines

__all__ = ["iter_fillet_pass", "simulate_fillets"]


def _fixed_pattern(xray_spec, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel gain (ADU per photon) and dark level (ADU) of the detector, drawn around the spec's nominal values."""
    n = xray_spec.n_pixels
    gain = float(xray_spec.gain_adu) * (1.0 + float(xray_spec.gain_spread) * rng.standard_normal(n))
    dark = float(xray_spec.dark_adu) + float(xray_spec.dark_spread) * rng.standard_normal(n)
    return gain, dark


def _references(xray_spec, gain, dark, rng) -> tuple[np.ndarray, np.ndarray]:
    """Dark and bright (no object) reference lines, uint16, each the mean of ``n_reference_lines`` noisy lines."""
    n = xray_spec.n_pixels
    m = max(1, int(xray_spec.n_reference_lines))
    rn = float(xray_spec.read_noise_adu)
    dark_lines = dark[None] + rng.normal(0, rn, (m, n))
    ph = xray_spec.physics().flat_lines(m, n, rng)
    bright = dark[None] + gain[None] * ph + rng.normal(0, rn, (m, n))
    return (np.clip(np.rint(dark_lines.mean(0)), 0, 65535).astype(np.uint16),
            np.clip(np.rint(bright.mean(0)), 0, 65535).astype(np.uint16))


def iter_fillet_pass(layout: FilletLayout, rig, seed: int = 0, block: int = 512, optics: StripeOptics | None = None,
                     spectrum=None, windows: bool = False,
                     profiles_cache: dict | None = None) -> Iterator[dict[str, Any]]:
    """Render the pass block by block (live simulator).

    Parameters
    ----------
    layout : FilletLayout
    rig : foodvision.sim.rig.RigDescription
        True geometry and image formation.
    seed : int
        Seeds the detector's fixed pattern and every noise draw.
    block : int
        Ticks per block (>= 1).
    optics : StripeOptics, optional
    spectrum : None
        Ignored: the spectrum is the rig's (``rig.xray.kvp`` and the other physics parameters).
    windows : bool
        Also yield the raw column windows.
    profiles_cache : dict, optional
        Stripe profiles by block start tick: filled on the first pass, reused by later passes of the same
        layout (studies that vary only the X-ray line, e.g. the dose; the stripe noise is then shared).

    Yields
    ------
    dict
        ``k0``, ``k1``, ``xray`` (uint16 (nt, n_pixels)), ``profiles``
        {camera: (row float32 (nt, width), amp uint8 (nt, width))} and, with
        ``windows``, ``windows`` {camera: (window uint8 (nt, width, W), row0
        int32 (nt, width))}.  The first item (``k0 == k1 == 0``) carries the
        references ``dark`` and ``bright`` (uint16 (n_pixels,)).
    """
    if int(block) < 1:
        raise ValueError(f"block must be >= 1 tick, got {block}")
    rng = np.random.default_rng(seed)
    optics = optics or StripeOptics()
    gain, dark = _fixed_pattern(rig.xray, rng)
    d_ref, b_ref = _references(rig.xray, gain, dark, rng)
    yield {"k0": 0, "k1": 0, "dark": d_ref, "bright": b_ref}
    cams = stripe_cameras(rig, optics)
    for k0 in range(0, layout.n_ticks, block):
        k1 = min(layout.n_ticks, k0 + block)
        xr = render_xray_lines(layout, rig.xray, k0, k1, rng, spectrum, gain, dark)
        st_seed = int(rng.integers(2 ** 31))
        if profiles_cache is not None and k0 in profiles_cache and not windows:
            profiles = profiles_cache[k0]
        else:
            st = render_stripe_windows(layout, rig, k0, k1, seed=st_seed, optics=optics, cams=cams,
                                       want_windows=windows)
            profiles = {n: (d["profile_row"], d["profile_amp"]) for n, d in st.items()}
            if profiles_cache is not None:
                profiles_cache[k0] = profiles
        item = {"k0": k0, "k1": k1, "xray": xr["adu"], "profiles": profiles}
        if windows:
            item["windows"] = {n: (d["window"], d["row0"]) for n, d in st.items()}
        yield item


def simulate_fillets(writer, twin, n_fillets: int, rng: np.random.Generator | None = None,
                     progress: Progress | None = None, *, segment: str = "fillets",
                     layout_kwargs: dict | None = None, optics: StripeOptics | None = None,
                     spectrum=None, drop_lines: list | None = None,
                     drop_frames: dict | None = None) -> dict[str, Any]:
    """Simulate ``n_fillets`` fillets crossing the rig into a ``"profiles"`` segment of a recording.

    Called by ``foodvision rig simulate --fillets K`` after the calibration pass
    (:func:`foodvision.sim.twin.simulate_recording`).

    Parameters
    ----------
    writer : foodvision.io.recording.RecordingWriter
        The open recording; a segment ``segment`` of kind ``"profiles"`` is
        added (layout in ``docs/recording.md``, "Fillet pass") and the truth
        goes to ``fillets_truth.json`` in the recording (never read by the pipeline).
    twin : foodvision.sim.twin.RigTwin
        The twin: true geometry, detector fixed pattern, noise.
    n_fillets : int
        Number of fillets (>= 1).
    rng : numpy.random.Generator, optional
        Randomness of the layout and the noise (default ``twin.rng``).
    progress : callable(done, total), optional
        Called after every block with units of the whole simulation (the
        calibration ticks already written plus one unit per fillet passed).
    segment : str
        Segment name.
    layout_kwargs : dict, optional
        Passed to :func:`make_layout`.
    drop_lines : list of int, optional
        Segment ticks whose X-ray line is recorded as dropped (zeros), to
        exercise the pipeline's error path.
    drop_frames : dict camera -> list of int, optional
        Segment ticks whose stripe profile of that camera is recorded as missing.

    Returns
    -------
    dict
        ``segment``, ``n_fillets``, ``n_ticks``, ``n_contaminants`` per category, ``seconds``.
    """
    t0 = time.perf_counter()
    if int(n_fillets) < 1:
        raise ValueError(f"n_fillets must be >= 1, got {n_fillets}")
    rng = rng if rng is not None else twin.rng
    rig = twin.rig
    kw = {"belt_x_range": tuple(rig.belt_x_range), "pitch_mm": rig.pitch_mm}
    kw.update(layout_kwargs or {})
    layout = make_layout(rng, n_fillets, **kw)
    nt = layout.n_ticks
    n = rig.xray.n_pixels
    entry = {"name": segment, "kind": "profiles", "first_tick": 0, "n_ticks": nt,
             "format_version": FILLET_FORMAT_VERSION, "n_pixels": n,
             "xray": f"{segment}/xray.tif", "xray_dark": f"{segment}/xray_dark.tif",
             "xray_bright": f"{segment}/xray_bright.tif",
             "profiles": {c: {"row": f"{segment}/profile_{c}_row.npy", "amp": f"{segment}/profile_{c}_amp.npy",
                              "width": sp.width, "height": sp.height} for c, sp in rig.ccds.items()},
             "row_scale": ROW_SCALE, "row_missing": ROW_MISSING,
             "meta": {"scene": "fillets", "n_fillets": int(n_fillets)}}
    # add_segment_entry closes an open frames segment first; encoder ticks continue after it
    folder = writer.add_segment_entry(entry)
    me = writer.manifest["segments"][-1]
    first = max([int(sg["first_tick"]) + int(sg["n_ticks"]) for sg in writer.manifest["segments"][:-1]], default=0)
    me["first_tick"] = first
    me["dropped_lines"] = sorted(int(t) + first for t in (drop_lines or []))
    me["dropped_frames"] = {c: sorted(int(t) + first for t in v) for c, v in (drop_frames or {}).items()}
    done_units = first
    total_units = first + int(n_fillets)
    det = twin.detector
    dark_ref, bright_ref = twin.xray_references()
    tifffile.imwrite(folder / "xray_dark.tif", dark_ref[None], photometric="minisblack")
    tifffile.imwrite(folder / "xray_bright.tif", bright_ref[None], photometric="minisblack")
    xr_mm = tifffile.memmap(folder / "xray.tif", shape=(nt, n), dtype=np.uint16, photometric="minisblack")
    prof = {c: (np.lib.format.open_memmap(folder / f"profile_{c}_row.npy", mode="w+", dtype=np.uint16,
                                          shape=(nt, sp.width)),
                np.lib.format.open_memmap(folder / f"profile_{c}_amp.npy", mode="w+", dtype=np.uint8,
                                          shape=(nt, sp.width)))
            for c, sp in rig.ccds.items()}
    drop_l = set(int(t) for t in (drop_lines or []))
    drop_f = {c: set(int(t) for t in v) for c, v in (drop_frames or {}).items()}
    optics = optics or StripeOptics()
    cams = stripe_cameras(rig, optics)
    ends = sorted(layout.tick_range(f, margin=0)[1] for f in layout.fillets)
    block = 512
    # the X-ray line and the four cameras of a block are rendered concurrently (numba kernels
    # release the GIL), each with its own generator, so the result does not depend on scheduling
    xr_rng = np.random.default_rng(rng.integers(2 ** 63))
    pool = ThreadPoolExecutor(max_workers=2)
    try:
        for k0 in range(0, nt, block):
            k1 = min(nt, k0 + block)
            st_seed = int(rng.integers(2 ** 31))
            fut = pool.submit(render_stripe_windows, layout, rig, k0, k1, st_seed, optics, cams, False)
            xr = render_xray_lines(layout, rig.xray, k0, k1, xr_rng, spectrum, gain_adu_px=det.gain,
                                   dark_px=det.dark)
            adu = xr["adu"]
            for t in drop_l:
                if k0 <= t < k1:
                    adu[t - k0] = 0
            xr_mm[k0:k1] = adu
            st = fut.result()
            for c, d in st.items():
                code = encode_rows(d["profile_row"])
                amp = d["profile_amp"]
                for t in drop_f.get(c, ()):
                    if k0 <= t < k1:
                        code[t - k0] = ROW_MISSING
                        amp[t - k0] = 0
                prof[c][0][k0:k1] = code
                prof[c][1][k0:k1] = amp
            report(progress, done_units + sum(1 for e in ends if e <= k1), total_units)
    finally:
        pool.shutdown()
    xr_mm.flush()
    del xr_mm
    for a_, b_ in prof.values():
        a_.flush()
        b_.flush()
    prof.clear()
    truth = layout.truth(rig.xray)
    truth["segment"] = segment
    truth["first_tick"] = first
    writer.write_json("fillets_truth.json", truth)
    counts = {c: 0 for c in CATEGORIES}
    for f in layout.fillets:
        for c in f.contaminants:
            counts[c.category] += 1
    return {"segment": segment, "n_fillets": int(n_fillets), "n_ticks": nt, "n_contaminants": counts,
            "seconds": round(time.perf_counter() - t0, 2)}
