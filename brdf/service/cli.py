"""Console entry point ``brdf``: the tabulate commands plus ``serve``.

``brdf serve [--host H] [--port P] [--catalog FILE] [--scene FILE] [--workers N]``: flags
override the ``BRDF_*`` environment (see :mod:`brdf.service.settings`); the settings are passed
to every worker process through that environment.

The HTTP server is granian (a Rust HTTP/1.1 server, hyper underneath) through its documented
Python API, ASGI interface with lifespan (see :func:`granian_options`). Its per-worker limits:

* a request head (request line and headers) is at most :data:`HEAD_MAX_BYTES`; a longer one is
  answered ``431 Request Header Fields Too Large``;
* a request head must arrive whole within ``BRDF_HEAD_TIMEOUT_S`` of the connection being
  ready for it, else the connection is closed (a slowly trickled head holds nothing for long);
* pipelined requests are read only as fast as they are answered (a client that sends without
  reading its answers is paused by TCP, not buffered);
* granian's ``backpressure`` is ``BRDF_MAX_CONNECTIONS``: a worker serves that many
  connections at once and stops accepting beyond them, so a further connection waits in the
  listening socket's backlog until one closes (it is queued, not answered 503).

``--workers N`` is granian's multi-worker mode: the main process binds the socket once and
starts N worker processes (spawned, each importing the app anew) that accept from it; a
worker that dies is started again (``respawn_failed_workers``). Which worker takes a new
connection is the kernel's choice, so a client with a few connections may find two of them
in one worker; spreading load evenly over machines or processes is the load balancer's job.
The workers share created materials and uploads through one data folder and their metrics
through prometheus_client's multiprocess folder, both private to the server start unless
configured, and removed at exit.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import shutil
import sys
import tempfile

from brdf.tabulate import cli as table_cli

#: largest request head (request line and headers) in bytes: granian's HTTP/1 buffer, beyond
#: which it answers 431; ample for any client of this API, small enough that a hostile head
#: costs a worker little
HEAD_MAX_BYTES = 48 * 1024


def granian_options(settings) -> dict:
    """granian's documented server options for ``settings`` (keyword arguments of
    ``granian.Granian`` besides the target).

    ``backpressure`` bounds the connections one worker serves at once (see the module
    docstring); ``http1_settings`` bounds the request head's size and the time it may take;
    keep-alive stays on. The Rust runtime is single-threaded (``runtime_mode`` ``st``): one
    I/O thread per worker beside the event loop, so that on a small machine the workers'
    I/O threads do not take cores from the models' threads.
    """
    from granian.constants import HTTPModes, Interfaces, RuntimeModes
    from granian.http import HTTP1Settings
    from granian.log import LogLevels

    return {
        "address": settings.host, "port": settings.port, "interface": Interfaces.ASGI, "factory": True,
        "workers": settings.workers, "http": HTTPModes.http1, "websockets": False,
        "backpressure": settings.max_connections, "respawn_failed_workers": True,
        "runtime_mode": RuntimeModes.st,
        "http1_settings": HTTP1Settings(header_read_timeout=int(settings.head_timeout_s * 1000),
                                        keep_alive=True, max_buffer_size=HEAD_MAX_BYTES),
        "log_level": LogLevels(settings.log_level), "log_access": False,
        "log_dictconfig": log_config(settings.log_level),
    }


def _serve(args) -> int:
    from . import metrics

    overrides = {k: v for k, v in (("host", args.host), ("port", args.port), ("catalog", args.catalog),
                                   ("scene", args.scene), ("workers", args.workers)) if v is not None}
    if args.no_builtin:
        overrides["builtin"] = False
    with metrics.multiprocess_folder():  # before the app (and prometheus_client) loads
        return _run(overrides)


def _run(overrides: dict) -> int:
    from granian import Granian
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
    # granian starts its workers by multiprocessing's start method: spawned, each worker is a
    # fresh interpreter that reads the settings from the environment and builds its own app,
    # rather than a fork of this process (which has built an app and may hold threads)
    multiprocessing.set_start_method("spawn", force=True)
    try:
        # granian's worker processes share its listening socket (see the module docstring)
        Granian("brdf.service.app:create_app", **granian_options(settings)).serve()
    finally:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)
    return 0


def log_config(level: str = "info") -> dict:
    """granian's ``log_dictconfig``: its own loggers and the service's (``brdf.service``),
    all to stderr, at the server's log level (granian's default handlers write to stdout)."""
    fmt = {"()": "logging.Formatter", "fmt": "%(levelname)s: %(message)s"}
    handler = {"formatter": "default", "class": "logging.StreamHandler", "stream": "ext://sys.stderr"}
    return {
        "version": 1, "disable_existing_loggers": False,
        "formatters": {"default": fmt},
        "handlers": {"default": handler},
        "loggers": {name: {"handlers": ["default"], "level": level.upper(), "propagate": False}
                    for name in ("_granian", "granian.access", "brdf.service")},
    }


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


def service_rates(*args, **kwargs) -> None:
    """``brdf tradeoff --service``: :func:`brdf.service.rates.measure_service` (imported when used)."""
    from .rates import measure_service

    measure_service(*args, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="brdf", description="BRDF tabulation and sampling service")
    sub = parser.add_subparsers(dest="command", required=True)
    table_cli.add_commands(sub, resolver=catalog_resolver)
    from brdf.tabulate import ladder

    ladder.register_service_rates(service_rates)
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
