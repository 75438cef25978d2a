"""Sweep result files: one npz per finished chunk (atomic), the manifest, the
merged npz and the per-control CSV.

Layout of an output folder:
  manifest.json          what the sweep is (fingerprint of controls + options)
  chunks/chunk_00012.npz one file per finished chunk, written atomically
  sweep.npz              all arrays of the merged sweep (+ "meta_json")
  sweep.csv              one row per control, units in the column names
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

# a reader (or a resumed sweep) never sees a half-written file
from atomic_io import write_bytes_atomic as atomic_write_bytes

MANIFEST = "manifest.json"
CHUNK_DIR = "chunks"


class SweepStoreError(RuntimeError):
    """The output folder is unusable (belongs to another sweep, corrupt chunk, ...)."""


class SweepMismatchError(SweepStoreError):
    """The output folder holds chunks of a different sweep (other controls or options)."""


def _npz_bytes(arrays):
    import io
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def atomic_savez(path: str, arrays: Mapping[str, npt.ArrayLike]) -> None:
    """np.savez of ``arrays`` to ``path``, written atomically."""
    atomic_write_bytes(path, _npz_bytes(arrays))


class ChunkStore:
    """Finished chunks of one sweep in out_dir; fingerprint guards against mixing sweeps."""

    def __init__(self, out_dir: str, fingerprint: str, manifest: Mapping[str, Any], overwrite: bool = False) -> None:
        self.out_dir = out_dir
        self.chunk_dir = os.path.join(out_dir, CHUNK_DIR)
        os.makedirs(self.chunk_dir, exist_ok=True)
        path = os.path.join(out_dir, MANIFEST)
        if os.path.exists(path) and not overwrite:
            try:
                with open(path) as f:
                    old = json.load(f)
            except (OSError, ValueError) as exc:
                raise SweepStoreError("cannot read %s: %s" % (path, exc))
            if old.get("fingerprint") != fingerprint:
                raise SweepMismatchError(
                    "%s holds a different sweep (fingerprint %s, this one %s): use another --out "
                    "folder or overwrite it" % (out_dir, old.get("fingerprint"), fingerprint))
        else:
            if overwrite:
                self.clear()
            m = dict(manifest)
            m["fingerprint"] = fingerprint
            atomic_write_bytes(path, (json.dumps(m, indent=1, sort_keys=True) + "\n").encode())
        self.fingerprint = fingerprint

    def path(self, index: int) -> str:
        return os.path.join(self.chunk_dir, "chunk_%05d.npz" % index)

    def clear(self) -> None:
        for name in os.listdir(self.chunk_dir):
            if name.startswith("chunk_") or name.startswith(".tmp_"):
                os.unlink(os.path.join(self.chunk_dir, name))

    def done(self) -> set[int]:
        """Indices of the chunks already stored."""
        out = set()
        for name in os.listdir(self.chunk_dir):
            if name.startswith("chunk_") and name.endswith(".npz"):
                try:
                    out.add(int(name[6:-4]))
                except ValueError:
                    pass
        return out

    def save(self, index: int, arrays: Mapping[str, npt.ArrayLike]) -> None:
        a = dict(arrays)
        a["fingerprint"] = np.array(self.fingerprint)
        atomic_savez(self.path(index), a)

    def load(self, index: int) -> dict[str, npt.NDArray[Any]]:
        p = self.path(index)
        try:
            with np.load(p, allow_pickle=False) as f:
                if str(f["fingerprint"]) != self.fingerprint:
                    raise SweepMismatchError("%s belongs to another sweep" % p)
                return {k: f[k] for k in f.files if k != "fingerprint"}
        except (OSError, ValueError, KeyError) as exc:
            raise SweepStoreError("chunk file %s is unreadable (%s): delete it to rerun "
                                  "that chunk" % (p, exc))


def write_npz(path: str, arrays: Mapping[str, npt.ArrayLike], meta: Mapping[str, Any]) -> None:
    """np.savez of ``arrays`` plus ``meta`` as JSON (key meta_json), written atomically."""
    a = dict(arrays)
    a["meta_json"] = np.array(json.dumps(meta, sort_keys=True))
    atomic_savez(path, a)


def read_npz(path: str) -> tuple[dict[str, npt.NDArray[Any]], dict[str, Any]]:
    """(arrays, meta) from a file written by write_npz."""
    with np.load(path, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files if k != "meta_json"}
        meta = json.loads(str(f["meta_json"])) if "meta_json" in f.files else {}
    return arrays, meta


def write_csv(path: str, columns: Mapping[str, npt.NDArray[Any] | Sequence[float]]) -> None:
    """One row per control; columns is an ordered dict name -> 1-D array.
    Floats with 17 significant digits, so the CSV round-trips exactly."""
    names = list(columns)
    n = len(columns[names[0]]) if names else 0
    for k in names:
        if len(columns[k]) != n:
            raise ValueError("column %r has %d rows, expected %d" % (k, len(columns[k]), n))
    import io
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["index"] + names)
    cols = [np.asarray(columns[k], dtype=float) for k in names]
    for i in range(n):
        w.writerow([i] + ["%.17g" % c[i] for c in cols])
    atomic_write_bytes(path, buf.getvalue().encode())


def read_csv(path: str) -> dict[str, npt.NDArray[Any]]:
    """Columns of a CSV written by write_csv as float arrays (index as int)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    head = rows[0]
    out = {h: np.array([float(r[i]) for r in rows[1:]]) for i, h in enumerate(head)}
    out["index"] = out["index"].astype(int)
    return out
