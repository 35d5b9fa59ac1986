"""nashlab's HTTP API (FastAPI): submit sweeps and comparisons, follow them, cancel them.

``nashlab serve`` runs it (:mod:`service.serve_cmd`); OpenAPI docs are at ``/docs``.

* ``POST /sweeps``, ``POST /comparisons``: a spec as JSON (``application/json``) or YAML
  (``application/yaml``, ``text/yaml``), validated into the same typed spec as the CLI's before anything
  is created; then the study is created with its spec, its MLflow parent run and (a comparison) its cells.
  201 when created, 200 when the same spec was submitted before (nothing changes), 409 when a study of
  that name holds another spec.
* ``GET /sweeps``, ``GET /comparisons``: the studies; ``GET /{kind}/{name}``: state, trial counts, best value,
  the MLflow parent run, the comparison table when done; ``GET /{kind}/{name}/trials``: one row per trial;
  ``POST /{kind}/{name}/cancel``: no further trial starts (running ones finish).
* ``GET /health``.

Status answers (the ``GET`` routes but ``/health``) come from the study's last read when it is at most
``Settings.status_max_age`` (1 s) old, rendered to JSON once per read (see :mod:`service.api_views`); with a
read at hand they are answered on the event loop, without a worker thread or a store round trip.

Security: a bearer token (``Authorization: Bearer TOKEN``, compared in constant time) guards every route but
``/health`` and the docs when the API has one; ``nashlab serve`` requires one to listen beyond loopback.
Specs are data (safe YAML, strict models, shipped presets only, no file paths); bodies are capped; every
error is a JSON ``{"detail": message}``, never a traceback; storage URLs and tokens are never returned.

This module never imports torch (a test checks ``sys.modules`` after serving requests).
"""

from __future__ import annotations

import hmac
import json
import logging
from collections.abc import Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass
from typing import Any, Literal

from fastapi import Depends, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from pydantic import BaseModel, TypeAdapter
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException

from configs.sweep_spec import load_spec_text, parse_spec
from service.api_views import Conflict, Limits, NotFound, Studies, Unavailable, View
from sweeps.runner import Stores

log = logging.getLogger(__name__)

MAX_BODY = 256 * 1024
YAML_TYPES = ("application/yaml", "application/x-yaml", "text/yaml", "text/x-yaml")
KINDS = {"sweeps": "sweep", "comparisons": "comparison"}


@dataclass(frozen=True)
class Settings:
    stores: Stores
    token: str | None = None
    limits: Limits = Limits()
    max_body: int = MAX_BODY
    #: seconds between the monitor's rounds (preparing, finishing, reaping studies); 0 turns it off
    monitor_seconds: float = 5.0
    #: ground-truth processes of a preparation
    jobs: int = 1
    #: seconds a study's read answers status requests (0: every request reads the stores)
    status_max_age: float = 1.0


# ------------------------------------------------------------------------------------ schemas
class Counts(BaseModel):
    waiting: int
    running: int
    complete: int
    pruned: int
    failed: int


class MlflowLink(BaseModel):
    experiment: str
    experiment_id: str | None
    parent_run_id: str | None
    #: the parent run's page when the tracking store is a server (None for the embedded store: ``mlflow ui``)
    url: str | None


State = Literal["preparing", "queued", "running", "finishing", "done", "cancelled", "failed"]


class StudySummary(BaseModel):
    name: str
    kind: Literal["sweep", "comparison"]
    state: State
    message: str | None
    total: int
    trials: Counts
    submitted_at: str | None
    cancelled_at: str | None


class StudyDetail(StudySummary):
    best_value: float | None
    best_trial: int | None
    pareto_trials: int | None
    mlflow: MlflowLink
    spec: dict[str, Any]
    #: Table I (markdown) of a finished comparison
    table: str | None
    #: files under WORKDIR/studies/NAME/report/ (also logged to the parent run)
    report_files: list[str]


class StudyList(BaseModel):
    studies: list[StudySummary]


class Health(BaseModel):
    status: Literal["ok"]
    storage: str
    tracking: str


