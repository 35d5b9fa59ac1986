"""``nashlab compare SPEC``: an equal-budget comparison (methods x types x seeds), then Table I.

Every cell is one Optuna trial, enqueued once with its slot; workers take cells until none is left. The
table is built from the cells' MLflow runs by the same code as ``nashlab report``.
"""

from __future__ import annotations

from service.sweep_cmd import add_study_parser


def table_files(stores, spec, summary) -> list:
    """Table I (and the figures) of the comparison's complete cells, under WORKDIR/studies/NAME/report/."""
    from evaluation.report import ReportSettings, build_report

    complete = summary[summary["state"] == "COMPLETE"] if not summary.empty else summary
    runs = [r for r in complete.get("mlflow_run_id", []) if isinstance(r, str)]
    if not runs:
        return []
    out = stores.workdir / "studies" / spec.name / "report"
    result = build_report(stores.tracking_uri, out, ReportSettings(runs=tuple(runs), belief=False,
                                                                  log_to_mlflow=False))
    return result["files"]


def add_parser(sub) -> None:
    add_study_parser(sub, "compare", "comparison", "equal-budget comparison of methods (Table I with intervals)",
                     __doc__, "a shipped comparison spec name (compare-default) or a YAML file")
