"""The measured model becomes the rig's design model (issue 12: measure -> fit -> design -> verify), on a
real server: a piezo rig whose model is the thesis's (5.4) while the stage it simulates has drifted away
from it (a disturbance: what the model does not know). An identification measures the stage, its
measured model is previewed and applied (``PUT /api/rigs/{id}/model``), the MRZV's reference model
follows the measured modes, undo returns to the old model; refusals while held, tripped and when the
redesign is unstable at the rig's rate. The predicted loop of the identification with a filter stage:
a notch changes the predicted loop gain at its frequency by its depth. And the balance-controlled
solenoid, whose friction drifted from its model's: F_c fitted in the time domain from a live chirp
(replayed in its closed loop: the solenoid is unstable on its own), then its design model."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from backend.client import ApiError, StagelabClient
from tests.backend.conftest import RunningServer
from tests.backend.helpers import wait_for

MODEL = {"zeta_2": 0.05, "gain_1": 0.7692, "gain_2": 0.2309}  # piezo-x's: (5.4) as the experiments imply
TRUTH = {"omega_1": 3600.0, "zeta_1": 0.07, "omega_2": 9800.0, "zeta_2": 0.06, "gain_1": 0.85, "gain_2": 0.25}
NOMINAL_DC = MODEL["gain_1"] + MODEL["gain_2"]
PI = {"kp": 0.01, "ki": 150.0}
STEP = 1e-6  # m
RIGS = f"""
[[rigs]]
id = "piezo"
sample_rate = 10000.0
travel = [-5e-6, 5e-6]
safe_outputs = [0.0]
controller = {{ name = "pi", params = {{ kp = {PI["kp"]}, ki = {PI["ki"]} }} }}
plant = {{ model = "piezo_cruciform", params = {{ zeta_2 = 0.05, gain_1 = 0.7692, gain_2 = 0.2309 }} }}
sensor = {{ noise_std = 0.5e-9, seed = 2 }}

[[rigs]]
id = "solenoid"
sample_rate = 10000.0
travel = [-1.5e-3, 1.5e-3]
initial_position = -0.65e-3
safe_outputs = [0.0, 0.0]
controller = {{ name = "mrzvb", params = {{}} }}
plant = {{ model = "dual_solenoid" }}
sensor = {{ noise_std = 0.5e-6, seed = 1 }}
"""
FRICTION = 1.3  # m/s^2: Section 7.1.3's largest F_c; the solenoid's model has its 0.72
CHIRP = {
    "excitation": {
        "kind": "chirp",
        "injection": "setpoint",
        "amplitude": 3e-4,
        "f_min": 1.0,
        "f_max": 30.0,
        "duration": 4.0,
        "periods": 1,
    },
    "fit": {"modes": 1, "parameters": ["coulomb", "viscous"]},
}
PRBS = {
    "excitation": {
        "kind": "prbs",
        "injection": "plant_input",
        "amplitude": 1e-7,
        "f_min": 20.0,
        "f_max": 4000.0,
        "duration": 5.0,
    }
}


@pytest.fixture(scope="module")
def measured(
    module_server_factory: Callable[..., RunningServer], tmp_path_factory: pytest.TempPathFactory
) -> Iterator[tuple[StagelabClient, int]]:
    """The server, and an identification of the drifted stage (refused model changes while it ran)."""
    config = Path(tmp_path_factory.mktemp("design-model-rigs")) / "rigs.toml"
    config.write_text(RIGS)
    server = module_server_factory(STAGELAB_CONFIG=str(config), STAGELAB_SCENE="false")
    with StagelabClient(server.base_url, server.token) as lab:
        lab.disturbance("piezo", plant=TRUTH)  # the stage drifted; its model did not
        lab.arm("piezo")
        job = lab.identify("piezo", PRBS)
        assert refusal(lambda: lab.use_model("piezo", params={"gain_1": 0.8})) == (409, ["identification"])
        state = lab.wait_identification(job)
        assert state["status"] == "completed", state["message"]
        yield lab, job


def refusal(call: Callable[[], Any]) -> tuple[int, list[Any]]:
    with pytest.raises(ApiError) as info:
        call()
    detail = info.value.detail
    return info.value.status, detail[0]["loc"][1:] if isinstance(detail, list) else []


def final_model_position(lab: StagelabClient, target: float) -> float:
    """The reference model's settled output (m) after a step of the armed rig to ``target``."""
    sample = lab.setpoint("piezo", target)["sample"]
    capture = wait_for(
        lambda: next((c for c in lab.captures("piezo") if c["trigger"] == sample), None), 10.0, "the capture"
    )
    data = lab.capture("piezo", capture["id"])["data"]
    return float(np.mean(data["model_position"][-200:]))


