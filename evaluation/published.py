"""The published numbers of the paper nashlab reproduces, cell by cell, for the report to print beside its own.

Zhang, Ghimire, Zhang, Xu, Ren, *Approximating Discontinuous Nash Equilibrial Values of Two-Player General-Sum
Differential Games* (ICRA 2023). Every number is as printed there; percentages are in percent. Each method was
trained on its full published schedule (SL 100k iterations, SSL 270k, HL 200k, VH 50 x 5.4k; Case 2: SSL 360k,
VH 50 x 7.2k), one run per cell, tested on 600 X_GT starts per type pair (500 X_XP starts). The paper pools the
(a,na) and (na,a) configurations into one (a,na) row, as Table I of the report does.

Keys use the report's own labels: test-set labels ``gt`` / ``xp``, type keys ``"a,a"``, ``"a,na"``,
``"na,na"``, method labels ``SL``, ``SSL``, ``HL``, ``VH``, activation names of :mod:`modules.networks`
(the paper's ``sin`` is nashlab's ``sine``), boundary norms ``L1`` / ``L2``. A cell the paper does not have
is absent (the report prints ``-``).
"""

from __future__ import annotations

from typing import NamedTuple

CITATION = "Zhang et al., ICRA 2023"


class Table1Cell(NamedTuple):
    value_mae: float  #: ``|V - V̂|``
    control_mae: float  #: ``|u - û|``
    control_var: float  #: the "±" after it (the variance of the absolute control error)
    collisions_pct: float  #: avoidable collisions, percent of all starts


#: Table I: (test label, types, method) -> cell
TABLE1: dict[tuple[str, str, str], Table1Cell] = {
    ("gt", "a,a", "SL"): Table1Cell(0.57, 0.12, 0.36, 1.67),
    ("gt", "a,a", "SSL"): Table1Cell(3.39, 0.96, 4.19, 84.8),
    ("gt", "a,a", "HL"): Table1Cell(0.46, 0.09, 0.10, 0.00),
    ("gt", "a,a", "VH"): Table1Cell(4.17, 0.34, 0.19, 0.67),
    ("gt", "a,na", "SL"): Table1Cell(10.58, 0.54, 3.92, 4.50),
    ("gt", "a,na", "SSL"): Table1Cell(15.33, 1.27, 7.16, 83.3),
    ("gt", "a,na", "HL"): Table1Cell(9.43, 0.49, 3.55, 3.50),
    ("gt", "a,na", "VH"): Table1Cell(79.35, 1.10, 5.42, 0.50),
    ("gt", "na,na", "SL"): Table1Cell(3.49, 0.10, 0.46, 4.33),
    ("gt", "na,na", "SSL"): Table1Cell(114.67, 1.88, 13.72, 83.5),
    ("gt", "na,na", "HL"): Table1Cell(1.00, 0.04, 0.03, 1.33),
    ("gt", "na,na", "VH"): Table1Cell(21.76, 0.34, 1.33, 8.50),
    ("xp", "a,a", "SL"): Table1Cell(0.69, 0.17, 0.28, 0.20),
    ("xp", "a,a", "SSL"): Table1Cell(1.54, 0.37, 1.88, 35.2),
    ("xp", "a,a", "HL"): Table1Cell(0.41, 0.09, 0.08, 0.20),
    ("xp", "a,a", "VH"): Table1Cell(2.03, 0.20, 0.07, 0.20),
    ("xp", "a,na", "SL"): Table1Cell(19.01, 0.56, 3.09, 0.60),
    ("xp", "a,na", "SSL"): Table1Cell(19.57, 0.58, 3.89, 31.3),
    ("xp", "a,na", "HL"): Table1Cell(17.39, 0.46, 3.17, 0.10),
    ("xp", "a,na", "VH"): Table1Cell(32.64, 0.57, 2.71, 0.20),
    ("xp", "na,na", "SL"): Table1Cell(4.25, 0.30, 0.72, 2.20),
    ("xp", "na,na", "SSL"): Table1Cell(60.39, 0.95, 7.31, 36.0),
    ("xp", "na,na", "HL"): Table1Cell(1.80, 0.10, 0.12, 0.00),
    ("xp", "na,na", "VH"): Table1Cell(11.54, 0.24, 0.68, 6.40),
}

#: Table II (Case 1 (a,a), X_GT, avoidable collisions %): (method, activation) with the L1 boundary norm
TABLE2_ACTIVATION: dict[tuple[str, str], float] = {
    ("SL", "tanh"): 1.67, ("SL", "relu"): 2.50, ("SL", "sine"): 19.5,
    ("SSL", "tanh"): 84.8, ("SSL", "relu"): 84.0, ("SSL", "sine"): 84.7,
    ("HL", "tanh"): 0.0, ("HL", "relu"): 19.8, ("HL", "sine"): 28.7,
}
#: Table II, HL with tanh: boundary norm -> avoidable collisions %
TABLE2_NORM: dict[str, float] = {"L1": 0.0, "L2": 0.4}

#: Table III (incomplete information, empathetic decisions, collisions %): (true types, p, method)
TABLE3: dict[tuple[str, float, str], float] = {
    ("a,a", 0.8, "HL"): 0.00, ("a,a", 0.8, "SL"): 0.00,
    ("a,a", 0.2, "HL"): 2.00, ("a,a", 0.2, "SL"): 8.00,
    ("na,na", 0.8, "HL"): 2.00, ("na,na", 0.8, "SL"): 2.67,
    ("na,na", 0.2, "HL"): 0.67, ("na,na", 0.2, "SL"): 6.67,
}

#: Table IV (Case 2, X_GT, collision-free test set: every collision avoidable, %): method -> rate
TABLE4: dict[str, float] = {"HL": 1.67, "SL": 2.17, "SSL": 98.8, "VH": 95.7}


def pct(value: float | None) -> str:
    """A published percentage as the report prints it (``-`` where the paper has no such cell)."""
    return "-" if value is None else f"{value:.2f}%"
