"""Where numba keeps the compiled kernels (``@njit(cache=True)`` here and in analysis/).

``ensure_cache_dir``, called before the kernels are defined (sim_plant.physics, robbit's
main; cheap: it imports nothing of numba), points numba (NUMBA_CACHE_DIR) at a folder
named after a digest of every kernel module's source, for two reasons:

- **Stale kernels.** numba checks a cached kernel against its own file's time stamp
  only: a kernel in analysis/stability.py that calls sim_plant/physics/kernel.py keeps
  the old physics compiled in after kernel.py changes (a ``git pull``, the next
  morning), silently. A new digest is a new, empty folder.
- **No writable place** (issue 28, item 10). A system-wide install run by a user who
  can write neither the source tree nor HOME gave numba no place at all, and importing
  the first kernel raised ``RuntimeError: cannot cache function 'solve_contact': no
  locator available``.

The folder's parent, the first that can be written: ``build/numba-cache`` in the
checkout, ``~/.cache/robbit/numba``, or a private folder in the temporary directory.
A NUMBA_CACHE_DIR the user set and can write is left alone. Folders of other digests
not used for ``KEEP_DAYS`` are removed.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import tempfile
import time

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# the folders holding cached kernels (their __pycache__ is numba's in-tree place)
_KERNEL_DIRS = tuple(os.path.join(_ROOT, *d) for d in (("sim_plant", "physics"), ("analysis",), ("analysis", "reduced")))


KEEP_DAYS = 14.0  # another digest's folder not used for this long is removed
_PREFIX = "kernels-"


def _writable(path: str) -> bool:
    """What numba's locators test: the folder can be made and a file written in it."""
    try:
        os.makedirs(path, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
        return True
    except OSError:
        return False


def kernel_digest(dirs: tuple[str, ...] | None = None) -> str:
    """A digest of every .py file's name and bytes in ``dirs`` (default: the folders
    where the kernels and what they call live): 16 hex digits."""
    h = hashlib.sha256()
    for d in _KERNEL_DIRS if dirs is None else dirs:
        if not os.path.isdir(d):
            continue
        for name in sorted(os.listdir(d)):
            if name.endswith(".py"):
                h.update(name.encode() + b"\0")
                with open(os.path.join(d, name), "rb") as f:
                    h.update(f.read())
    return h.hexdigest()[:16]


def _parents() -> list[str]:
    """Where a digest's folder may go, in order of preference."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return [os.path.join(_ROOT, "build", "numba-cache"), os.path.join(base, "robbit", "numba")]


def _prune(parent: str, keep: str) -> None:
    """Remove the other digests' folders in ``parent`` not used for KEEP_DAYS (another
    checkout sharing the parent may still use a recent one)."""
    cutoff = time.time() - KEEP_DAYS * 86400.0
    try:
        for name in os.listdir(parent):
            path = os.path.join(parent, name)
            if name.startswith(_PREFIX) and name != keep and os.path.getmtime(path) < cutoff:
                shutil.rmtree(path, ignore_errors=True)
    except OSError:
        pass  # pruning is housekeeping: a folder we cannot list keeps its contents


def _private_dir() -> str | None:
    """A folder only this user can write, in the temporary directory: reused when it is
    ours and closed to others (a cache file is a pickle: another user's would run code
    here), else a fresh one."""
    uid = os.getuid() if hasattr(os, "getuid") else 0
    path = os.path.join(tempfile.gettempdir(), "robbit-numba-cache-%d" % uid)
    try:
        os.makedirs(path, mode=0o700, exist_ok=True)
        st = os.lstat(path)
        if os.path.isdir(path) and not os.path.islink(path) and st.st_uid == uid and not st.st_mode & 0o022:
            return path if _writable(path) else None
        return tempfile.mkdtemp(prefix="robbit-numba-cache-")
    except OSError:
        return None


def _choose(name: str) -> str | None:
    """The digest folder ``name`` under the first writable parent (made, mode 0700),
    or None when nothing can be written."""
    for parent in _parents():
        path = os.path.join(parent, name)
        if _writable(path):
            _prune(parent, name)
            return path
    private = _private_dir()
    if private is None:
        return None
    path = os.path.join(private, name)
    try:
        os.makedirs(path, mode=0o700, exist_ok=True)
    except OSError:
        return None
    return path if _writable(path) else None


def ensure_cache_dir() -> str | None:
    """Point numba at the cache folder of the kernels' current sources (see the module
    docstring): the folder chosen and set as NUMBA_CACHE_DIR (also in numba's loaded
    configuration), or None when the user's own NUMBA_CACHE_DIR is kept (or nothing is
    writable: then numba's error stands, naming the file)."""
    given = os.environ.get("NUMBA_CACHE_DIR")
    ours = given and os.path.basename(given.rstrip(os.sep)).startswith(_PREFIX)  # inherited from a parent
    if given and not ours and _writable(given):
        return None
    path = _choose(_PREFIX + kernel_digest())
    if path is None:
        return None
    os.environ["NUMBA_CACHE_DIR"] = path
    config = sys.modules.get("numba.core.config")
    if config is not None:  # numba already read its environment: the locators read this
        config.CACHE_DIR = path  # type: ignore[attr-defined]
    return path
