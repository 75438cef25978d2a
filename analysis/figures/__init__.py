"""The figures of the paper's analysis, one module per figure: Figs. 4a/4b and 5a
(``maps``), Fig. 7 (``fig7``, for the reduced and the full model), Fig. 3 (``fig3``), the
box-sweep maps (``box_maps``); ``reduced.make_all`` draws the reduced model's set."""

from analysis.figures.reduced import compute, make_all

__all__ = ["compute", "make_all"]
