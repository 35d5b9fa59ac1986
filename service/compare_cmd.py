"""``nashlab compare SPEC``: an equal-budget comparison (methods x types x seeds), then Table I.

Every cell is one Optuna trial, enqueued once with its slot; workers take cells until none is left. The
table is built from the cells' MLflow runs by the same code as ``nashlab report``.
"""

from __future__ import annotations

from service.sweep_cmd import add_study_parser


def add_parser(sub) -> None:
    add_study_parser(sub, "compare", "comparison", "equal-budget comparison of methods (Table I with intervals)",
                     __doc__, "a shipped comparison spec name (compare-default) or a YAML file")