def test_the_measured_model_becomes_the_design_model_and_the_reference_model_follows_it(
    measured: tuple[StagelabClient, int],
) -> None:
    lab, job = measured
    lab.set_controller("piezo", "mrzv")
    before = final_model_position(lab, STEP)
    assert before == pytest.approx(NOMINAL_DC * STEP, rel=0.01)  # the reference model is the model's
    lab.setpoint("piezo", 0.0)

    preview = lab.preview_model("piezo", job)
    changes = preview["changes"]
    for name, value in TRUTH.items():
        assert changes[name] == pytest.approx(value, rel=0.005 if not name.startswith("zeta") else 0.10), name
    assert preview["controller"]["name"] == "mrzv" and preview["stability"]["sampled_stable"] is True
    assert preview["initial"] == 0.0 and preview["setpoint"] == pytest.approx(STEP)
    dc = changes["gain_1"] + changes["gain_2"]
    # the loop follows its reference model: (5.4)'s DC gain today, the measured one redesigned
    assert preview["redesigned"]["position"][-1] == pytest.approx(dc * STEP, rel=0.02)
    assert preview["today"]["position"][-1] == pytest.approx(NOMINAL_DC * STEP, rel=0.02)
    assert lab.rig("piezo")["model_params"]["gain_1"] == MODEL["gain_1"]  # nothing applied yet

    record = lab.use_model("piezo", job)
    assert record["command"] == "design_model" and record["new"]["model"]["omega_1"] == changes["omega_1"]
    assert record["old"]["model"] == MODEL and record["history"]["undo"] >= 1
    status = lab.rig("piezo")
    assert status["model_params"]["zeta_2"] == changes["zeta_2"]
    assert status["plant_params"]["omega_1"] == TRUTH["omega_1"]  # the simulated stage is as it was
    assert final_model_position(lab, STEP) == pytest.approx(dc * STEP, rel=0.01)  # the measured modes
    lab.setpoint("piezo", 0.0)

    undone = lab.undo_params("piezo")
    assert undone["command"] == "undo" and lab.rig("piezo")["model_params"]["gain_1"] == MODEL["gain_1"]
    lab.redo_params("piezo")
    assert lab.rig("piezo")["model_params"]["omega_1"] == changes["omega_1"]


def test_a_new_design_model_is_refused_when_unstable_tripped_or_invalid(
    measured: tuple[StagelabClient, int],
) -> None:
    lab, job = measured
    lab.set_controller("piezo", "p")
    identified_damping = {"zeta_2": 103.11 / (2 * math.sqrt(1.06e8))}  # (5.4)'s own: unstable at 10 kHz
    with pytest.raises(ApiError) as info:
        lab.use_model("piezo", params=identified_damping)
    assert info.value.status == 409 and info.value.detail[0]["loc"][-1] == "controller"
    assert "largest |z|" in info.value.detail[0]["msg"] and "p is unstable" in info.value.detail[0]["msg"]
    assert lab.rig("piezo")["model_params"]["zeta_2"] != identified_damping["zeta_2"]
    assert refusal(lambda: lab.use_model("piezo", params={"zeta_1": -1.0}))[1] == ["params", "zeta_1"]
    assert refusal(lambda: lab.use_model("piezo"))[1] == ["params"]
    assert refusal(lambda: lab.use_model("piezo", 10**9))[1] == ["identification"]
    lab.estop("piezo")
    assert refusal(lambda: lab.use_model("piezo", job)) == (409, ["trip"])
    lab.arm("piezo")
    forced = lab.use_model("piezo", params=identified_damping, force=True)
    assert forced["forced"] is True
    lab.undo_params("piezo")
    lab.set_controller("piezo", "pi", PI)


def test_the_predicted_loop_includes_the_candidates_filter_stages(
    measured: tuple[StagelabClient, int],
) -> None:
    lab, job = measured
    result = lab.identification(job)["result"]
    f = np.array(result["frequencies"])
    k = int(np.argmin(np.abs(f - 600.0)))
    depth = 12.0
    notch = {"kind": "notch", "frequency": float(f[k]), "depth": depth, "damping": 0.2}

    def loop_gain(params: dict[str, Any]) -> np.ndarray:
        body = {"controller": {"name": "pi", "params": params}}
        predicted = lab._call("POST", f"/api/identifications/{job}/predict", body)
        return np.array(predicted["candidate"]["loop_gain"]["magnitude_db"])

    plain, notched = loop_gain(PI), loop_gain({**PI, "filters": [notch]})
    assert notched[k] - plain[k] == pytest.approx(-depth, abs=1e-6)
    far = np.abs(f - f[k]) > 10 * 0.2 * f[k]
    assert np.max(np.abs(notched[far] - plain[far])) < 1.0  # a notch acts near its frequency only


def test_the_solenoids_friction_is_fitted_live_in_the_time_domain_and_becomes_its_model(
    measured: tuple[StagelabClient, int],
) -> None:
    lab, _ = measured
    lab.disturbance("solenoid", plant={"coulomb": FRICTION})
    lab.arm("solenoid")
    try:
        state = lab.wait_identification(lab.identify("solenoid", CHIRP))
        assert state["status"] == "completed", state["message"]
        fitted = state["result"]["parameters"]
        assert fitted["values"]["coulomb"] == pytest.approx(FRICTION, rel=0.10)  # from the model's 0.72
        assert fitted["values"]["viscous"] == pytest.approx(18.5, rel=0.10)
        assert fitted["residual_rms"] < 2 * 0.5e-6  # down to the sensor noise
        record = lab.use_model("solenoid", state["id"])
        assert record["new"]["model"]["coulomb"] == fitted["values"]["coulomb"]
        assert lab.rig("solenoid")["model_params"]["coulomb"] == fitted["values"]["coulomb"]
    finally:
        lab.disarm("solenoid")
