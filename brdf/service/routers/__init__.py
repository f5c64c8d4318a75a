"""One APIRouter per area of the API; :func:`brdf.service.app.create_app` includes them all."""
