"""Servicing a LabSession's links from a thread while the operator decides whether to
arm (``LabSession.keep_alive()``): the drive's heartbeat consumer must keep hearing us."""

from __future__ import annotations

import threading
from typing import Protocol


class Links(Protocol):
    """What KeepAlive needs of its session (host.lab.LabSession)."""

    def service_links(self) -> None: ...

    def safe(self) -> None: ...


class KeepAlive:
    """Services a session's links from a thread every 2 ms (a context manager); a
    failure of that service stops it, makes the session safe and is raised as
    RuntimeError on exit."""

    def __init__(self, session: Links) -> None:
        self.session = session
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lab-keep-alive", daemon=True)
        self.error: Exception | None = None

    def _run(self) -> None:
        while not self._stop.wait(0.002):
            try:
                self.session.service_links()
            except Exception as e:  # reported by __exit__; the links are made safe there
                self.error = e
                return

    def __enter__(self) -> KeepAlive:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        if self.error is not None:
            self.session.safe()
            raise RuntimeError("link service failed while waiting to arm: %s" % self.error)
