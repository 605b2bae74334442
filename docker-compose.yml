# `docker compose up` runs the console with simulated rigs on http://127.0.0.1:8000, keeping its records
# (SQLite, WAL) in the `stagelab-data` volume.
# PostgreSQL instead: `STAGELAB_DATABASE_URL=postgresql+psycopg://stagelab:stagelab@postgres:5432/stagelab \
#   docker compose --profile postgres up`
# A Dask cluster for sweeps beside the console (docs/sweeps.md): `docker compose --profile dask up --scale
#   dask-worker=4`; the console's sweeps on the dask executor then use it (STAGELAB_DASK_SCHEDULER), e.g.
#   `docker compose exec console stagelab sweep --executor dask - < sweep.json`
services:
  console:
    build: .
    image: stagelab:latest
    ports:
      - "127.0.0.1:8000:8000"
    environment:
      STAGELAB_TOKEN: ${STAGELAB_TOKEN:-}
      STAGELAB_DATABASE_URL: ${STAGELAB_DATABASE_URL:-}
      STAGELAB_ALLOWED_ORIGINS: '["http://127.0.0.1:8000", "http://localhost:8000"]'
      STAGELAB_DASK_SCHEDULER: ${STAGELAB_DASK_SCHEDULER:-tcp://dask-scheduler:8786}
    volumes:
      - stagelab-data:/data
    restart: unless-stopped

  postgres:
    profiles: ["postgres"]
    image: postgres:16
    environment:
      POSTGRES_USER: stagelab
      POSTGRES_PASSWORD: stagelab
      POSTGRES_DB: stagelab
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U stagelab"]
      interval: 5s
      retries: 10

  # the scheduler and the workers run the console's image: the workers import simulation.sweep, and
  # Dask wants the same versions of Python, dask and distributed on every node
  dask-scheduler:
    profiles: ["dask"]
    image: stagelab:latest
    entrypoint: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786", "--no-dashboard"]
    expose:
      - "8786"

  dask-worker:
    profiles: ["dask"]
    image: stagelab:latest
    # one single-threaded worker per container (scale the service), restarted by Docker rather than by a
    # nanny, whose MALLOC_TRIM_THRESHOLD_ slows the scenarios' allocations (docs/sweeps.md)
    entrypoint: ["dask", "worker", "tcp://dask-scheduler:8786", "--nthreads", "1", "--no-nanny", "--no-dashboard"]
    environment:
      OPENBLAS_NUM_THREADS: "1"
    depends_on:
      - dask-scheduler
    restart: unless-stopped

volumes:
  stagelab-data:
  postgres-data:
