"""The one progress protocol of foodvision's long calls.

Every public function that runs for more than a moment accepts ``progress``, a callable
``progress(done, total)`` called with the cumulative number of work items done and the
total number of items (``total`` is ``None`` only where the amount of work cannot be known
in advance, such as an open-ended stream).  The CLI turns it into a progress bar; library
callers may pass any callable or ``None``.
"""

from __future__ import annotations

from collections.abc import Callable

#: ``progress(done, total)``: cumulative items done, total items (``None`` if unknown).
Progress = Callable[[int, "int | None"], None]


def report(progress: Progress | None, done: int, total: int | None) -> None:
    """Call ``progress(done, total)`` if a callback was given."""
    if progress is not None:
        progress(int(done), None if total is None else int(total))
