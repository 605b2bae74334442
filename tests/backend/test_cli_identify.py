"""``stagelab identify FILE|-``: the JSON contract and its errors, through a real process."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
REQUEST: dict[str, Any] = {
    "plant": {"model": "friction_oscillator", "params": {"omega_n": 130.0, "zeta": 0.05, "coulomb": 0.0}},
    "controller": {"name": "mrc", "params": {"k_mp": 1.0}},
    "sample_rate": 1000.0,
    "sensor": {"noise_std": 1e-6, "seed": 1},
    "excitation": {
        "kind": "prbs",
        "f_min": 1.0,
        "f_max": 200.0,
        "amplitude": 1e-3,
        "duration": 30.0,
        "injection": "plant_input",
    },
    "fit": {"modes": 1},
}


def identify(payload: str, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "backend.cli", "identify", *(args or ("-",))],
        input=payload,
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=600,
        check=False,
    )


def numbers(values: list[Any]) -> bool:
    return all(v is None or (isinstance(v, float | int) and math.isfinite(v)) for v in values)


def test_identify_prints_the_contract(tmp_path: Path) -> None:
    path = tmp_path / "request.json"
    path.write_text(json.dumps(REQUEST))
    done = identify("", str(path))
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)  # strict JSON: no NaN or Infinity tokens
    n = len(out["frequencies"])
    assert (
        n == 200
        and out["frequencies"][0] == pytest.approx(1.0)
        and out["frequencies"][-1] == pytest.approx(200.0)
    )
    for key in ("plant", "closed_loop"):
        assert len(out[key]["magnitude_db"]) == n and len(out[key]["phase_deg"]) == n
        assert numbers(out[key]["magnitude_db"]) and numbers(out[key]["phase_deg"])
    assert len(out["coherence"]) == n and all(0.0 <= c <= 1.0 for c in out["coherence"])
    fit = out["fit"]
    assert fit["of"] == "plant"  # the default for a plant-input excitation
    assert set(fit) >= {"dc_gain", "delay", "modes"}
    (mode,) = fit["modes"]
    assert mode["omega_n"] == pytest.approx(130.0, rel=0.005) and mode["zeta"] == pytest.approx(0.05, rel=0.1)
    assert fit["dc_gain"] == pytest.approx(1.0, rel=0.01)
    assert set(out["margins"]) == {"gain_margin_db", "phase_margin_deg", "crossover_hz", "modulus_margin"}
    assert numbers(list(out["margins"].values()))
    assert out["units"]["frequencies"] == "Hz" and out["units"]["omega_n"] == "rad/s"


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"excitation": {**REQUEST["excitation"], "kind": "square"}}, "excitation.kind"),
        ({"excitation": {**REQUEST["excitation"], "f_max": 900.0}}, "excitation.f_max"),  # Nyquist: 500 Hz
        ({"excitation": {**REQUEST["excitation"], "f_max": 0.5}}, "excitation.f_max"),  # below f_min
        ({"excitation": {**REQUEST["excitation"], "amplitude": -1.0}}, "excitation.amplitude"),
        ({"fit": {"modes": 0}}, "fit.modes"),
        ({"fit": {"parameters": ["zeta", "mass"]}}, "fit.parameters.1"),  # not a parameter of the plant
        ({"fit": {"parameters": ["zeta", "zeta"]}}, "fit.parameters"),
        ({"fit": {"parameters": ["zeta"], "start": {"omega_n": 1.0}}}, "fit.start.omega_n"),
        ({"controller": {"name": "pi", "params": {}}}, "controller.name"),
        ({"plant": {"model": "dual_solenoid", "params": {}}, "controller": {"name": "balance", "params": {}},
          "sample_rate": 10000.0, "excitation": {**REQUEST["excitation"], "amplitude": 6.0}},
         "excitation.amplitude"),  # u1 = Bal - 6 V < 0 V
    ],
)  # fmt: skip
def test_bad_input_exits_2_naming_the_field(change: dict[str, Any], field: str) -> None:
    done = identify(json.dumps(REQUEST | change))
    assert done.returncode == 2, done.stderr
    assert done.stderr.startswith(f"error: {field}")
    assert "Traceback" not in done.stderr and done.stdout == ""


def test_unreadable_input_exits_2() -> None:
    done = identify("{not json")
    assert done.returncode == 2 and done.stderr.startswith("error: input")
