"""Identification on live rigs (issue 12): ``POST /api/rigs/{id}/identifications`` on a real server
whose rigs' plants are deliberately away from their nominal parameters, sensor noise on. The truths are
the exact responses and modes of the sampled loop (as in ``tests/simulation/test_identify_accuracy``);
the live rig runs in real time, so each excitation here takes its duration in wall time."""

from __future__ import annotations

import io
import json
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
import scipy.io

from backend.client import ApiError, Event, StagelabClient
from simulation.analysis import closed_loop
from simulation.identify.experiment import input_direction
from simulation.identify.margins import margins
from simulation.identify.sampled import (
    closed_loop_response,
    controller_response,
    plant_linear_model,
    plant_response,
    sampled_poles,
)
from tests.backend.conftest import RunningServer
from tests.backend.helpers import wait_for
from tests.simulation.helpers import make

FO = {"omega_n": 130.0, "zeta": 0.05, "coulomb": 0.0}  # nominal: 100 rad/s, 0.03, 1.5 m/s^2
PIEZO = {"omega_1": 3600.0, "zeta_1": 0.07, "omega_2": 9800.0, "zeta_2": 0.02, "gain_1": 0.8, "gain_2": 0.25}
PIEZO_PI = {"kp": 0.01, "ki": 150.0}
SOLENOID = {"coulomb": 0.0, "mass": 0.018, "resistance": 110.0}  # nominal: 0.015 kg, 100 ohm
FRICTION = {"omega_n": 120.0, "zeta": 0.04, "coulomb": 2.0}  # Coulomb friction on, F_c m/s^2
NOMINAL = {"omega_n": 100.0, "zeta": 0.03, "coulomb": 1.5}  # the friction oscillator's thesis values


def toml(params: dict[str, float]) -> str:
    """An inline TOML table of ``params``."""
    return "{ " + ", ".join(f"{k} = {v}" for k, v in params.items()) + " }"


RIGS = f"""
[[rigs]]
id = "oscillator"
sample_rate = 1000.0
travel = [-0.05, 0.05]
safe_outputs = [0.0]
controller = {{ name = "mrc", params = {{ k_mp = 1.0 }} }}
plant = {{ model = "friction_oscillator", params = {toml(FO)} }}
sensor = {{ noise_std = 1e-6, seed = 1 }}

[[rigs]]
id = "piezo"
sample_rate = 10000.0
travel = [-5e-6, 5e-6]
safe_outputs = [0.0]
controller = {{ name = "pi", params = {{ kp = {PIEZO_PI["kp"]}, ki = {PIEZO_PI["ki"]} }} }}
plant = {{ model = "piezo_cruciform", params = {toml(PIEZO)} }}
sensor = {{ noise_std = 0.5e-9, seed = 2 }}

[[rigs]]
id = "friction"
sample_rate = 2000.0
travel = [-0.05, 0.05]
safe_outputs = [0.0]
capture_post = 0.5
controller = {{ name = "mrc", params = {{ k_mp = 1.0 }} }}
plant = {{ model = "friction_oscillator", params = {toml(FRICTION)} }}
sensor = {{ noise_std = 2e-6, seed = 3 }}

[[rigs]]
id = "solenoid"
sample_rate = 10000.0
travel = [-1.5e-3, 1.5e-3]
initial_position = 0.0
safe_outputs = [0.0, 0.0]
controller = {{ name = "balance", params = {{}} }}
plant = {{ model = "dual_solenoid", params = {toml(SOLENOID)} }}
sensor = {{ noise_std = 0.2e-6, seed = 4 }}
"""
OSCILLATOR_SPEC: dict[str, Any] = {
    "excitation": {
        "kind": "multisine",
        "injection": "plant_input",
        "amplitude": 1e-3,
        "f_min": 1.0,
        "f_max": 100.0,
        "duration": 8.0,
        "periods": 8,
    },
    "fit": {"modes": 1},
}


@pytest.fixture(scope="module")
def lab(
    module_server_factory: Callable[..., RunningServer], tmp_path_factory: pytest.TempPathFactory
) -> Iterator[StagelabClient]:
    config = Path(tmp_path_factory.mktemp("identification-rigs")) / "rigs.toml"
    config.write_text(RIGS)
    server = module_server_factory(STAGELAB_CONFIG=str(config), STAGELAB_SCENE="false")
    with StagelabClient(server.base_url, server.token) as client:
        yield client


