"""``stagelab linearize -`` of the hybrid stage: per-axis answers and field errors, through a real process."""

from __future__ import annotations

import json
from typing import Any

from tests.backend.helpers import stagelab

REQUEST: dict[str, Any] = {
    "plant": {"model": "hybrid_xy", "params": {}},
    "coarse": {"name": "balance", "params": {}},
    "fine": {"name": "pi", "params": {}},
}


def test_the_hybrid_stage_is_linearized_per_axis() -> None:
    done = stagelab("linearize", REQUEST)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["plant"] == "hybrid_xy" and set(out["axes"]) == {"coarse_x", "coarse_y", "fine_x", "fine_y"}
    for axis, answer in out["axes"].items():
        assert answer["output"] == axis and answer["sample_rate"] == 10_000.0
        assert answer["plant"] == ("dual_solenoid" if axis.startswith("coarse") else "piezo_cruciform")
        assert answer["poles"] and answer["units"]["poles"] == "rad/s"
    # the thesis's (5.4) with its zeta_2 = 0.0339 under the PI sampled at 10 kHz: the hold's delay takes
    # more damping than the mode has, and the analysis says so
    assert out["axes"]["fine_x"]["stable"] and not out["axes"]["fine_x"]["discrete_stable"]
    assert out["axes"]["coarse_x"]["discrete_stable"]


def test_bad_input_exits_2_naming_the_field() -> None:
    done = stagelab("linearize", {**REQUEST, "fine": {"name": "mrzvb", "params": {}}})
    assert done.returncode == 2
    assert done.stderr.startswith("error: fine.name: unknown controller 'mrzvb' for piezo_cruciform")
    assert "Traceback" not in done.stderr
