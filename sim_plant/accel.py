"""Compiled copies of the simulation's per-tick Python modules (Cython), used only while
they match their source.

The lock-step HIL spends most of each control tick in the drive and brake emulators and
the harness around them: plain Python, interpreted. ``build()`` compiles those modules
(``ACCELERATED``) with Cython, unchanged, into ``build/accel/<python>/`` under names that
carry the SHA-256 of the source they came from (with its ``.pxd``, where one declares
the module's classes as extension types: the same Python semantics, attribute slots
read as struct fields instead of dictionary look-ups). ``install_finder()`` (run by the
``sim_plant`` and ``hil`` packages) puts an import hook first on ``sys.meta_path``: a
module in ``ACCELERATED`` is loaded from its compiled copy when one exists for its
current source, and from the source otherwise. An edited module is therefore never
shadowed by a stale build; it runs interpreted until the next ``build()``. A build removes the stale copies of
its modules only from a cache directory inside its own checkout; a shared one (build/
linked from the main checkout, or ``ROBBIT_ACCEL_DIR``) keeps the newest few per module,
as other checkouts' sources may still load them.

The firmware is never compiled: the controller under test runs as the source the board
runs. ``ROBBIT_ACCEL=0`` turns the hook off (everything interpreted, e.g. to step through
the emulators in a debugger); the recordings are the same byte for byte either way
(``tests/test_accel.py``).

    .venv/bin/robbit accel build     # compile what is missing or stale (scripts/setup does)
    .venv/bin/robbit accel status    # which modules an import loads compiled
"""

import hashlib
import importlib.machinery
import importlib.util
import os
import shutil
import sys
import sysconfig
import tempfile

ACCELERATED = {
    "sim_plant.epos2_emulator.dictionary",
    "sim_plant.epos2_emulator.drive",
    "sim_plant.epos2_emulator.heartbeat",
    "sim_plant.epos2_emulator.motor",
    "sim_plant.epos2_emulator.pdo_engine",
    "sim_plant.epos2_emulator.state_machine",
    "sim_plant.epos2_emulator.transport",
    "sim_plant.brake_emulator",
    "hil.lockstep",
    "hil.robot",  # PlantShaft.advance runs at every drive substep
    "hil.fault_schedule",
    "hil.lockstep_bus",
    "hil.can_tap",
    "host.recording",
    "sim_plant.physics.plant",
}
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENV_SWITCH = "ROBBIT_ACCEL"


class AccelBuildError(RuntimeError):
    """A module could not be compiled (the compiler's output is in the message)."""


def cache_dir():
    """Where the compiled copies live: ``build/accel/<cache tag>`` (``ROBBIT_ACCEL_DIR`` overrides)."""
    base = os.environ.get("ROBBIT_ACCEL_DIR") or os.path.join(ROOT, "build", "accel")
    return os.path.join(base, sys.implementation.cache_tag)


def source_path(name, root=ROOT):
    """The .py file of module ``name`` (dotted, relative to ``root``, the repository)."""
    return os.path.join(root, *name.split(".")) + ".py"


def _digest(path):
    """The first 20 hex digits of the SHA-256 of the module's source ``path`` and, when
    there is one, of its ``.pxd`` beside it (Cython compiles the pair: an edited .pxd is
    another copy)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        h.update(f.read())
    pxd = path[:-3] + ".pxd"
    if os.path.exists(pxd):
        with open(pxd, "rb") as f:
            h.update(b"\0pxd\0" + f.read())
    return h.hexdigest()[:20]


def artifact_path(name, digest):
    suffix = sysconfig.get_config_var("EXT_SUFFIX") or importlib.machinery.EXTENSION_SUFFIXES[0]
    return os.path.join(cache_dir(), "%s.%s%s" % (name, digest, suffix))


def enabled():
    return os.environ.get(ENV_SWITCH, "1") != "0"


class _Finder:
    """Loads a module of ACCELERATED from its compiled copy when that matches the source."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname not in ACCELERATED or not enabled() or not path:
            return None
        src = os.path.join(path[0], fullname.rpartition(".")[2] + ".py")
        try:
            art = artifact_path(fullname, _digest(src))
        except OSError:
            return None
        if not os.path.exists(art):
            return None  # not built, or built from other source: the interpreter imports the .py
        return importlib.util.spec_from_file_location(fullname, art)

    def invalidate_caches(self):
        pass


_FINDER = _Finder()


def install_finder():
    """Put the hook first on sys.meta_path (once)."""
    if _FINDER not in sys.meta_path:
        sys.meta_path.insert(0, _FINDER)


