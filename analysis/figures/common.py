"""matplotlib without a display (Agg), loaded only when a figure is drawn."""

from __future__ import annotations


from typing import Any


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend (the module)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt
