"""The sorter's default model: trained on a synthetic set imaged by the simulated line, cached.

Without ``--model``, ``foodvision walnut sort`` needs a model (1200 fragments imaged at the
line's own 200 fragments/s; SVM-RFE among :data:`DEFAULT_CANDIDATE_FAMILIES`).  A model trained
on still images of the walnut generator would see slightly different images
from those of the line (the line adds motion blur, belt grain and a flat-field
correction), so the default training set is made the way a plant would make
one: fragments of known class are run, well apart, through the *same* line
(:class:`foodvision.sim.walnut_line.SimulatedLine` with no touching fragments
and no faults) and segmented by the *same* stream segmenter as the sorter; the
class of each segment is the simulator's truth of the fragment under it.  The
features are the 56 of section 5.3 and the model is
:func:`foodvision.walnut.model.train_model` (SVM-RFE to 6 features, C and gamma
by cross-validation, out-of-fold scores for the operating point).

The model is cached in ``$FOODVISION_CACHE`` (default ``~/.cache/foodvision``)
under a key made of the generator and line versions, the training parameters,
the seed and a fingerprint of the source code that shapes the training set and
the features, written atomically; a cached file that fails to load is
retrained, never trusted.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from foodvision._progress import Progress, report
from foodvision.texture import FEATURE_FAMILIES, extract_batch
from foodvision.walnut.model import WalnutModel, train_model

__all__ = ["cache_dir", "training_set", "train_default_model", "default_model", "DEFAULT_TRAIN_FRAGMENTS",
           "DEFAULT_CANDIDATE_FAMILIES", "ALL_FAMILIES", "DEFAULT_TRAIN_RATE_HZ"]

_log = logging.getLogger(__name__)

#: Fragments in the default training set (about half shell, half meat).  1200: with 320 the
#: out-of-fold ROC had ~160 shells, too few to place a 99.9 % recall operating point, and
#: the selection was unstable; 1200 costs ~12 s of CPU once (imaging ~50 %, the 56 features
#: ~6 %, SVM-RFE with nested out-of-fold scores ~44 %; 20-40 s wall on the loaded 2-core
#: development machine) and is cached.
DEFAULT_TRAIN_FRAGMENTS = 1200

#: Feature families SVM-RFE may choose from for the default model (see :func:`train_default_model`).
#: Gabor is left out *after measuring it* (docs/sorter.md, "Default model"): offered all five,
#: SVM-RFE picks two Gabor features, which cost ~0.2 ms per fragment of the 0.34 ms the whole
#: classification takes and bring the sorter below 25x the plain composition, while on the
#: line (validation seeds 11, 12 and test seeds 0-3) its sorting is not better than that of
#: the model chosen among the other four families.  ``ALL_FAMILIES`` offers all five.
DEFAULT_CANDIDATE_FAMILIES: tuple[str, ...] = ("lbp_var", "wavelet", "cs_glcm", "histogram")

#: All five families of section 5.3 (pass as ``candidate_families`` to let SVM-RFE pick Gabor too).
ALL_FAMILIES: tuple[str, ...] = ("lbp_var", "gabor", "wavelet", "cs_glcm", "histogram")


def cache_dir() -> Path:
    """Folder of cached default models (``$FOODVISION_CACHE`` or ``~/.cache/foodvision``)."""
    return Path(os.environ.get("FOODVISION_CACHE", Path.home() / ".cache" / "foodvision"))


#: Feeder rate of the training run, fragments/s: the sorter's default line rate, so that the
#: flat field is estimated from as much bare belt as in production (a sparse 40/s run gave a
#: model whose meat loss on the 200/s line was several times its out-of-fold estimate).
DEFAULT_TRAIN_RATE_HZ = 200.0


def training_set(n_fragments: int = DEFAULT_TRAIN_FRAGMENTS, seed: int = 0, line_config: Any = None,
                 progress: Progress | None = None,
                 arrival_rate_hz: float = DEFAULT_TRAIN_RATE_HZ,
                 ) -> tuple[list[np.ndarray], list[np.ndarray], list[str]]:
    """Image ``n_fragments`` isolated fragments on the simulated line and segment them.

    Parameters
    ----------
    n_fragments : int
        Fragments to collect (classes balanced by ``shell_fraction = 0.5``).
    seed : int
    line_config : LineConfig, optional
        Optics of the line (the defaults of :class:`LineConfig`); the feeder
        is overridden: ``arrival_rate_hz``, no touching, no chips, no faults,
        half shells.  Only segments holding exactly one fragment are kept.
    arrival_rate_hz : float
        Feeder rate, fragments/s.
    progress : callable, optional
        ``progress(done, total)`` (:mod:`foodvision._progress`) after each
        block that brought new isolated segments: segments collected so far
        and the number wanted (``ceil(1.15 n_fragments) + 10``: the margin
        for segments that turn out to hold other than one fragment).

    Returns
    -------
    images, masks : lists of uint8 / bool arrays
        Flat-fielded crops and their masks, as the sorter sees them.
    labels : list of str
        ``"shell"`` or ``"meat"`` (from the simulator's truth).
    """
    from foodvision.sim.walnut_line import LineConfig, SimulatedLine
    from foodvision.sorter.stream import StreamSegmenter

    if int(n_fragments) < 20:
        raise ValueError(f"n_fragments must be >= 20 to train a model, got {n_fragments!r}")
    base = line_config or LineConfig()
    cfg = replace(base, arrival_rate_hz=float(arrival_rate_hz), touching_fraction=0.0, chip_fraction=0.0,
                  bad_block_rate=0.0, shell_fraction=0.5, sprite_bank=0)
    line = SimulatedLine(cfg, seed=seed)
    seg = StreamSegmenter(cfg.width_px, reference_level=cfg.camera.background_dn, threshold=0.9, min_area=12)
    segments: list = []
    truth: list = []
    wanted = int(math.ceil(1.15 * n_fragments)) + 10
    from scipy import ndimage as ndi

    # image until enough isolated segments are found
    while True:
        block = line.next_block()
        if block is not None:
            found, _ = seg.push(block)
            new = [s for s in found if not s.flags]
            segments.extend(new)
            if new:
                report(progress, min(len(segments), wanted), wanted)
        if len(segments) >= wanted:
            break
    truth = line.take_truth()
    tc = np.array([t.centroid for t in truth]) if truth else np.zeros((0, 2))
    images, masks, labels = [], [], []
    for s in segments:
        inside = np.flatnonzero((tc[:, 0] >= s.tick0) & (tc[:, 0] <= s.tick1) &
                                (tc[:, 1] >= s.col0) & (tc[:, 1] <= s.col1))
        if inside.size == 1:            # exactly one fragment under the segment
            images.append(s.image)
            masks.append(ndi.binary_fill_holes(s.mask))
            labels.append(truth[int(inside[0])].label)
    return images[:n_fragments], masks[:n_fragments], labels[:n_fragments]


def _code_fingerprint() -> str:
    """SHA-256 of the source of everything that shapes the training set and its features: the
    walnut generator, the line, the stream segmenter, the texture features and the trainer.
    A cached model trained by other code is never reused (versions alone can lag behind edits)."""
    import foodvision.selection
    import foodvision.texture
    import foodvision.walnut._kernels
    import foodvision.walnut.cv
    import foodvision.walnut.labels
    import foodvision.walnut.model
    from foodvision.sim import walnut, walnut_line
    from foodvision.sorter import stream

    h = hashlib.sha256()
    files = [Path(walnut.__file__), Path(walnut_line.__file__), Path(stream.__file__), Path(__file__)]
    files += [Path(m.__file__) for m in (foodvision.walnut.model, foodvision.walnut.cv, foodvision.walnut.labels,
                                         foodvision.walnut._kernels)]
    for pkg in (foodvision.texture, foodvision.selection):
        files += sorted(Path(pkg.__file__).parent.glob("*.py"))
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def _key(n_fragments: int, seed: int, n_features: int) -> str:
    from foodvision.sim.walnut import GENERATOR_VERSION
    from foodvision.sim.walnut_line import LINE_VERSION, LineConfig

    desc = {"generator": GENERATOR_VERSION, "line": LINE_VERSION, "n_fragments": int(n_fragments),
            "seed": int(seed), "n_features": int(n_features), "optics": LineConfig().to_dict(), "recipe": 2,
            "families": list(DEFAULT_CANDIDATE_FAMILIES), "code": _code_fingerprint()}
    return hashlib.sha256(json.dumps(desc, sort_keys=True).encode()).hexdigest()[:16]


def train_default_model(n_fragments: int = DEFAULT_TRAIN_FRAGMENTS, seed: int = 0, n_features: int = 6,
                        progress: Progress | None = None,
                        candidate_families: tuple[str, ...] = DEFAULT_CANDIDATE_FAMILIES) -> Any:
    """Train the default model (see the module docstring); not cached.

    SVM-RFE chooses among the features of ``candidate_families`` (default:
    :data:`DEFAULT_CANDIDATE_FAMILIES`, the four families other than Gabor,
    left out after measurement; :data:`ALL_FAMILIES` offers Gabor too).
    Only the 6 selected features are computed on the line
    (``benchmarks/bench_sorter.py`` prints their cost per fragment).  The
    model's ``metadata["training_cost"]`` records the wall and CPU seconds of
    imaging, features and fitting.

    Returns
    -------
    foodvision.walnut.model.WalnutModel
        Its ``metadata`` records the recipe and ``reference_level``.
    """
    unknown = [f for f in candidate_families if f not in FEATURE_FAMILIES]
    if unknown:
        raise ValueError(f"candidate_families: unknown families {unknown}; expected some of {list(FEATURE_FAMILIES)}")
    names = [n for fam in candidate_families for n in FEATURE_FAMILIES[fam]]
    cost: dict[str, float] = {}
    w, c = time.perf_counter(), time.process_time()
    images, masks, labels = training_set(n_fragments, seed, progress=progress)
    cost["imaging_wall_s"], cost["imaging_cpu_s"] = time.perf_counter() - w, time.process_time() - c
    w, c = time.perf_counter(), time.process_time()
    F = extract_batch(images, masks, features=names, errors="nan")
    cost["features_wall_s"], cost["features_cpu_s"] = time.perf_counter() - w, time.process_time() - c
    ok = np.isfinite(F).all(axis=1)
    F, labels = F[ok], [lab for lab, k in zip(labels, ok) if k]
    from foodvision.sim.walnut_line import LineConfig

    meta = {"trained_by": "foodvision.sorter.training", "n_fragments": int(n_fragments), "seed": int(seed),
            "source": "simulated line (foodvision.sim.walnut_line), isolated fragments",
            "candidate_families": list(candidate_families),
            "reference_level": float(LineConfig().camera.background_dn), "training_cost": cost}
    w, c = time.perf_counter(), time.process_time()
    model = train_model(F, labels, n_features=n_features, seed=seed, feature_names=names, metadata=meta)
    cost["fit_wall_s"], cost["fit_cpu_s"] = time.perf_counter() - w, time.process_time() - c
    model.metadata["training_cost"] = {k: round(v, 2) for k, v in cost.items()}
    return model


def default_model(seed: int = 0, n_fragments: int = DEFAULT_TRAIN_FRAGMENTS, n_features: int = 6, *,
                  cache: Path | None = None, progress: Progress | None = None,
                  log: Callable[[str], None] | None = None) -> tuple[Any, Path]:
    """The cached default model, trained on first use.

    Parameters
    ----------
    seed, n_fragments, n_features
        Training recipe (part of the cache key).
    cache : Path, optional
        Cache folder (default :func:`cache_dir`).
    progress : callable, optional
        ``progress(done, total)`` while the training set is imaged (only when
        the model is trained), as in :func:`training_set`.
    log : callable, optional
        Called with a message before training (and when a cached file is unreadable).

    Returns
    -------
    model : WalnutModel
    path : Path
        The cached model file.
    """
    folder = Path(cache) if cache is not None else cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"sorter-default-{_key(n_fragments, seed, n_features)}.skops"
    if path.exists():
        try:
            # signed by the local key, or retrained: a cached file is not trusted for what it says it is
            return WalnutModel.load(path, require_signature=True), path
        except Exception as exc:  # noqa: BLE001 - a broken or unsigned cache is retrained, never trusted
            _log.warning("cached model %s is unreadable (%s: %s): retraining", path, type(exc).__name__, exc)
            if log:
                log(f"cached model {path} is unreadable ({exc}); retraining")
    _log.info("training the default model (%d fragments, seed %d) into %s", n_fragments, seed, path)
    if log:
        log(f"training the default model ({n_fragments} fragments on the simulated line, seed {seed}); "
            f"cached at {path}")
    model = train_default_model(n_fragments, seed, n_features, progress=progress)
    model.save(path, overwrite=True)     # atomic: a crash never leaves a torn cache file; signed by the local key
    return WalnutModel.load(path, require_signature=True), path
