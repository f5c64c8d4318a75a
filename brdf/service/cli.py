"""Console entry point ``brdf``: the tabulate commands plus ``serve``.

``brdf serve [--host H] [--port P] [--catalog FILE] [--scene FILE] [--workers N]``: flags
override the ``BRDF_*`` environment (see :mod:`brdf.service.settings`); the settings are passed
to every worker process through that environment.

Each worker runs with uvicorn's ``limit_concurrency`` (``BRDF_MAX_CONNECTIONS``; 503 beyond)
and a keep-alive timeout of :data:`KEEP_ALIVE_S` (see :func:`uvicorn_limits`).

``--workers N`` is uvicorn's documented multi-worker mode: uvicorn binds the socket once,
starts N worker processes that accept from it, and restarts a worker that dies. Which worker
takes a new connection is the kernel's choice (whichever wakes first), so a client with a few
connections may find two of them in one worker; spreading load evenly over machines or
processes is the load balancer's job. The workers share created materials and uploads through
one data folder and their metrics through prometheus_client's multiprocess folder, both
private to the server start unless configured, and removed at exit.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile

from brdf.tabulate import cli as table_cli

#: seconds uvicorn waits for a worker to answer its health check before restarting it:
#: compiling a large kernel holds the GIL for seconds on a busy machine, and uvicorn's
#: default of 5 s restarted workers that were preparing their start-up scene
WORKER_HEALTHCHECK_S = 60
#: seconds an idle keep-alive connection stays open after its last answer (uvicorn's
#: ``timeout_keep_alive``): long enough for a client's next request in a batch loop, short
#: enough that idle clients do not hold connection slots
KEEP_ALIVE_S = 5


def uvicorn_limits(settings) -> dict:
    """uvicorn's documented per-worker limits for ``settings``.

    ``limit_concurrency``: uvicorn answers 503 to a request that finds this many connections
    open (its own included) or requests running in its worker; one more than
    ``BRDF_MAX_CONNECTIONS``, so that that many connections are served at once. uvicorn counts
    every open connection, also one that has sent nothing yet.
    """
    return {"limit_concurrency": settings.max_connections + 1, "timeout_keep_alive": KEEP_ALIVE_S}


def _serve(args) -> int:
    from . import metrics

    overrides = {k: v for k, v in (("host", args.host), ("port", args.port), ("catalog", args.catalog),
                                   ("scene", args.scene), ("workers", args.workers)) if v is not None}
    if args.no_builtin:
        overrides["builtin"] = False
    with metrics.multiprocess_folder():  # before the app (and prometheus_client) loads
        return _run(overrides)


def _run(overrides: dict) -> int:
    import uvicorn
    from pydantic import ValidationError

    from .app import create_app
    from .catalog import CatalogFileError
    from .settings import Settings

    scratch = None
    try:
        settings = Settings(**overrides)
        if settings.workers > 1 and not settings.data_dir:
            # workers share created materials and uploads through one folder (removed at exit)
            scratch = tempfile.mkdtemp(prefix="brdf-data-")
            settings = settings.model_copy(update={"data_dir": scratch})
        create_app(settings)  # check the catalog and scene files before starting workers
    except ValidationError as e:
        raise table_cli.UsageError("; ".join(f"{'.'.join(map(str, x['loc']))}: {x['msg']}" for x in e.errors()))
    except CatalogFileError as e:
        raise table_cli.UsageError(str(e))
    os.environ.update(settings.env())
    try:
        # uvicorn's own worker processes share its listening socket (see the module docstring)
        uvicorn.run("brdf.service.app:create_app", factory=True, host=settings.host, port=settings.port,
                    workers=settings.workers, timeout_worker_healthcheck=WORKER_HEALTHCHECK_S,
                    **uvicorn_limits(settings),
                    log_level=settings.log_level, access_log=False, log_config=log_config(settings.log_level))
    finally:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)
    return 0


def log_config(level: str = "info") -> dict:
    """uvicorn's logging configuration with the service's own logger (``service``) beside
    uvicorn's: the same handler, at the server's log level."""
    import copy

    from uvicorn.config import LOGGING_CONFIG

    config = copy.deepcopy(LOGGING_CONFIG)
    config["loggers"]["brdf.service"] = {"handlers": ["default"], "level": level.upper(), "propagate": False}
    return config


def catalog_resolver(material_id: str) -> dict | None:
    """The built-in catalog's spec for ``material_id`` (``copper-phong``, ``gold``), so that
    the tabulate commands (bake, fit, render, ...) take catalog ids as SOURCE. Ids the
    tabulate layer knows itself (the shipped neural fits' short names, ``chrome``) keep their
    meaning there."""
    if table_cli.builtin_resolver(material_id) is not None:
        return None
    from .catalog.entries import builtin_entries

    for entry in builtin_entries():
        if entry["id"] == material_id:
            return entry["spec"]
    return None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="brdf", description="BRDF tabulation and sampling service")
    sub = parser.add_subparsers(dest="command", required=True)
    table_cli.add_commands(sub, resolver=catalog_resolver)
    serve = sub.add_parser("serve", help="run the HTTP service",
                           description="Run the HTTP service. Unset flags come from BRDF_* variables.")
    serve.add_argument("--host", help="address to listen on (BRDF_HOST, default 127.0.0.1)")
    serve.add_argument("--port", type=int, help="port (BRDF_PORT, default 8000)")
    serve.add_argument("--catalog", metavar="FILE",
                       help="catalog file (JSON or TOML) extending the built-in one; an entry with a "
                            "built-in id replaces it (BRDF_CATALOG)")
    serve.add_argument("--no-builtin", action="store_true",
                       help="leave out the built-in catalog, so --catalog replaces it (BRDF_BUILTIN=false)")
    serve.add_argument("--scene", metavar="FILE",
                       help="scene file (JSON or TOML, as POST /v1/scenes) prepared at start-up (BRDF_SCENE)")
    serve.add_argument("--workers", type=int, help="worker processes (BRDF_WORKERS, default 1)")
    serve.set_defaults(func=_serve)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except table_cli.UsageError as e:
        print(f"brdf: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
