"""Packaging: the wheel carries the front panel and serves it from outside the checkout; the container
files' structure (no Docker engine runs on these machines)."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import time
import tomllib
import venv
from pathlib import Path

import httpx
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


def test_image_builds_the_panel_in_a_node_stage_and_installs_it_with_the_package() -> None:
    text = (ROOT / "Dockerfile").read_text()
    stages = re.split(r"^FROM ", text, flags=re.MULTILINE)[1:]
    assert len(stages) == 2, "expected a Node stage for the panel and the Python stage"
    node, python = stages
    assert re.match(r"node:20\S* AS panel\b", node)
    assert "npm ci" in node and "npm run build" in node
    # Vite writes the panel into the backend package (frontend/vite.config.ts), where the image takes it
    assert '"../backend/panel"' in (ROOT / "frontend" / "vite.config.ts").read_text()
    copy = re.search(r"^COPY --from=panel (\S+) (\S+)$", python, re.MULTILINE)
    assert copy and copy.groups() == ("/src/backend/panel", "./backend/panel")
    assert python.index("COPY --from=panel") < python.index("RUN pip install"), "installed before the copy"
    ignored = (ROOT / ".dockerignore").read_text().split()
    assert {".venv", "**/node_modules", "backend/panel", ".git"} <= set(ignored)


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


def _serving_url(process: subprocess.Popen[str], deadline: float) -> str:
    """The URL ``stagelab serve --port 0`` prints on stderr once it listens."""
    assert process.stderr is not None
    for line in process.stderr:
        if match := re.search(r"serving on (http://\S+)", line):
            return match.group(1)
        assert time.monotonic() < deadline, "stagelab serve did not report its address in time"
    raise AssertionError(f"stagelab serve exited with {process.wait()} before listening")


def test_wheel_installed_outside_the_checkout_serves_the_panel(tmp_path: Path) -> None:
    """Build the wheel from the sources, install it into a fresh virtual environment, and start
    ``stagelab serve`` from there: ``/`` is the built panel, read from the installed package.

    The fresh environment gets this one's third-party packages through a ``.pth`` path entry (pip would
    otherwise download numpy, scipy and numba again); paths of a ``.pth`` are appended after the
    environment's own site-packages and their own ``.pth`` files are not run, so this checkout's editable
    install is not active there and ``backend`` is the wheel's.
    """
    built = ROOT / "backend" / "panel" / "index.html"
    assert built.is_file(), "the panel is not built: `make frontend` (which `make unit` runs first)"
    source = tmp_path / "source"
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, source / name)
    for package in ("simulation", "hardware", "backend"):
        shutil.copytree(ROOT / package, source / package, ignore=shutil.ignore_patterns("__pycache__"))
    wheels = tmp_path / "wheels"
    pip = [sys.executable, "-m", "pip", "-q", "--disable-pip-version-check"]
    subprocess.run([*pip, "wheel", "--no-deps", "-w", str(wheels), str(source)], check=True, cwd=tmp_path)
    (wheel,) = wheels.glob("stagelab-*.whl")

    env_dir = tmp_path / "env"
    venv.create(env_dir, with_pip=False)
    python = env_dir / "bin" / "python"
    subprocess.run([*pip, "--python", str(python), "install", "--no-deps", str(wheel)], check=True)
    site = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    (Path(site) / "stagelab-test-dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    where = subprocess.run(
        [str(python), "-c", "import backend.app as a; print(a.PANEL)"],
        check=True,
        capture_output=True,
        text=True,
        cwd=tmp_path,
    ).stdout.strip()
    assert Path(where).is_relative_to(env_dir), where

    env = {k: v for k, v in os.environ.items() if not k.startswith(("STAGELAB_", "PYTHON"))}
    env |= {"STAGELAB_TOKEN": "packaging-test", "STAGELAB_DATA_DIR": str(tmp_path / "data")}
    env |= {"STAGELAB_SCENE": "false"}
    server = subprocess.Popen(
        [str(env_dir / "bin" / "stagelab"), "serve", "--port", "0"],
        cwd=tmp_path,
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        url = _serving_url(server, time.monotonic() + 120)
        page = httpx.get(f"{url}/", timeout=30)
        assert page.status_code == 200 and "stagelab front panel" in page.text
        assets = re.findall(r'(?:src|href)="(/assets/[^"]+)"', page.text)
        assert assets, page.text
        for asset in assets:
            assert httpx.get(f"{url}{asset}", timeout=30).status_code == 200, asset
    finally:
        server.terminate()
        try:
            server.wait(30)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()
        assert server.stderr is not None
        server.stderr.close()
