"""Full-model sweep engine (chunks, local pool or Dask, resumable) and the
performance-from-rest analysis (Figs. 3 and 7)."""
from .options import OUT_KEYS, SweepError, SweepOptions
from .chunk import run_chunk
from .backends import make_backend
from .runner import run_sweep, chunk_bounds
from .store import SweepStoreError, SweepMismatchError, read_csv, read_npz
from .controls import box_controls, fixed_point_controls, ControlsUnavailableError

__all__ = ["SweepOptions", "SweepError", "run_sweep", "run_chunk", "chunk_bounds", "make_backend",
           "OUT_KEYS", "SweepStoreError", "SweepMismatchError", "read_csv", "read_npz",
           "box_controls", "fixed_point_controls", "ControlsUnavailableError"]
