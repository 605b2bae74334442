"""``stagelab simulate -`` of the hybrid stage: a two-axis answer and field errors, through a real process."""

from __future__ import annotations

import json
from typing import Any

from tests.backend.helpers import stagelab

SCENARIO: dict[str, Any] = {
    "plant": {"model": "hybrid_xy", "params": {}},
    "controller": {"name": "split", "params": {}},
    "trajectory": {"kind": "move", "end": [2e-6, -1e-6]},
    "duration": 0.03,
}


def test_a_hybrid_scenario_answers_per_axis() -> None:
    done = stagelab("simulate", SCENARIO)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["plant"] == "hybrid_xy" and out["controller"] == "split" and out["reference"] == "move"
    assert out["samples"] == 300 and len(out["traces"]["position_y"]) == 300
    assert out["traces"]["setpoint_x"][-1] == 2e-6 and out["traces"]["setpoint_y"][-1] == -1e-6
    assert abs(out["traces"]["position_y"][-1] + 1e-6) < 50e-9  # a 2 um move is the fine stage's alone
    assert set(out["metrics"]) >= {"x", "y", "rms_error", "peak_error", "fine_at_rest", "retries"}


def test_bad_input_exits_2_naming_the_field() -> None:
    done = stagelab(
        "simulate", {**SCENARIO, "trajectory": {"kind": "raster", "width": 1e-5, "height": 0.0, "lines": 2}}
    )
    assert done.returncode == 2
    assert done.stderr.startswith("error: trajectory.line_rate: "), done.stderr
    assert "Traceback" not in done.stderr