@pytest.fixture
def armed(lab: StagelabClient) -> Iterator[StagelabClient]:
    """Every rig armed at rest; disarmed afterwards."""
    rigs = ("oscillator", "piezo", "friction", "solenoid")
    for rig in rigs:
        lab.arm(rig)
    yield lab
    for rig in rigs:
        lab.disarm(rig)


def refusal(call: Callable[[], Any]) -> tuple[int, list[Any]]:
    """The status and the named field (``loc`` after ``body``) of a refused request."""
    with pytest.raises(ApiError) as info:
        call()
    detail = info.value.detail
    loc = detail[0]["loc"][1:] if isinstance(detail, list) else []
    return info.value.status, loc


def assert_matches(
    frequencies: np.ndarray, measured: np.ndarray, coherence: np.ndarray, exact: np.ndarray
) -> None:
    """Within 0.5 dB and 3 degrees of ``exact`` wherever the coherence exceeds 0.9 (most of the band)."""
    good = coherence > 0.9
    assert good.mean() > 0.6, f"coherence > 0.9 at only {good.mean():.0%} of the frequencies"
    ratio = measured[good] / exact[good]
    db = np.abs(20 * np.log10(np.abs(ratio)))
    deg = np.abs(np.degrees(np.angle(ratio)))
    assert db.max() < 0.5, f"{db.max():.3f} dB at {frequencies[good][int(np.argmax(db))]:.4g} Hz"
    assert deg.max() < 3.0, f"{deg.max():.3f} deg at {frequencies[good][int(np.argmax(deg))]:.4g} Hz"


def complex_response(bode: dict[str, list[float]]) -> np.ndarray:
    return np.asarray(
        10 ** (np.array(bode["magnitude_db"]) / 20) * np.exp(1j * np.radians(bode["phase_deg"]))
    )


def nearest_mode(fit: dict[str, Any], omega: float) -> dict[str, Any]:
    oscillatory = [m for m in fit["modes"] if m["omega_n"] is not None]
    return min(oscillatory, key=lambda m: abs(m["omega_n"] - omega))


def test_the_oscillator_is_identified_live_as_the_exact_sampled_plant(armed: StagelabClient) -> None:
    lab = armed
    with lab.stream("oscillator", decimation=100) as stream:
        job = lab.identify("oscillator", OSCILLATOR_SPEC)
        progress: list[float] = []
        finished = None
        deadline = time.monotonic() + 120
        for item in stream:
            assert time.monotonic() < deadline, "the identification did not finish on the stream"
            if isinstance(item, Event) and item.get("identification") == job:
                if item["event"] == "identification_progress":
                    progress.append(item["fraction"])
                elif item["event"] == "identification_finished":
                    finished = item
                    break
    assert finished is not None and finished["status"] == "completed"
    assert len(progress) >= 8 and progress == sorted(progress) and 0 <= progress[0] < progress[-1] <= 1
    state = lab.wait_identification(job)
    assert state["status"] == "completed" and state["message"] is None
    assert state["progress"]["fraction"] == 1.0 and state["samples"] == 8000
    assert state["controller"]["name"] == "mrc" and state["controller"]["params"]["k_mp"] == 1.0
    result = state["result"]
    assert result["fit"]["of"] == "plant" and result["tripped"] is False
    assert result["units"]["plant"] == "m/m"

    plant, design = make("friction_oscillator", "mrc", FO, {"k_mp": 1.0})
    f = np.array(result["frequencies"])
    exact = plant_response(plant, design, 1000.0, input_direction(plant), f)
    assert_matches(f, complex_response(result["plant"]), np.array(result["coherence"]), exact)
    mode = nearest_mode(result["fit"], FO["omega_n"])
    assert mode["omega_n"] == pytest.approx(FO["omega_n"], rel=0.005)
    assert mode["zeta"] == pytest.approx(FO["zeta"], rel=0.10)
    assert result["fit"]["dc_gain"] == pytest.approx(1.0, rel=0.01)
    assert result["margins"]["crossover_hz"] > 0

    # a candidate controller's loop predicted from the measured plant, against its exact sampled loop
    candidate = {"name": "mrc", "params": {"k_mp": 0.5}}
    url = f"{lab.base_url}/api/identifications/{job}/predict"
    predicted = httpx.post(url, json={"controller": candidate}).json()  # a reader may ask
    assert predicted["controller"]["params"]["k_mp"] == 0.5
    assert predicted["current"]["margins"] == result["margins"]
    _, other = make("friction_oscillator", "mrc", FO, {"k_mp": 0.5})
    law = controller_response(plant, other, 1000.0, input_direction(plant), f)
    exact_margins = margins(f, plant_response(plant, other, 1000.0, input_direction(plant), f) * law.feedback)
    got = predicted["candidate"]["margins"]
    assert got["phase_margin_deg"] == pytest.approx(exact_margins.phase_margin_deg, abs=1.0)
    assert got["crossover_hz"] == pytest.approx(exact_margins.crossover_hz, rel=0.01)
    assert got["phase_margin_deg"] != pytest.approx(result["margins"]["phase_margin_deg"], abs=1.0)
    refused = httpx.post(url, json={"controller": {"name": "mrc", "params": {"k_mp": "x"}}})
    assert refused.status_code == 422 and refused.json()["detail"][0]["loc"][:3] == [
        "body",
        "controller",
        "params",
    ]

    csv = lab.identification_data(job).decode().splitlines()
    assert csv[0] == "t [s],excitation [m],setpoint [m],position [m],control_u [m]"
    assert len(csv) == 1 + 8000 and csv[1].startswith("0,")
    mat = scipy.io.loadmat(io.BytesIO(lab.identification_data(job, "mat")))
    assert mat["excitation"].size == 8000 and float(mat["sample_rate"].squeeze()) == 1000.0
    headers = {"Authorization": f"Bearer {lab.token}"}
    query = {"rig": "oscillator", "limit": 20}
    audit = httpx.get(f"{lab.base_url}/api/audit", params=query, headers=headers).json()
    excite = [a for a in audit if a["command"] == "excite"]
    assert excite and excite[0]["new"]["kind"] == "multisine" and f"identification {job}" in excite[0]["who"]


