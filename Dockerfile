# The BRDF service: `docker build -t brdf-service .` then
# `docker run -p 8000:8000 -e BRDF_API_TOKEN=... brdf-service`.
FROM python:3.11-slim

# compiled (numba) kernels are cached where the non-root user may write
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    BRDF_DATA_DIR=/var/lib/brdf \
    NUMBA_CACHE_DIR=/tmp/numba-cache

WORKDIR /opt/brdf
COPY pyproject.toml README.md ./
COPY brdf ./brdf

# the project without the `train` extra (no torch); a non-root user owns only the data dir
RUN pip install --no-cache-dir . \
    && groupadd --system --gid 10001 brdf \
    && useradd --system --uid 10001 --gid 10001 --home-dir /var/lib/brdf --create-home brdf

USER 10001:10001
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
    CMD ["python", "-c", "import os, sys, urllib.request; port = os.environ.get('BRDF_PORT', '8000'); sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:' + port + '/healthz', timeout=4).status == 200 else 1)"]
CMD ["brdf", "serve", "--host", "0.0.0.0"]
