"""Output files written atomically: a temporary file in the same folder, flushed to
disk, then ``os.replace`` over the target. A reader, a resumed job or a process that
is killed half-way sees the old file or the new one, never a truncated one.

The one helper every package uses for its finished outputs (JSON, PNG, NPZ, CSV,
Markdown); it imports nothing of ours, so the layers allow it everywhere (it is the
bottom layer beside ``firmware``, which runs on MicroPython and writes no files).
Tables streamed during a run (ticks.csv, events.jsonl, the logs) are the exception by
design: they are flushed row by row so that a crash keeps what came before.
"""

import contextlib
import json
import os
import tempfile


@contextlib.contextmanager
def atomic_write(path, mode="w", encoding="utf-8", newline=None):
    """``with atomic_write(path, "w" | "wb") as f:`` -- write ``f``; ``path`` appears
    (or is replaced) only when the block ends without an exception."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=folder)
    try:
        if "b" in mode:
            f = os.fdopen(fd, mode)
        else:
            f = os.fdopen(fd, mode, encoding=encoding, newline=newline)
        with f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs get the usual mode
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_bytes_atomic(path, data):
    """Write ``data`` (bytes) to ``path`` atomically."""
    with atomic_write(path, "wb") as f:
        f.write(data)


def write_text_atomic(path, text, encoding="utf-8"):
    """Write ``text`` to ``path`` atomically (no newline translation)."""
    with atomic_write(path, "w", encoding=encoding, newline="") as f:
        f.write(text)


def write_json_atomic(path, data, indent=2):
    """Write ``data`` as sorted, indented JSON with a final newline, atomically."""
    with atomic_write(path, "w") as f:
        json.dump(data, f, indent=indent, sort_keys=True)
        f.write("\n")


def savefig_atomic(fig, path, **kwargs):
    """``fig.savefig(path, **kwargs)``, atomically (the format from the file name)."""
    fmt = kwargs.pop("format", None) or os.path.splitext(os.fspath(path))[1].lstrip(".") or None
    with atomic_write(path, "wb") as f:
        fig.savefig(f, format=fmt, **kwargs)
    return path