def test_the_piezo_rigs_first_two_modes_in_ten_seconds_of_stage_time(armed: StagelabClient) -> None:
    lab = armed
    spec = {
        "excitation": {
            "kind": "prbs",
            "injection": "plant_input",
            "amplitude": 1e-7,
            "f_min": 20.0,
            "f_max": 4000.0,
            "duration": 10.0,
        }
    }
    state = lab.wait_identification(lab.identify("piezo", spec))
    assert state["status"] == "completed"
    assert state["samples"] / 10_000.0 <= 10.0
    result = state["result"]
    plant, design = make("piezo_cruciform", "pi", PIEZO, PIEZO_PI)
    truth = plant_linear_model(plant, design, input_direction(plant))
    modes = sorted((abs(p), -p.real / abs(p)) for p in np.linalg.eigvals(truth.a) if p.imag > 1e-6 * abs(p))
    assert len(modes) >= 2
    for omega, zeta in modes[:2]:
        mode = nearest_mode(result["fit"], omega)
        assert mode["omega_n"] == pytest.approx(omega, rel=0.005)
        assert mode["zeta"] == pytest.approx(zeta, rel=0.10)
    assert result["fit"]["dc_gain"] == pytest.approx(truth.dc_gain, rel=0.01)


def test_the_balance_controlled_solenoid_is_identified_live_as_its_exact_sampled_closed_loop(
    armed: StagelabClient,
) -> None:
    lab = armed
    spec = {
        "excitation": {
            "kind": "multisine",
            "injection": "setpoint",
            "amplitude": 3e-5,
            "f_min": 1.0,
            "f_max": 100.0,
            "duration": 16.0,
            "periods": 16,
        }
    }
    state = lab.wait_identification(lab.identify("solenoid", spec))
    assert state["status"] == "completed", state["message"]
    result = state["result"]
    assert result["fit"]["of"] == "closed_loop" and result["units"]["plant"] == "m/V"
    plant, design = make("dual_solenoid", "balance", SOLENOID, {})
    f = np.array(result["frequencies"])
    exact = closed_loop_response(plant, design, 10_000.0, f)
    assert_matches(f, complex_response(result["closed_loop"]), np.array(result["coherence"]), exact)
    loop = closed_loop(plant, design, 10_000.0)
    poles = sampled_poles(loop.a_d, 10_000.0)
    ((omega, zeta),) = [(abs(p), -p.real / abs(p)) for p in poles if p.imag > 1e-6 * abs(p)]
    mode = nearest_mode(result["fit"], omega)
    assert mode["omega_n"] == pytest.approx(omega, rel=0.005)
    assert mode["zeta"] == pytest.approx(zeta, rel=0.10)
    # no bound on the automatic fit's DC gain: with the live noise (its realisation depends on when the
    # excitation starts) it chose different modes in each run and gave 0.956 and 1.000 in two runs; the
    # measured response down to 1 Hz is within the 0.5 dB above (docs/identification.md)


