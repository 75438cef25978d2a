"""Servicing a LabSession's links from a thread while the operator decides whether to
arm (``LabSession.keep_alive()``): the drive's heartbeat consumer must keep hearing us."""

import threading


class KeepAlive:
    """Services a LabSession's links from a thread every 2 ms (see keep_alive)."""

    def __init__(self, session):
        self.session = session
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lab-keep-alive", daemon=True)
        self.error = None

    def _run(self):
        while not self._stop.wait(0.002):
            try:
                self.session.service_links()
            except Exception as e:  # reported by __exit__; the links are made safe there
                self.error = e
                return

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(timeout=1.0)
        if self.error is not None:
            self.session.safe()
            raise RuntimeError("link service failed while waiting to arm: %s" % self.error)
        return False
