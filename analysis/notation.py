"""The paper's symbols and units, written once for every figure and printed table.

Figures write the symbols as the paper does, in matplotlib's mathtext (``$T$``,
``$d\\zeta_{\\mathrm{lim}}$``, ``$\\phi_{TO}$``, ``$E_{TO}$``, ``$|\\lambda|_{\\max}$``,
``$\\epsilon$``); printed text, which has no mathtext, uses the plain names of the JSON
keys (T, dzeta_lim, phi_TO, ...).

Impulse per travelled distance (the paper's dzeta / x) is an impulse [Nms] over a
distance [m]: N m s / m = **N s**, written ``Ns`` everywhere (report text, the JSON
key suffix ``_Ns``, the figures' axes), never "Ns per m".
"""

from __future__ import annotations

IPD_UNIT = "Ns"  # impulse per travelled distance: Nms of impulse per m travelled = N s
IPD_KEY = "impulse_per_distance_" + IPD_UNIT  # its JSON key (summary.json, report.json, fig12.json)

# the symbols, as the paper writes them (mathtext)
T = r"$T$"
T_STAR = r"$T^*$"
DZETA = r"$d\zeta$"
DZETA_LIM = r"$d\zeta_{\mathrm{lim}}$"
DZETA_LIM_STAR = r"$d\zeta^*_{\mathrm{lim}}$"
PHI = r"$\phi$"
PHI_TO = r"$\phi_{TO}$"
E_TO = r"$E_{TO}$"
LAMBDA_MAX = r"$|\lambda|_{\max}$"
EPSILON = r"$\epsilon$"
MU = r"$\mu$"
FRICTION_DEMAND = r"$|\lambda_T / \lambda_N|$"
IPD = r"$d\zeta / x$"

# axis labels used by more than one figure
IPD_LABEL = "impulse per travelled distance %s [%s]" % (IPD, IPD_UNIT)
SPEED_LABEL = "mean speed [m/s]"
TORQUE_LABEL = "flywheel torque %s [Nm]" % T
MOTOR_TORQUE_LABEL = "motor torque %s [Nm]" % T
DZETA_LIM_LABEL = "impulse limit %s [Nms]" % DZETA_LIM
PHI_TO_LABEL = "take-off angle %s [rad]" % PHI_TO
E_TO_LABEL = "take-off energy %s [J]" % E_TO


def eps_text(eps: float) -> str:
    """``$\\epsilon$ = 0.87``: a restitution for a legend."""
    return "%s = %.2f" % (EPSILON, eps)


def ipd_text(value_Ns: float) -> str:
    """An impulse per travelled distance for printed text: ``0.1234 Ns``."""
    return "%.4f %s" % (value_Ns, IPD_UNIT)
