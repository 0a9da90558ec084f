"""An asyncio server run in a daemon thread: the PLC simulator's and the SCADA state's.

A subclass calls :meth:`_init_thread` in ``__init__`` and implements ``async _serve()``,
which creates ``self._stop`` (an :class:`asyncio.Event`), sets ``self._ready`` once it
serves, and returns when ``self._stop`` is set.  An exception in ``_serve`` is kept in
``self._error`` (and ``self._ready`` set) for ``start`` to report.
"""

from __future__ import annotations

import asyncio
import threading


class ServerThread:
    """Thread, loop and stop/ready events of one asyncio server."""

    def _init_thread(self) -> None:
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None

    def _launch(self, name: str, timeout: float) -> bool:
        """Start the server thread; True when it serves (or failed: see ``_error``) within ``timeout`` s."""
        self._ready.clear()
        self._error = None
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()
        return self._ready.wait(timeout)

    def _shutdown(self, timeout: float) -> None:
        """Ask the server to stop and join its thread (no-op when not started)."""
        if self._thread is None:
            return
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(timeout)
        self._thread = None

    def _run(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._serve())
        except BaseException as exc:  # noqa: BLE001 - reported by start()
            self._error = exc
            self._ready.set()
        finally:
            loop.close()
            self._loop = None

    async def _serve(self) -> None:  # pragma: no cover - every subclass serves
        raise NotImplementedError

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
