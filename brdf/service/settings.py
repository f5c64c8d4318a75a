"""Service settings, read from the environment (prefix ``BRDF_``) by pydantic-settings.

``brdf serve`` flags override the environment; the worker processes of a multi-worker
server read the same variables, so every worker is configured alike.

====================  =========================================================  ==========
variable              meaning                                                    default
====================  =========================================================  ==========
BRDF_HOST             address to listen on                                       127.0.0.1
BRDF_PORT             port                                                       8000
BRDF_WORKERS          worker processes (they share nothing but files)            1
BRDF_THREADS          model calls running at once in one worker (thread pool)    8
BRDF_CATALOG          catalog file (JSON or TOML) extending / overriding the     none
                      built-in catalog (same id replaces the built-in entry)
BRDF_BUILTIN          include the built-in catalog                               true
BRDF_SCENE            scene file prepared at start-up (see ``POST /v1/scenes``)  none
BRDF_API_TOKEN        bearer token for writes; writes are refused without one    none
BRDF_MAX_BATCH        most rows in one eval/pdf/sample request                   4194304
BRDF_MAX_JSON_MB      largest JSON request body, MiB                             64
BRDF_MAX_UPLOAD_MB    largest material upload, MiB                               64
BRDF_CACHE_MB         memory budget of loaded materials (LRU eviction), MiB      2048
BRDF_DATA_DIR         shared folder of created materials and uploaded files      a temp dir
                      (server-chosen names); workers and replicas using the
                      same folder see the same created materials
BRDF_DATA_MAX_MB      most bytes of uploaded files in the data folder, MiB       4096
BRDF_MAX_ANSWER_MB    largest answer (rows x columns x 4 bytes), MiB             256
BRDF_MAX_JSON_ROWS    most rows in one JSON query or answer                      65536
BRDF_BODY_BUDGET_MB   request body bytes in flight in one worker, MiB            512
                      (503 with Retry-After beyond it)
BRDF_BODY_TIMEOUT_S   seconds a request body may stall before the connection is  30
                      closed
BRDF_MAX_QUEUED       queries waiting for a thread in one worker (503 beyond)    64
BRDF_MAX_CONNECTIONS  connections served at once by one worker (granian's         1024
                      backpressure; further ones wait in the socket backlog)
BRDF_HEAD_TIMEOUT_S   seconds a request head (request line and headers) may take  10
                      to arrive whole before the connection is closed
BRDF_LOG_LEVEL        log level of the server and the service (critical, error,  info
                      warning, info, debug)
====================  =========================================================  ==========
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="BRDF_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    workers: int = Field(1, ge=1, le=256)
    threads: int = Field(8, ge=1, le=256)
    catalog: str | None = None
    builtin: bool = True
    scene: str | None = None
    api_token: str | None = None
    max_batch: int = Field(4_194_304, ge=1)
    max_json_mb: float = Field(64.0, gt=0)
    max_upload_mb: float = Field(64.0, gt=0)
    cache_mb: float = Field(2048.0, gt=0)
    data_dir: str | None = None
    data_max_mb: float = Field(4096.0, gt=0)
    max_answer_mb: float = Field(256.0, gt=0)
    max_json_rows: int = Field(65_536, ge=1)
    body_budget_mb: float = Field(512.0, gt=0)
    body_timeout_s: float = Field(30.0, gt=0)
    max_queued: int = Field(64, ge=0)
    max_connections: int = Field(1024, ge=1)
    head_timeout_s: float = Field(10.0, ge=0.001)
    log_level: Literal["critical", "error", "warning", "info", "debug"] = "info"

    @field_validator("log_level", mode="before")
    @classmethod
    def _lower(cls, value):
        return value.lower() if isinstance(value, str) else value

    def env(self) -> dict[str, str]:
        """These settings as ``BRDF_*`` environment variables (for worker processes)."""
        out = {}
        for name, value in self.model_dump().items():
            if value is None:
                continue
            out[f"BRDF_{name.upper()}"] = str(value).lower() if isinstance(value, bool) else str(value)
        return out
