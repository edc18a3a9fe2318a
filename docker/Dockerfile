# The EBM service: `ebm serve` with one embedded worker, the SQLite database on the volume /data.
# Build from the repository root:  docker build -f docker/Dockerfile -t ebm .
# (Not built in CI; see docker/README.md.)
FROM python:3.11-slim
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 EBM_DATA_DIR=/data MPLBACKEND=Agg
WORKDIR /app
COPY pyproject.toml README.md alembic.ini ./
COPY ebm ./ebm
COPY service ./service
COPY migrations ./migrations
RUN pip install --no-cache-dir . && useradd --create-home ebm && mkdir -p /data && chown ebm /data
USER ebm
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s CMD python -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health')"
CMD ["ebm", "serve", "--host", "0.0.0.0", "--port", "8000"]
