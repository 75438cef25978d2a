"""numba's kernel cache when neither the source tree nor HOME can be written (a
system-wide install): ``robbit`` picks a private cache folder at start-up instead of
dying with ``cannot cache function 'solve_contact': no locator available`` (issue 28,
item 10; sim_plant/numba_cache.py).

The tests run as root here, which writes anywhere: a copy of the packages whose
``__pycache__`` entries are plain files, HOME=/dev/null and NUMBA_CACHE_DIR under
/dev/null fail numba's locators exactly as a read-only install does."""

import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = ("analysis", "firmware", "hil", "host", "robbit", "sim_plant")


@pytest.fixture(scope="module")
def read_only_tree(tmp_path_factory):
    """A copy of the packages where no ``__pycache__`` folder can be made."""
    tree = tmp_path_factory.mktemp("ro-install")
    for name in PACKAGES:
        shutil.copytree(os.path.join(ROOT, name), tree / name,
                        ignore=shutil.ignore_patterns("__pycache__", "*.so", "*.c"))
    for folder, _dirs, files in os.walk(tree):
        if any(f.endswith(".py") for f in files):
            open(os.path.join(folder, "__pycache__"), "w").close()
    return tree


def _env(tree, tmp, **extra):
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": "/dev/null", "PYTHONPATH": str(tree),
           "ROBBIT_ACCEL": "0", "TMPDIR": str(tmp), "PYTHONDONTWRITEBYTECODE": "1"}
    env.update(extra)
    return env


@pytest.mark.parametrize("extra", [{}, {"NUMBA_CACHE_DIR": "/dev/null/numba"}])
def test_the_plant_imports_without_a_writable_cache_place(read_only_tree, tmp_path, extra):
    code = ("import os, sim_plant.physics.contact as c; "
            "print(os.environ['NUMBA_CACHE_DIR'])")
    p = subprocess.run([sys.executable, "-c", code], env=_env(read_only_tree, tmp_path, **extra),
                       capture_output=True, text=True, cwd=str(tmp_path), timeout=300)
    assert p.returncode == 0 and "no locator available" not in p.stderr, p.stderr[-2000:]
    chosen = p.stdout.strip()
    assert chosen.startswith(str(tmp_path)) and os.path.isdir(chosen)
    assert not os.stat(chosen).st_mode & 0o022  # closed to other users: cache files are pickles


def test_the_cli_runs_an_analysis_command(read_only_tree, tmp_path):
    """robbit stability imports analysis.stability's cached kernels first."""
    p = subprocess.run([sys.executable, "-m", "robbit", "stability", "--in", str(tmp_path)],
                       env=_env(read_only_tree, tmp_path), capture_output=True, text=True, cwd=str(tmp_path),
                       timeout=300)
    assert "Traceback" not in p.stderr, p.stderr[-2000:]
    assert p.returncode == 2 and "no fixed_points.npz" in p.stderr


def test_a_writable_tree_changes_nothing(monkeypatch):
    from sim_plant import numba_cache

    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(numba_cache, "_numba_finds_a_place", lambda: True)
    assert numba_cache.ensure_cache_dir() is None and "NUMBA_CACHE_DIR" not in os.environ
