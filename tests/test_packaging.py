"""The container files: structure checks (no Docker engine runs on these machines)."""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path

import yaml

from backend.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _entrypoint() -> list[str]:
    text = (ROOT / "Dockerfile").read_text()
    match = re.search(r"^ENTRYPOINT\s+(\[.*\])\s*$", text, re.MULTILINE)
    assert match, "the Dockerfile has no exec-form ENTRYPOINT"
    return list(json.loads(match.group(1)))


def test_image_entrypoint_is_stagelab_serve_of_this_package() -> None:
    assert _entrypoint() == ["stagelab", "serve"]
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["stagelab"] == "backend.cli:main"
    text = (ROOT / "Dockerfile").read_text()
    for folder in ("simulation", "hardware", "backend"):
        assert re.search(rf"^COPY {folder} ", text, re.MULTILINE), f"the image lacks {folder}/"
    assert "STAGELAB_DATA_DIR=/data" in text and "EXPOSE 8000" in text


def test_serve_verb_exists(capsys: object) -> None:
    try:
        main(["serve", "--help"])
    except SystemExit as e:
        assert e.code == 0


def test_compose_console_and_postgres_profile() -> None:
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    console = compose["services"]["console"]
    assert console["build"] == "."
    assert "127.0.0.1:8000:8000" in console["ports"]
    assert any(v.endswith(":/data") for v in console["volumes"])
    assert "profiles" not in console
    assert "STAGELAB_DATABASE_URL" in console["environment"]
    postgres = compose["services"]["postgres"]
    assert postgres["profiles"] == ["postgres"]
    assert postgres["environment"]["POSTGRES_DB"] == "stagelab"
    assert set(compose["volumes"]) >= {"stagelab-data", "postgres-data"}
    # the documented PostgreSQL URL matches the postgres service's credentials and name
    header = (ROOT / "docker-compose.yml").read_text()
    assert "postgresql+psycopg://stagelab:stagelab@postgres:5432/stagelab" in header


def test_compose_dask_profile() -> None:
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    services = compose["services"]
    scheduler, worker = services["dask-scheduler"], services["dask-worker"]
    assert scheduler["profiles"] == worker["profiles"] == ["dask"]
    # the console's image, so the workers can import simulation.sweep with the console's versions
    assert scheduler["image"] == worker["image"] == services["console"]["image"]
    assert scheduler["entrypoint"][:2] == ["dask", "scheduler"] and "8786" in scheduler["entrypoint"]
    assert worker["entrypoint"][:3] == ["dask", "worker", "tcp://dask-scheduler:8786"]
    assert worker["depends_on"] == ["dask-scheduler"]
    address = services["console"]["environment"]["STAGELAB_DASK_SCHEDULER"]
    assert address.endswith("tcp://dask-scheduler:8786}")
    from backend.settings import Settings

    assert Settings(dask_scheduler="tcp://dask-scheduler:8786").dask_scheduler == "tcp://dask-scheduler:8786"
    deps = " ".join(tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"])
    assert "distributed" in deps and "dask" in deps


def test_rig_files_are_package_data() -> None:
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    for package in ("backend", "hardware"):
        assert "rigs/*.toml" in data[package]
        assert list((ROOT / package / "rigs").glob("*.toml")), f"{package}/rigs has no rig files"