def _scheme(url: str) -> str:
    """A store's kind only (``journal``, ``postgresql``, ``sqlite``, ``http``): never its address."""
    return url.split(":", 1)[0].split("+", 1)[0]


# ------------------------------------------------------------------------------------ requests
def _bearer(settings: Settings):
    async def check(request: Request) -> None:  # no I/O: on the event loop, not in a worker thread
        if settings.token is None:
            return
        scheme, _, given = request.headers.get("authorization", "").partition(" ")
        if scheme.lower() != "bearer" or not given:
            raise HTTPException(401, "authorization: missing; send the header 'Authorization: Bearer TOKEN'",
                                headers={"WWW-Authenticate": "Bearer"})
        if not hmac.compare_digest(given.strip().encode(), settings.token.encode()):
            raise HTTPException(401, "authorization: wrong token", headers={"WWW-Authenticate": "Bearer"})
    return check


async def _body(request: Request, cap: int) -> bytes:
    """The request body, refused (413) as soon as it exceeds ``cap`` bytes, announced or not."""
    announced = request.headers.get("content-length")
    if announced is not None and announced.isdigit() and int(announced) > cap:
        raise HTTPException(413, f"body: {announced} bytes exceed the limit of {cap}; send a smaller spec")
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > cap:
            raise HTTPException(413, f"body: more than {cap} bytes; send a smaller spec")
        chunks.append(chunk)
    return b"".join(chunks)


def _spec(body: bytes, content_type: str, kind: str):
    media = content_type.split(";", 1)[0].strip().lower()
    try:
        text = body.decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError("body: not UTF-8 text") from None
    if media in YAML_TYPES:
        return load_spec_text(text, kind)
    if media in ("application/json", ""):
        try:
            raw = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"body: not valid JSON ({exc.msg} at line {exc.lineno}, column {exc.colno})") from None
        return parse_spec(raw, kind)
    raise HTTPException(415, f"content-type: {media!r}; send application/json or application/yaml")


_SPEC_BODY = {"requestBody": {"required": True, "content": {
    "application/json": {"schema": {"type": "object", "description": "a sweep or comparison spec"}},
    "application/yaml": {"schema": {"type": "string", "description": "the same spec as YAML"}}}}}


# ------------------------------------------------------------------------------------ the app
def create_app(settings: Settings) -> FastAPI:
    studies = Studies(settings.stores, settings.limits, max_age=settings.status_max_age)
    monitor = None
    if settings.monitor_seconds > 0:
        from service.api_jobs import Monitor

        monitor = Monitor(studies, settings.monitor_seconds, settings.jobs)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        if monitor is not None:
            monitor.start()
        yield
        if monitor is not None:
            monitor.stop()

    app = FastAPI(title="nashlab", description=__doc__.split("\n\n")[0], lifespan=lifespan)
    guarded = [Depends(_bearer(settings))]

    @app.exception_handler(HTTPException)
    async def http_error(request: Request, exc: HTTPException):
        return JSONResponse({"detail": exc.detail}, status_code=exc.status_code, headers=exc.headers)

    @app.exception_handler(RequestValidationError)
    async def request_error(request: Request, exc: RequestValidationError):
        where = "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors())
        return JSONResponse({"detail": where}, status_code=422)

    def answer(status: int):
        async def handler(request: Request, exc: Exception):
            return JSONResponse({"detail": str(exc)}, status_code=status)
        return handler

    # a refused spec or value is the client's to fix (422); the rest say what the stores answered
    for error, status in ((NotFound, 404), (Conflict, 409), (Unavailable, 503), (ValueError, 422)):
        app.add_exception_handler(error, answer(status))

    @app.exception_handler(Exception)
    async def crashed(request: Request, exc: Exception):
        # the traceback goes to the API's log only; the client learns that it failed, not how
        log.error("%s %s failed", request.method, request.url.path, exc_info=exc)
        return JSONResponse({"detail": "internal error; the API's log has the details"}, status_code=500)

    @app.get("/health", response_model=Health)
    def health() -> dict:
        try:
            studies.storage.get_all_studies()  # the storage answers
        except Exception as exc:
            log.error("health: the storage does not answer: %s", type(exc).__name__)
            raise Unavailable("storage: the Optuna storage does not answer") from None
        return {"status": "ok", "storage": _scheme(settings.stores.storage_url),
                "tracking": _scheme(settings.stores.tracking_uri)}

    answers = Answers(studies)
    for plural, kind in KINDS.items():
        _routes(app, studies, answers, settings, plural, kind, guarded)
    return app


