"""Evaluating value models on test sets: the work behind ``nashlab evaluate``, callable from a sweep trial.

:func:`evaluate_models` pairs every model with the test sets of its game and types, checks every input
before the first rollout (game, types, state dimension, train/test overlap, output directories), then
evaluates, writes and logs each pair.

**Where results go.** Each evaluation is named by its model and its test set, so no two overwrite each
other: the model key is the MLflow run id, or for a file its stem and the first 8 hex digits of its
SHA-256 (two runs' ``value_model.pt`` differ); the test key is ``LABEL-HASH`` (the label, by default the
test set's domain, and the first 12 hex digits of the test set's content hash; a bare-starts CSV uses its
file's SHA-256), plus the selection (``-collision-free``, ``-firstN``) when only some starts are used.

* files: ``WORKDIR/evaluations/MODEL-TEST/`` by default; ``--out DIR`` with one evaluation writes into
  ``DIR``, with several into ``DIR/MODEL-TEST/``. A directory is written only if it is new, empty, or holds
  an earlier evaluation of the same model on the same test set (its ``summary.json`` says so), which is
  replaced; anything else is refused before any work starts, so a user's file is never overwritten;
* MLflow (the model's run): metrics ``eval/TEST/<name>``, tags ``eval/TEST/{label,test_path,test_hash,
  selection}``, artifacts under ``evaluation/TEST/``.

**The Nash gap** (``nash_gap``, a :class:`evaluation.pipeline.NashGapSettings`; ``None``, the default, skips it)
adds the ``nash_gap_*`` metrics to the same summary, files and ``eval/TEST/`` metrics: it is measured on a subset
of the evaluation's starts, so it does not change ``TEST``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import re
from dataclasses import dataclass
from pathlib import Path

from evaluation.models import LoadedModel, check_state_dimension, load_model
from evaluation.pipeline import (
    OUTPUT_FILES,
    EvalSettings,
    Evaluation,
    NashGapSettings,
    check_nash_gap,
    check_output_dir,
    evaluate,
    log_to_mlflow,
    write_outputs,
)
from evaluation.testset import TestSet, check_compatible, check_disjoint, sanitise_label

log = logging.getLogger(__name__)


@dataclass
class EvaluationResult:
    model: LoadedModel
    test: TestSet
    evaluation: Evaluation
    out: Path
    paths: list[Path]
    #: the run the results were logged to, ``None`` when not logged
    logged_to: str | None


def load_models(specs, *, tracking_uri: str | None = None, device: str = "cpu", game: str | None = None,
                types: tuple[str, ...] | None = None) -> list[LoadedModel]:
    """Load every ``--model`` spec; ``game``/``types`` fill in what a model does not record."""
    models = []
    for spec in specs:
        model = load_model(spec, tracking_uri=tracking_uri, device=device)
        _fill_unrecorded(model.info, spec, "game", game)
        _fill_unrecorded(model.info, spec, "types", types)
        models.append(model)
    return models


def _fill_unrecorded(info, spec: str, field: str, given) -> None:
    """``--game``/``--types`` fill in what a model does not record; they never override what it does."""
    recorded = getattr(info, field)
    if given is None or recorded == given:
        return
    if recorded is not None:
        raise ValueError(f"{field}: model {spec} records {recorded!r}; --{field} {given!r} applies only to models "
                         f"that record none (drop --{field})")
    setattr(info, field, given)


def pair_models(models: list[LoadedModel], tests: list[TestSet], device: str = "cpu"):
    """(model, test) pairs to evaluate: each model on every test set of its game and types.

    With one model and one test set a mismatch is an error at once; with several, a model is paired with
    the matching test sets, and one that matches none is an error naming the field.
    """
    pairs = []
    for model in models:
        matching, first_error = [], None
        for test in tests:
            try:
                check_compatible(test, model.info)
                check_state_dimension(model.module, test.game, device=device)
            except ValueError as exc:
                first_error = first_error or exc
                continue
            matching.append(test)
        if not matching:
            raise first_error
        pairs += [(model, test) for test in matching]
    return pairs


def test_set_key(test: TestSet) -> str:
    """``LABEL-HASH[-SELECTION]``: names one test set (and which of its starts) in files and MLflow."""
    digest = test.content_hash or (hashlib.sha256(test.path.read_bytes()).hexdigest() if test.path else "none")
    key = f"{test.label}-{digest[:12]}"
    if test.selection != "all":
        parts = [re.sub(r"^first (\d+)$", r"first\1", p.strip().removesuffix(" ground truth"))
                 for p in test.selection.split(",")]
        key += "-" + "-".join(sanitise_label(p) for p in parts)
    return key


def _check_target(out: Path, model_key: str, key: str, field: str) -> None:
    """``out`` may be written: new, empty, or an earlier evaluation of the same model on the same test set."""
    def earlier(path: Path) -> bool:
        try:
            return json.loads((path / "summary.json").read_text()).get("key") == {"model": model_key, "test": key}
        except (OSError, ValueError, AttributeError):
            return False

    held = check_output_dir(out, field, earlier, f"an earlier evaluation of {model_key} on {key}")
    others = sorted(set(held) - set(OUTPUT_FILES))
    if others:
        log.info("%s: keeping %s (not written by nashlab evaluate)", out, ", ".join(others))


def evaluate_models(models: list[LoadedModel], tests: list[TestSet], settings: EvalSettings | None = None, *,
                    workdir: Path, out=None, tracking_uri: str | None = None, force: bool = False,
                    log_runs: bool = True, figure: bool = True,
                    nash_gap: NashGapSettings | None = None) -> list[EvaluationResult]:
    """Evaluate every model on each test set of its game and types (see the module docstring)."""
    settings = settings or EvalSettings()
    check_nash_gap(settings, nash_gap, [test.game for test in tests])
    pairs = pair_models(models, tests, device=settings.device)
    disjoint = [check_disjoint(test, model.info.training_data, force=force) for model, test in pairs]
    field = "--out" if out is not None else "--workdir"
    targets = []
    for model, test in pairs:
        name = f"{model.info.key}-{test_set_key(test)}"
        target = (Path(out) if len(pairs) == 1 else Path(out) / name) if out is not None \
            else Path(workdir) / "evaluations" / name
        _check_target(target, model.info.key, test_set_key(test), field)
        targets.append(target)
    twice = sorted({str(t) for t in targets if targets.count(t) > 1})
    if twice:  # the same model twice, or one test set given twice
        raise ValueError(f"{field}: two evaluations would write {twice[0]}; give each model and test set once")
    results = []
    for (model, test), check, target in zip(pairs, disjoint, targets):
        result = evaluate(model, test, settings, disjointness=check, nash_gap=nash_gap)
        result.summary["key"] = {"model": model.info.key, "test": test_set_key(test)}
        paths = write_outputs(result, target, test.game, figure=figure)
        run_id = model.info.run_id if log_runs else None
        if run_id:
            log_to_mlflow(result, run_id, tracking_uri, paths, key=test_set_key(test))
        results.append(EvaluationResult(model, test, result, target, paths, run_id))
    return results
