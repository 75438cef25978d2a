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
    open(tree / "build", "w").close()  # nor the checkout's build/numba-cache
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


def test_a_users_own_cache_folder_is_kept(monkeypatch, tmp_path):
    from sim_plant import numba_cache

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    assert numba_cache.ensure_cache_dir() is None and os.environ["NUMBA_CACHE_DIR"] == str(tmp_path / "mine")


def test_a_changed_callee_gets_a_fresh_cache_folder(monkeypatch, tmp_path):
    """numba checks a cached kernel against its own file only: after kernel.py changes, a
    caller in analysis/ would keep the old physics compiled in. The folder is named after
    every kernel module's source, so any change starts an empty one."""
    from sim_plant import numba_cache

    src = tmp_path / "physics"
    src.mkdir()
    (src / "kernel.py").write_text("def step(x):\n    return x + 1\n")
    (src / "caller.py").write_text("from kernel import step\n")
    monkeypatch.setattr(numba_cache, "_KERNEL_DIRS", (str(src),))
    monkeypatch.setattr(numba_cache, "_parents", lambda: [str(tmp_path / "cache")])
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    first = numba_cache.ensure_cache_dir()
    assert first and os.path.isdir(first) and os.environ["NUMBA_CACHE_DIR"] == first
    assert numba_cache.ensure_cache_dir() == first  # same sources (a child inheriting it too): same folder
    (src / "kernel.py").write_text("def step(x):\n    return x + 2\n")  # the callee only
    second = numba_cache.ensure_cache_dir()
    assert second != first and os.path.dirname(second) == os.path.dirname(first)
    assert os.path.isdir(first)  # another checkout sharing the folder may still use it


def test_old_digest_folders_are_pruned(monkeypatch, tmp_path):
    from sim_plant import numba_cache

    parent = tmp_path / "cache"
    old, recent = parent / "kernels-0000000000000000", parent / "kernels-1111111111111111"
    for d in (old, recent):
        d.mkdir(parents=True)
    stale = numba_cache.time.time() - (numba_cache.KEEP_DAYS + 1) * 86400
    os.utime(old, (stale, stale))
    monkeypatch.setattr(numba_cache, "_parents", lambda: [str(parent)])
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    chosen = numba_cache.ensure_cache_dir()
    assert os.path.isdir(chosen) and not old.exists() and recent.exists()
