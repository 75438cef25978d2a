"""The compiled copies of the simulation's per-tick modules (sim_plant/accel.py): used
only while they match their source, and the runs they make are the same byte for byte."""

import importlib.machinery
import json
import os
import subprocess
import sys
import textwrap

import pytest

from sim_plant import accel

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXT = tuple(importlib.machinery.EXTENSION_SUFFIXES)


def _python(code, env_extra=None, cwd=ROOT):
    env = dict(os.environ, PYTHONPATH=ROOT)
    env.update(env_extra or {})
    p = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, env=env,
                       cwd=cwd, timeout=300)
    assert p.returncode == 0, p.stderr
    return p.stdout


_RUN = """
    import json, sys
    from hil.lockstep import run_lockstep
    from hil.scenario import Scenario
    from sim_plant import accel
    run_lockstep(Scenario(duration_s=1.5), folder=sys.argv[1] if len(sys.argv) > 1 else %r, progress=False,
                 plots=False)
    print(json.dumps(accel.loaded()))
"""


def test_compiled_and_interpreted_runs_record_the_same_bytes(tmp_path):
    accel.build()  # nothing to do after scripts/setup
    loaded = {}
    for mode in ("1", "0"):
        folder = str(tmp_path / ("accel" + mode))
        loaded[mode] = json.loads(_python(_RUN % folder, {"ROBBIT_ACCEL": mode}).splitlines()[-1])
    assert set(loaded["1"].values()) == {"compiled"} and set(loaded["1"]) == accel.ACCELERATED
    assert set(loaded["0"].values()) == {"source"}
    names = sorted(os.listdir(str(tmp_path / "accel1")))
    assert {"can.log", "ticks.csv", "plant.csv", "hops.csv", "brake_link.log", "summary.json"} <= set(names)
    for name in names:
        if name == "timing.json":
            continue  # wall-clock figures
        with open(str(tmp_path / "accel1" / name), "rb") as a, open(str(tmp_path / "accel0" / name), "rb") as b:
            assert a.read() == b.read(), name


_DEMO = """
    import importlib.machinery, sys
    sys.path.insert(0, %r)
    from sim_plant import accel
    accel.ACCELERATED.add("accdemo.mod")
    if "build" in sys.argv:
        print("built", accel.build(["accdemo.mod"], root=%r))
    import accdemo.mod
    print(accdemo.mod.f(), accdemo.mod.__file__.endswith(tuple(importlib.machinery.EXTENSION_SUFFIXES)))
"""


def _demo(tmp, *args):
    code = _DEMO % (str(tmp), str(tmp))
    env = dict(os.environ, PYTHONPATH=ROOT, ROBBIT_ACCEL_DIR=str(tmp / "cache"))
    p = subprocess.run([sys.executable, "-c", textwrap.dedent(code)] + list(args), capture_output=True, text=True,
                       env=env, timeout=300)
    assert p.returncode == 0, p.stderr
    return p.stdout.split("\n")


def test_an_edited_module_runs_from_source_until_it_is_compiled_again(tmp_path):
    pkg = tmp_path / "accdemo"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("from sim_plant.accel import install_finder\ninstall_finder()\n")
    (pkg / "mod.py").write_text("VALUE = 1\n\n\ndef f():\n    return VALUE + 1\n")
    assert _demo(tmp_path)[0] == "2 False"  # nothing built yet: the source
    out = _demo(tmp_path, "build")
    assert out[0] == "built ['accdemo.mod']" and out[1] == "2 True"  # the compiled copy
    (pkg / "mod.py").write_text("VALUE = 5\n\n\ndef f():\n    return VALUE + 1\n")
    assert _demo(tmp_path)[0] == "6 False"  # edited: never the stale copy
    out = _demo(tmp_path, "build")
    assert out[1] == "6 True"
    copies = os.listdir(str(tmp_path / "cache" / sys.implementation.cache_tag))
    assert len(copies) == 1 and copies[0].startswith("accdemo.mod.")  # the stale copy was removed


def test_a_module_that_does_not_compile_is_a_clear_error(tmp_path, monkeypatch):
    pkg = tmp_path / "accbad"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "mod.py").write_text("def f(:\n    pass\n")
    monkeypatch.setenv("ROBBIT_ACCEL_DIR", str(tmp_path / "cache"))
    with pytest.raises(accel.AccelBuildError, match="could not compile accbad.mod"):
        accel.build(["accbad.mod"], root=str(tmp_path))
    assert not [f for f in os.listdir(accel.cache_dir()) if f.startswith("accbad")]


