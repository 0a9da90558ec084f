"""Compile the texture kernels of a feature subset in a child process (a cold numba cache's first run).

With an empty numba cache the first :func:`foodvision.texture.extract` call
compiles its kernels (tens of seconds on a loaded 2-core machine).  A caller
that has other kernels to compile first (the sorter's warm-up) starts this
child, compiles its own kernels meanwhile on the other core, and then waits:
the child's kernels are in the shared cache (``NUMBA_CACHE_DIR`` or the
package's ``__pycache__``) and load in milliseconds.  With a warm cache
nothing is started.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["precompile_in_background", "is_cached"]


def is_cached() -> bool:
    """True when numba's cache already holds the texture kernels (judged by ``mask_bbox``, which every
    request uses); True also when that cannot be told (then nothing is started)."""
    from foodvision.texture import _kernels

    try:
        return os.path.exists(_kernels.mask_bbox._cache._cache_file._index_path)
    except AttributeError:          # another numba: do not guess
        return True


def precompile_in_background(features: Sequence[str] | None) -> Any:
    """Start a child process that compiles the kernels of ``features`` into numba's cache.

    Parameters
    ----------
    features : sequence of str or None
        As in :func:`foodvision.texture.extract` (checked here).

    Returns
    -------
    subprocess.Popen or None
        The child (``wait()`` for it before the first ``extract`` call), or None
        when the cache is warm.
    """
    from foodvision.texture.request import resolve_features

    names = list(resolve_features(features).names)
    if is_cached():
        return None
    code = "import json, sys; from foodvision.texture._precompile import _compile; _compile(json.loads(sys.argv[1]))"
    return subprocess.Popen([sys.executable, "-c", code, json.dumps(names)], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _compile(names: list[str]) -> None:  # pragma: no cover - runs in the child
    from foodvision.texture import extract

    rng = np.random.default_rng(0)
    img = rng.integers(60, 200, (48, 48)).astype(np.uint8)
    yy, xx = np.mgrid[:48, :48]
    mask = (yy - 24) ** 2 + (xx - 24) ** 2 < 20 ** 2
    extract(img, mask, features=names)                  # a cropped fragment (the mask path)
    extract(np.ascontiguousarray(img[4:-4, 4:-4]), features=names)  # a whole image (no mask)