def test_an_excitation_that_cannot_fit_is_refused_naming_the_field(lab: StagelabClient) -> None:
    def start(rig: str, **excitation: Any) -> tuple[int, list[Any]]:
        spec = {"excitation": {**OSCILLATOR_SPEC["excitation"], **excitation}}
        return refusal(lambda: lab.identify(rig, spec))

    assert start("oscillator") == (409, ["armed"])  # disarmed: arm it first
    lab.arm("oscillator")
    try:
        assert start("oscillator", f_max=600.0) == (422, ["excitation", "f_max"])  # above Nyquist
        assert start("oscillator", injection="setpoint", amplitude=0.1) == (422, ["excitation", "amplitude"])
        assert start("oscillator", duration=7200.0) == (422, ["excitation", "duration"])
        assert start("oscillator", kind="sweep") == (422, ["excitation", "kind"])
        unfit = {"excitation": OSCILLATOR_SPEC["excitation"], "fit": {"parameters": ["zeta", "mass"]}}
        assert refusal(lambda: lab.identify("oscillator", unfit)) == (422, ["fit", "parameters", 1])
        raw = json.dumps({"excitation": {**OSCILLATOR_SPEC["excitation"], "amplitude": float("nan")}})
        headers = {"Authorization": f"Bearer {lab.token}", "Content-Type": "application/json"}
        url = f"{lab.base_url}/api/rigs/oscillator/identifications"
        nan = httpx.post(url, content=raw, headers=headers)
        assert nan.status_code == 422 and nan.json()["detail"][0]["loc"] == [
            "body",
            "excitation",
            "amplitude",
        ]
        assert refusal(lambda: lab.identify("nowhere", OSCILLATOR_SPEC))[0] == 404
        assert lab.rig("oscillator")["armed"] is True  # nothing was started, nothing moved
    finally:
        lab.disarm("oscillator")
    with StagelabClient(lab.base_url) as anonymous:
        assert refusal(lambda: anonymous.identify("oscillator", OSCILLATOR_SPEC))[0] == 401


def test_while_it_runs_the_rig_is_held_and_a_cancel_keeps_what_was_measured(armed: StagelabClient) -> None:
    lab = armed
    spec = {"excitation": {**OSCILLATOR_SPEC["excitation"], "duration": 20.0, "periods": 10}}
    job = lab.identify("oscillator", spec)
    time.sleep(1.0)
    status, field = refusal(lambda: lab.setpoint("oscillator", 1e-3))
    assert (status, field) == (409, ["identification"])
    assert refusal(lambda: lab.identify("oscillator", spec))[0] == 409
    wait_for(lambda: lab.identification(job)["progress"]["fraction"] >= 0.6, timeout=60, what="60 % played")
    lab.cancel_identification(job)
    state = lab.wait_identification(job)
    assert state["status"] == "cancelled" and "cancelled by" in state["message"]
    assert 0.6 * 20_000 <= state["samples"] < 20_000
    assert state["result"] is not None  # more than half ran: estimated from what was measured
    assert refusal(lambda: lab.cancel_identification(job))[0] == 409
    lab.setpoint("oscillator", 0.0)  # the hold ended with the job


def test_a_trip_ends_the_excitation_and_keeps_the_recording(armed: StagelabClient) -> None:
    lab = armed
    spec = {"excitation": {**OSCILLATOR_SPEC["excitation"], "duration": 20.0, "periods": 10}}
    job = lab.identify("oscillator", spec)
    time.sleep(2.0)
    lab.estop("oscillator")
    state = lab.wait_identification(job)
    assert state["status"] == "tripped" and "e-stop" in state["message"]
    assert 0 < state["samples"] < 0.5 * 20_000
    assert state["result"] is None  # under half of it ran: no estimate, the recording is kept
    csv = lab.identification_data(job).decode().splitlines()
    assert len(csv) == 1 + state["samples"]
    rig = lab.rig("oscillator")
    assert rig["tripped"] and not rig["armed"]
    lab.arm("oscillator")  # the explicit re-arm; the hold ended with the job