def test_the_switch_turns_the_hook_off(monkeypatch):
    monkeypatch.setenv("ROBBIT_ACCEL", "0")
    assert set(accel.status().values()) == {"off"}
    out = _python("import hil.lockstep, json; from sim_plant import accel; print(json.dumps(accel.loaded()))",
                  {"ROBBIT_ACCEL": "0"})
    assert set(json.loads(out.splitlines()[-1]).values()) == {"source"}


def _demo_pkg(tmp_path, body="VALUE = 1\n\n\ndef f():\n    return VALUE + 1\n"):
    pkg = tmp_path / "accdemo"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "mod.py").write_text(body)
    return pkg


def test_a_shared_cache_keeps_the_copies_other_checkouts_built(tmp_path, monkeypatch):
    """A cache outside the checkout (ROBBIT_ACCEL_DIR, or build/ linked from another
    checkout) holds copies of other checkouts' sources: a build leaves them there."""
    monkeypatch.setenv("ROBBIT_ACCEL_DIR", str(tmp_path / "shared"))
    monkeypatch.setattr(accel, "ACCELERATED", accel.ACCELERATED | {"accdemo.mod"})
    root = tmp_path / "checkout"
    root.mkdir()
    _demo_pkg(root)
    os.makedirs(accel.cache_dir())
    others = [accel.artifact_path("accdemo.mod", "%020x" % i) for i in range(1, 3)]
    for path in others:
        open(path, "wb").close()
    assert accel.build(["accdemo.mod"], root=str(root)) == ["accdemo.mod"]
    assert all(os.path.exists(p) for p in others)  # not ours to delete
    for i in range(3, 3 + accel.KEEP_SHARED):  # but the directory does not grow without end
        open(accel.artifact_path("accdemo.mod", "%020x" % i), "wb").close()
    accel.build(["accdemo.mod"], root=str(root))
    copies = accel._copies("accdemo.mod", os.listdir(accel.cache_dir()))
    assert len(copies) == accel.KEEP_SHARED and os.path.basename(accel.artifact_path(
        "accdemo.mod", accel._digest(accel.source_path("accdemo.mod", str(root))))) in copies


def test_the_pxd_is_part_of_the_copy(tmp_path, monkeypatch):
    """A .pxd beside the source (extension types) is compiled with it and names the copy:
    an edited .pxd is never shadowed by the copy built from the old one."""
    monkeypatch.setenv("ROBBIT_ACCEL_DIR", str(tmp_path / "cache"))
    pkg = _demo_pkg(tmp_path, "class C:\n    def __init__(self):\n        self.a = 1\n        self.b = 2\n")
    src = accel.source_path("accdemo.mod", str(tmp_path))
    plain = accel._digest(src)
    (pkg / "mod.pxd").write_text("cdef class C:\n    cdef public object a\n    cdef dict __dict__\n")
    with_pxd = accel._digest(src)
    assert with_pxd != plain
    assert accel.build(["accdemo.mod"], root=str(tmp_path)) == ["accdemo.mod"]
    assert os.path.exists(accel.artifact_path("accdemo.mod", with_pxd))
    out = _python("""
        import sys
        sys.path.insert(0, %r)
        from sim_plant import accel
        accel.ACCELERATED.add("accdemo.mod")
        accel.install_finder()
        import accdemo.mod as m
        c = m.C()
        c.b = 3  # not a slot: the instance __dict__ (Python semantics kept)
        print(m.__file__.endswith(tuple(__import__("importlib").machinery.EXTENSION_SUFFIXES)), c.a, c.b,
              type(m.C.__dict__["a"]).__name__)
    """ % str(tmp_path), {"ROBBIT_ACCEL_DIR": str(tmp_path / "cache")})
    assert out.split() == ["True", "1", "3", "getset_descriptor"]
    (pkg / "mod.pxd").write_text("cdef class C:\n    cdef public object a, b\n    cdef dict __dict__\n")
    assert accel._digest(src) != with_pxd  # the edited .pxd: a new copy to build
