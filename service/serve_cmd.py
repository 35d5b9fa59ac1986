"""``nashlab serve``: the HTTP API (submit and follow sweeps and comparisons; docs at /docs).

It listens on 127.0.0.1 unless told otherwise; any other address needs a bearer token (``--token-file`` or
``$NASHLAB_API_TOKEN``), which every request but ``/health`` and the docs must then carry. All state lives in
the stores (``--storage``, ``--tracking-uri``): a restarted API loses nothing.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from service.net import loopback

log = logging.getLogger(__name__)

TOKEN_ENV = "NASHLAB_API_TOKEN"
#: a token shorter than this is refused (a guessable token is no protection)
MIN_TOKEN = 16


def read_token(token_file: str | None) -> str | None:
    """The bearer token: ``--token-file`` (its first line), else ``$NASHLAB_API_TOKEN``, else None."""
    if token_file:
        try:
            token = Path(token_file).read_text().strip()
        except OSError as exc:
            raise ValueError(f"--token-file: cannot read {token_file} ({exc.strerror or exc})") from None
        where = "--token-file"
    else:
        token = os.environ.get(TOKEN_ENV, "").strip()
        where = f"${TOKEN_ENV}"
        if not token:
            return None
    if len(token) < MIN_TOKEN or any(c.isspace() for c in token):
        raise ValueError(f"{where}: the token must be at least {MIN_TOKEN} characters without spaces; make one with "
                         f"python -c 'import secrets; print(secrets.token_urlsafe(32))'")
    return token


def settings_of(args):
    from configs.workdir import resolve_tracking_uri, resolve_workdir
    from service.api import Settings
    from service.api_views import Limits
    from sweeps.runner import Stores
    from sweeps.study import default_storage

    token = read_token(args.token_file)
    if token is None and not loopback(args.host):
        raise ValueError(f"--host: {args.host} is reachable from other machines; give a bearer token with "
                         f"--token-file FILE or ${TOKEN_ENV} (or listen on 127.0.0.1)")
    if not 0 < args.port < 65536:
        raise ValueError(f"--port: {args.port}; give 1 to 65535")
    if not args.status_max_age >= 0:
        raise ValueError(f"--status-max-age: {args.status_max_age}; give 0 or more seconds (0: every status request "
                         f"reads the stores)")
    workdir = resolve_workdir(args.workdir)
    stores = Stores(workdir, args.storage or default_storage(workdir), resolve_tracking_uri(args.tracking_uri, workdir),
                    args.experiment, args.grace_period)
    return Settings(stores=stores, token=token, limits=Limits(max_trials=args.max_trials),
                    monitor_seconds=args.monitor_seconds, jobs=args.jobs, status_max_age=args.status_max_age)


def monitor_only(settings) -> int:
    """The monitor in the foreground, without HTTP (a container with torch beside a slim API container)."""
    from service.api_jobs import Monitor
    from service.api_views import Studies

    if settings.monitor_seconds <= 0:
        raise ValueError("--monitor-seconds: --monitor-only needs a positive interval")
    log.info("nashlab monitor: preparing, finishing and reaping studies every %g s", settings.monitor_seconds)
    monitor = Monitor(Studies(settings.stores, settings.limits), settings.monitor_seconds, settings.jobs)
    try:
        monitor.run()
    except KeyboardInterrupt:
        monitor.stop()
    return 0


def run(args) -> int:
    import uvicorn

    from service.api import create_app
    from sweeps.study import mask

    settings = settings_of(args)
    if args.monitor_only:
        return monitor_only(settings)
    app = create_app(settings)  # opens the storage now: a wrong --storage is refused before listening
    log.info("nashlab API on http://%s:%d (storage %s, tracking %s, token %s)", args.host, args.port,
             mask(settings.stores.storage_url), mask(settings.stores.tracking_uri),
             "required" if settings.token else "not required")
    uvicorn.run(app, host=args.host, port=args.port, log_level=args.log_level.lower(), access_log=True)
    return 0


def add_parser(sub) -> None:
    from service.sweep_cmd import add_store_arguments

    p = sub.add_parser("serve", help="the HTTP API: submit and follow sweeps and comparisons",
                       description=__doc__.splitlines()[0])
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1; any other needs a "
                                                       "token)")
    p.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    add_store_arguments(p)
    p.add_argument("--token-file", help=f"file holding the bearer token (default ${TOKEN_ENV})")
    p.add_argument("--max-trials", type=int, default=500, help="most trials (cells) one spec may ask for")
    p.add_argument("--monitor-seconds", type=float, default=5.0,
                   help="seconds between preparing/finishing/reaping rounds (0: off, e.g. when nashlab "
                        "sweep/compare launch the studies)")
    p.add_argument("--monitor-only", action="store_true",
                   help="run only the monitor (no HTTP): where the API runs from an image without torch, the "
                        "monitor's finishing job (Table I) needs one with it")
    p.add_argument("--jobs", type=int, default=1,
                   help="processes solving ground truth when preparing a study (as generate --jobs; the trials "
                        "run in nashlab worker processes)")
    p.add_argument("--status-max-age", type=float, default=1.0,
                   help="seconds one read of a study answers status requests (default 1; 0: every request reads "
                        "the stores)")
    p.set_defaults(func=run)