def test_a_shaper_is_designed_from_the_measured_closed_loop(armed: StagelabClient) -> None:
    lab = armed
    spec = {"excitation": {**OSCILLATOR_SPEC["excitation"], "injection": "setpoint", "amplitude": 2e-3}}
    state = lab.wait_identification(lab.identify("oscillator", spec))
    assert state["status"] == "completed" and state["result"]["fit"]["of"] == "closed_loop"
    headers = {"Authorization": f"Bearer {lab.token}"}
    url = f"{lab.base_url}/api/shapers/design"
    body = {"kind": "zv", "source": "identification", "identification": state["id"]}
    designed = httpx.post(url, json=body, headers=headers).json()
    exact = {
        "plant": {"model": "friction_oscillator", "params": FO},
        "controller": {"name": "mrc", "params": {"k_mp": 1.0}},
    }
    modeled = httpx.post(url, json={"kind": "zv", "source": "model", "sample_rate": 1000.0, **exact}).json()
    omega, zeta = modeled["omega_n"], modeled["zeta"]  # the exact closed loop's shaped mode
    assert len(designed["modes"]) == len(modeled["modes"]) == 1
    assert designed["omega_n"] == pytest.approx(omega, rel=0.005)
    assert designed["zeta"] == pytest.approx(zeta, rel=0.10)
    assert designed["times"][1] == pytest.approx(np.pi / (omega * np.sqrt(1 - zeta**2)), rel=0.005)

    short = {"excitation": {**OSCILLATOR_SPEC["excitation"], "duration": 2.0, "periods": 2}}
    plant_fit = lab.wait_identification(lab.identify("oscillator", short))
    refused = httpx.post(url, json={**body, "identification": plant_fit["id"]}, headers=headers)
    assert refused.status_code == 409 and refused.json()["detail"][0]["loc"] == ["body", "identification"]
    missing = httpx.post(url, json={**body, "identification": 10**9}, headers=headers)
    assert missing.status_code == 422 and "no identification" in missing.json()["detail"][0]["msg"]


def test_coulomb_friction_is_fitted_in_the_time_domain_and_a_replay_verifies_it(
    armed: StagelabClient,
) -> None:
    """Measure, fit, verify: a chirp at the set point, the plant's own parameters (F_c included) fitted
    from the nominal ones, then a step replayed on the fitted model and on the nominal one."""
    lab = armed
    spec = {
        "excitation": {
            "kind": "chirp",
            "injection": "setpoint",
            "amplitude": 1e-3,
            "f_min": 2.0,
            "f_max": 100.0,
            "duration": 4.0,
            "periods": 1,
        },
        "fit": {"modes": 1, "parameters": ["omega_n", "zeta", "coulomb"], "start": NOMINAL},
    }
    state = lab.wait_identification(lab.identify("friction", spec))
    assert state["status"] == "completed", state["message"]
    fitted = state["result"]["parameters"]
    assert fitted["values"]["coulomb"] == pytest.approx(FRICTION["coulomb"], rel=0.10)
    assert fitted["values"]["omega_n"] == pytest.approx(FRICTION["omega_n"], rel=0.005)
    assert fitted["values"]["zeta"] == pytest.approx(FRICTION["zeta"], rel=0.10)
    assert 0 < fitted["uncertainty"]["coulomb"] < 0.05
    assert fitted["residual_rms"] < 2 * 2e-6  # down to the sensor noise
    assert fitted["params"]["coulomb"] == fitted["values"]["coulomb"]  # a rig file's plant.params

    step = lab.setpoint("friction", 2e-3)
    headers = {"Authorization": f"Bearer {lab.token}"}
    deadline = time.monotonic() + 30
    captures: list[dict[str, Any]] = []
    while not captures:
        assert time.monotonic() < deadline, "the step was not stored"
        time.sleep(0.2)
        stored = httpx.get(f"{lab.base_url}/api/captures", params={"rig": "friction"}, headers=headers).json()
        captures = [c for c in stored if c["trigger_sample"] == step["sample"]]

    def replayed(**body: Any) -> dict[str, Any]:
        response = httpx.post(
            f"{lab.base_url}/api/replays", json={"capture": captures[0]["id"], **body}, headers=headers
        )
        assert response.status_code == 200, response.text
        return dict(response.json())

    on_fit = replayed(identification=state["id"])
    on_nominal = replayed(plant_params=NOMINAL)
    assert on_fit["plant"]["params"]["coulomb"] == fitted["values"]["coulomb"]
    assert on_fit["rms_error"] < 0.2 * on_nominal["rms_error"]  # the measured model describes the stage
    assert on_fit["rms_error"] < 0.02 * 2e-3