_ROWS = TypeAdapter(list[dict[str, Any]])


class Answers:
    """Status answers as JSON bytes, rendered once per read of a study (kept in the read's ``memo``)."""

    def __init__(self, studies: Studies):
        self.studies = studies

    def _rendered(self, view: View | None, key: str, make: Callable[[View], bytes], ready: bool) -> bytes | None:
        if view is None or (ready and key not in view.memo):
            return None
        return view.memoized(key, lambda: make(view))

    def _summary(self, view: View) -> bytes:
        return StudySummary(**self.studies.summary(view)).model_dump_json().encode()

    def detail(self, name: str, kind: str, ready: bool = False) -> bytes | None:
        """The detail answer; with ``ready``, only when it is at hand (None: read or render it in a thread)."""
        view = self.studies.peek(name, kind) if ready else self.studies.view(name, kind)
        return self._rendered(view, "detail.json", lambda v: StudyDetail(**self.studies.detail(v)).model_dump_json()
                              .encode(), ready)

    def trials(self, name: str, kind: str, ready: bool = False) -> bytes | None:
        view = self.studies.peek(name, kind) if ready else self.studies.view(name, kind)
        return self._rendered(view, "trials.json", lambda v: _ROWS.dump_json(self.studies.trial_rows(v)), ready)

    def listing(self, kind: str, ready: bool = False) -> bytes | None:
        names = self.studies.peek_names(kind) if ready else self.studies.names(kind)
        if names is None:
            return None
        parts = []
        for name in names:
            try:
                part = self._rendered(self.studies.peek(name) if ready else self.studies.view(name), "summary.json",
                                      self._summary, ready)
            except NotFound:  # deleted since the list was read
                continue
            if part is None:
                return None
            parts.append(part)
        return b'{"studies":[' + b",".join(parts) + b"]}"


async def _answer(render: Callable[..., bytes | None], *args) -> Response:
    """``render(*args, ready=True)`` on the event loop when the answer is at hand, else ``render(*args)`` (which
    may read the stores) in a worker thread."""
    body = render(*args, ready=True)
    if body is None:
        body = await run_in_threadpool(render, *args)
    return Response(body, media_type="application/json")


def _routes(app: FastAPI, studies: Studies, answers: Answers, settings: Settings, plural: str, kind: str,
            guarded) -> None:
    @app.post(f"/{plural}", response_model=StudyDetail, status_code=201, dependencies=guarded,
              openapi_extra=_SPEC_BODY, summary=f"submit a {kind} spec", tags=[plural])
    async def submit(request: Request):
        body = await _body(request, settings.max_body)
        spec = _spec(body, request.headers.get("content-type", ""), kind)
        detail, created = await run_in_threadpool(studies.submit, spec, kind)
        return JSONResponse(StudyDetail(**detail).model_dump(mode="json"), status_code=201 if created else 200)

    @app.get(f"/{plural}", response_model=StudyList, dependencies=guarded, summary=f"list the {plural}",
             tags=[plural])
    async def listing():
        return await _answer(answers.listing, kind)

    @app.get(f"/{plural}/{{name}}", response_model=StudyDetail, dependencies=guarded,
             summary=f"one {kind}: state, trials, best value, MLflow parent run, table", tags=[plural])
    async def detail(name: str):
        return await _answer(answers.detail, name, kind)

    @app.get(f"/{plural}/{{name}}/trials", response_model=list[dict[str, Any]], dependencies=guarded,
             summary="one row per trial", tags=[plural])
    async def trials(name: str):
        return await _answer(answers.trials, name, kind)

    @app.post(f"/{plural}/{{name}}/cancel", response_model=StudyDetail, dependencies=guarded,
              summary="hand out no further trial (running ones finish)", tags=[plural])
    def cancel(name: str) -> dict:
        return studies.cancel(name, kind)
