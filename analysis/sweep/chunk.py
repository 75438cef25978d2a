"""The unit of work of every sweep backend: one simulate_batch call over a chunk of
controls. Module-level functions, so a process pool or a Dask worker pickles them by name."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import numpy.typing as npt

from .options import OUT_KEYS, SweepOptions, build_model

FloatArray = npt.NDArray[np.float64]
ChunkResult = dict[str, Any]  # OUT_KEYS: float arrays of the chunk's length; wall_s: np.float64 [s]
Job = tuple[int, FloatArray, FloatArray, dict[str, Any]]  # chunk index, T_Nm, dzeta_lim_Nms, options


def run_chunk(T_Nm: npt.ArrayLike, dzeta_lim_Nms: npt.ArrayLike, opts: dict[str, Any],
              threads: int | None = None) -> ChunkResult:
    """The unit of work of every backend: one simulate_batch over a chunk.

    opts: SweepOptions.as_dict() (plain data, so it pickles to any worker);
    threads: numba threads for this call (None = numba's current setting).
    Returns a dict of float arrays (OUT_KEYS) plus wall_s (s).
    """
    import numba
    from sim_plant.physics import simulate_batch
    if threads is not None:
        numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))  # type: ignore[attr-defined]
    params, shape = build_model(opts)
    t0 = time.perf_counter()
    r = simulate_batch(T_Nm, dzeta_lim_Nms, duration_s=opts["duration_s"], dt_s=opts["dt_s"],
                       pause_s=opts["pause_s"], resume=opts["resume"], params=params, shape=shape)
    out: ChunkResult = {k: np.asarray(r[k], dtype=float) for k in OUT_KEYS}
    out["wall_s"] = np.float64(time.perf_counter() - t0)
    return out


def _warm(threads):
    """Worker initialiser: load the compiled kernel once (numba cache) before timing starts."""
    run_chunk(np.array([0.1]), np.array([0.05]),
              SweepOptions(duration_s=1e-3).as_dict(), threads)