def status():
    """{module: "compiled" | "source" | "off"} as an import now would load it."""
    out = {}
    for name in sorted(ACCELERATED):
        if not enabled():
            out[name] = "off"
        else:
            out[name] = "compiled" if os.path.exists(artifact_path(name, _digest(source_path(name)))) else "source"
    return out


def loaded():
    """{module: "compiled" | "source"} for the modules of ACCELERATED imported so far."""
    suffixes = tuple(importlib.machinery.EXTENSION_SUFFIXES)
    return {name: ("compiled" if (getattr(sys.modules[name], "__file__", "") or "").endswith(suffixes)
                   else "source") for name in sorted(ACCELERATED) if name in sys.modules}


def build(names=None, log=None, root=ROOT):
    """Compile the modules (default: ACCELERATED; their sources under ``root``) that have
    no copy for their current source; returns the list of modules compiled. Raises
    AccelBuildError when Cython or the C compiler fails."""
    try:
        from Cython.Build import cythonize
        from setuptools import Extension
        from setuptools.dist import Distribution
    except ImportError as exc:
        raise AccelBuildError("compiling needs Cython and setuptools (pip install -e '.[accel]'): %s" % exc)
    names = sorted(ACCELERATED if names is None else names)
    try:
        os.makedirs(cache_dir(), exist_ok=True)
    except OSError as exc:
        raise AccelBuildError("cannot create %s: %s (set ROBBIT_ACCEL_DIR)" % (cache_dir(), exc)) from None
    built = []
    for name in names:
        src = source_path(name, root)
        digest = _digest(src)
        target = artifact_path(name, digest)
        if os.path.exists(target):
            continue
        if log:
            log("accel: compiling %s" % name)
        with tempfile.TemporaryDirectory(prefix="robbit-accel-") as tmp:
            try:
                # annotation_typing off: a type hint must not turn a Python int or float
                # into a C one (Cython would truncate 2.5 passed as "int"), the copies
                # compute what the source does
                exts = cythonize([Extension(name, [src])], build_dir=os.path.join(tmp, "c"), quiet=True,
                                 compiler_directives={"language_level": 3, "binding": True,
                                                      "annotation_typing": False})
                dist = Distribution({"ext_modules": exts, "script_name": "accel", "script_args": []})
                cmd = dist.get_command_obj("build_ext")
                cmd.build_lib = os.path.join(tmp, "lib")
                cmd.build_temp = os.path.join(tmp, "tmp")
                dist.run_command("build_ext")
                produced = cmd.get_ext_fullpath(name)
            except (Exception, SystemExit) as exc:  # distutils reports compiler failures as SystemExit
                raise AccelBuildError("could not compile %s: %s" % (name, exc)) from None
            shutil.copyfile(produced, target + ".tmp")
            os.replace(target + ".tmp", target)
        built.append(name)
    _prune(names, root)
    return built


# copies kept per module in a directory other checkouts share (newest first, by mtime)
KEEP_SHARED = 6


def _owned(root):
    """True when the cache directory lies inside the checkout ``root`` itself (not a
    symlink out of it, not ROBBIT_ACCEL_DIR elsewhere): nobody else builds there."""
    real_root = os.path.realpath(root) + os.sep
    return os.path.realpath(cache_dir()).startswith(real_root)


def _copies(name, files):
    """The file names among ``files`` that are compiled copies of module ``name``."""
    # "<module>.<20 hex digits><EXT_SUFFIX>": the dot after the name tells
    # hil.lockstep's copies from hil.lockstep_bus's
    n = len(name)
    return [f for f in files if f.startswith(name + ".") and f[n + 21:n + 22] == "."
            and all(c in "0123456789abcdef" for c in f[n + 1:n + 21])]


def _prune(names, root):
    """Remove stale copies of ``names``. In a cache directory of this checkout's own,
    every copy not built from the present sources goes; in a shared one (build/ linked
    from another checkout, or ROBBIT_ACCEL_DIR) copies of other checkouts' sources may
    be in use there, so only the oldest beyond the KEEP_SHARED newest per module go."""
    d = cache_dir()
    files = os.listdir(d)
    owned = _owned(root)
    for n in names:
        keep = os.path.basename(artifact_path(n, _digest(source_path(n, root))))
        stale = [f for f in _copies(n, files) if f != keep]
        if not owned:
            stale.sort(key=lambda f: _mtime(os.path.join(d, f)), reverse=True)
            stale = stale[KEEP_SHARED - 1:]
        for f in stale:
            try:
                os.remove(os.path.join(d, f))
            except FileNotFoundError:
                pass  # another checkout's build removed it first


def _mtime(path):
    try:
        return os.path.getmtime(path)
    except OSError:
        return 0.0
