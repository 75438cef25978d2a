"""Where numba keeps the compiled kernels (``@njit(cache=True)`` here and in analysis/).

numba looks for a writable place per source file: $NUMBA_CACHE_DIR, the package's
``__pycache__``, then the user's cache folder (``~/.cache/numba``). A system-wide
install run by a user who can write neither the source tree nor HOME has none, and
importing the first cached kernel raised ``RuntimeError: cannot cache function
'solve_contact': no locator available`` (issue 28, item 10). ``ensure_cache_dir``,
called before the kernels are defined (sim_plant.physics, robbit's main; cheap:
it imports nothing of numba), then points numba at a private folder in the
temporary directory; where numba's own places work it changes nothing.
"""

from __future__ import annotations

import os
import sys
import tempfile

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# the folders holding cached kernels (their __pycache__ is numba's in-tree place)
_KERNEL_DIRS = tuple(os.path.join(_ROOT, *d) for d in (("sim_plant", "physics"), ("analysis",), ("analysis", "reduced")))


def _writable(path: str) -> bool:
    """What numba's locators test: the folder can be made and a file written in it."""
    try:
        os.makedirs(path, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
        return True
    except OSError:
        return False


def _user_cache_dir() -> str:
    """numba's user-wide place on Linux (appdirs): $XDG_CACHE_HOME or ~/.cache, then numba."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "numba")


def _numba_finds_a_place() -> bool:
    given = os.environ.get("NUMBA_CACHE_DIR")
    if given and _writable(given):
        return True
    in_tree = [d for d in _KERNEL_DIRS if os.path.isdir(d)]
    if in_tree and all(_writable(os.path.join(d, "__pycache__")) for d in in_tree):
        return True
    return _writable(_user_cache_dir())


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


def ensure_cache_dir() -> str | None:
    """Give numba a writable cache place if it has none (see the module docstring): the
    folder chosen and set as NUMBA_CACHE_DIR (also in numba's loaded configuration),
    or None when numba's own places work (or nothing is writable: then numba's error
    stands, naming the file)."""
    if _numba_finds_a_place():
        return None
    path = _private_dir()
    if path is None:
        return None
    os.environ["NUMBA_CACHE_DIR"] = path
    config = sys.modules.get("numba.core.config")
    if config is not None:  # numba already read its environment: the locators read this
        config.CACHE_DIR = path  # type: ignore[attr-defined]
    return path
