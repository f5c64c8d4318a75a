"""Property-based fuzz of every route from the OpenAPI schema (schemathesis).

Every generated request -- JSON and binary bodies, path and query parameters, with and
without the token -- must be answered without a server error (5xx) and within a bound.
"""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, settings

schemathesis = pytest.importorskip("schemathesis")

from brdf.service.app import create_app  # noqa: E402
from brdf.service.catalog import Catalog  # noqa: E402
from brdf.service.deps import get_catalog  # noqa: E402
from brdf.service.settings import Settings  # noqa: E402

pytestmark = pytest.mark.timeout(300)

TOKEN = "fuzz-token"
# Checks left out, with the reason:
# - positive_data_acceptance: a spec is any JSON object to the schema, but only the model
#   layer knows each model's parameters, so schema-valid specs are rightly refused (422);
# - allow_header_conformance: Starlette answers 405 with the methods of the first route
#   on a path only (GET /v1/materials and POST /v1/materials are separate routes).
EXCLUDED = [schemathesis.checks.positive_data_acceptance, schemathesis.checks.allow_header_conformance]
MAX_RESPONSE_S = 10.0


def _app():
    catalog = Catalog([
        {"id": "white-lambert", "spec": {"model": "lambert", "albedo": 0.8}, "description": "white"},
        {"id": "grey", "spec": {"model": "lambert", "albedo": [0.1, 0.5, 0.3]}, "description": "grey"},
    ])
    app = create_app(Settings(builtin=False, api_token=TOKEN, max_batch=4096, max_upload_mb=1, max_json_mb=1))
    app.dependency_overrides[get_catalog] = lambda: catalog
    app.state.catalog = catalog
    return app


schema = schemathesis.openapi.from_asgi("/openapi.json", _app())


@schema.parametrize()
@settings(max_examples=25, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
def test_no_server_errors(case):
    headers = {"Authorization": f"Bearer {TOKEN}"} if case.method in ("POST", "DELETE") else None
    response = case.call_and_validate(headers=headers, timeout=MAX_RESPONSE_S, excluded_checks=EXCLUDED)
    assert response.status_code < 500, f"{case.method} {case.formatted_path}: {response.status_code} {response.text[:500]}"
    if response.status_code >= 400:
        assert "detail" in response.json()
