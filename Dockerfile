# The stagelab console: the rig service and its front panel on port 8000.
# Stage 1 builds the panel (Vite writes it into backend/panel); stage 2 installs the package with it.
FROM node:20-slim AS panel
WORKDIR /src/frontend
COPY frontend/package.json frontend/package-lock.json ./
RUN npm ci --no-audit --no-fund
COPY frontend ./
RUN npm run build

FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY simulation ./simulation
COPY hardware ./hardware
COPY backend ./backend
COPY --from=panel /src/backend/panel ./backend/panel
RUN pip install --no-cache-dir ".[postgres]"
ENV STAGELAB_DATA_DIR=/data \
    STAGELAB_HOST=0.0.0.0 \
    STAGELAB_PORT=8000
VOLUME ["/data"]
EXPOSE 8000
ENTRYPOINT ["stagelab", "serve"]
