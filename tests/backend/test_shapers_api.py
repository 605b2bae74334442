"""POST /api/shapers/design on the live server: the thesis's ZV formulas, step identification, the model's
modes, and 422s that name the field."""

from __future__ import annotations

import math
import time
from typing import Any

import httpx
import pytest

ZETA, OMEGA = 0.03, 100.0  # (3.21)


def design(server: tuple[str, str], body: dict[str, Any], token: bool = False) -> httpx.Response:
    base, secret = server
    headers = {"Authorization": f"Bearer {secret}"} if token else {}
    return httpx.post(f"{base}/api/shapers/design", json=body, headers=headers, timeout=30)


def overshoot(zeta: float) -> float:
    """(3.20): M_p = K = exp(-zeta pi / sqrt(1 - zeta^2))."""
    return math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))


def test_zv_from_a_step_is_the_thesis_shaper(stagelab_server: tuple[str, str]) -> None:
    """A reader (no token) designs from overshoot and peak time: (3.17)-(3.20) give (3.22) back."""
    k = overshoot(ZETA)
    peak = math.pi / (OMEGA * math.sqrt(1 - ZETA**2))  # half the damped period (3.17), n = 1
    r = design(stagelab_server, {"source": "step", "overshoot": k, "peak_time": peak})
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["zeta"] == pytest.approx(ZETA, rel=1e-12)  # zeta = -ln(OS) / sqrt(pi^2 + ln^2 OS)
    assert out["omega_n"] == pytest.approx(OMEGA, rel=1e-12)
    assert out["amplitudes"] == pytest.approx([1 / (1 + k), k / (1 + k)], rel=1e-12)  # (3.19)
    assert out["times"] == pytest.approx([0.0, peak], abs=1e-15)
    assert [round(a, 4) for a in out["amplitudes"]] == [0.5236, 0.4764]  # (3.22)
    assert round(out["times"][1], 4) == 0.0314
    assert out["residual"] < 1e-12
    assert out["modes"] == [{"omega_n": out["omega_n"], "zeta": out["zeta"]}]


def test_step_identification_of_the_solenoids_on_off_step(stagelab_server: tuple[str, str]) -> None:
    """(4.43): K = 0.4079 gives A_1 = 0.7103, A_2 = 0.2897; zeta from the overshoot, omega_d = pi / t_p."""
    r = design(stagelab_server, {"source": "step", "overshoot": 0.4079, "peak_time": 0.052, "kind": "zv"})
    out = r.json()
    assert [round(a, 4) for a in out["amplitudes"]] == [0.7103, 0.2897]
    assert out["times"][1] == pytest.approx(0.052, rel=1e-12)
    log = math.log(0.4079)
    zeta = -log / math.sqrt(math.pi**2 + log**2)
    assert out["zeta"] == pytest.approx(zeta, rel=1e-12)
    assert out["omega_n"] * math.sqrt(1 - zeta**2) == pytest.approx(math.pi / 0.052, rel=1e-12)


def test_sensitivity_curve_and_robust_kinds(stagelab_server: tuple[str, str]) -> None:
    """ZVD: 1 : 2K : K^2 half a damped period apart; the curve is 0 at ratio 1 and flatter than ZV's."""
    body = {
        "source": "step",
        "overshoot": overshoot(ZETA),
        "peak_time": math.pi / (OMEGA * math.sqrt(1 - ZETA**2)),
    }
    zv, zvd = (design(stagelab_server, {**body, "kind": kind}).json() for kind in ("zv", "zvd"))
    k = overshoot(ZETA)
    assert zvd["amplitudes"] == pytest.approx([1 / (1 + k) ** 2, 2 * k / (1 + k) ** 2, k**2 / (1 + k) ** 2])
    assert zvd["times"] == pytest.approx([0.0, zv["times"][1], 2 * zv["times"][1]])
    assert len(zv["ratio"]) == len(zv["sensitivity"]) == 201
    at = {
        round(x, 6): (a, b)
        for x, a, b in zip(zv["ratio"], zv["sensitivity"], zvd["sensitivity"], strict=True)
    }
    assert at[1.0][0] < 1e-12 and at[1.0][1] < 1e-12
    assert at[1.1][1] < at[1.1][0] < 0.2  # ZVD is the more robust to a 10 % frequency error
    ei = design(stagelab_server, {**body, "kind": "ei"}).json()
    assert ei["residual"] == pytest.approx(0.05, abs=0.005)  # EI leaves vtol = 5 % at the design mode


def test_from_the_model_the_modes_linearize_shapes(stagelab_server: tuple[str, str]) -> None:
    """The piezo's two-mode ZV (Table 5.4) comes from the loop's modes, as /api/analysis/linearize's ZV."""
    loop = {"plant": {"model": "piezo_cruciform"}, "controller": {"name": "zvp"}}
    out = design(stagelab_server, {"source": "model", **loop}).json()
    base, token = stagelab_server
    lin = httpx.post(
        f"{base}/api/analysis/linearize", json=loop, headers={"Authorization": f"Bearer {token}"}, timeout=30
    ).json()
    assert out["times"] == pytest.approx(lin["zv_shaper"]["times"], rel=1e-12)
    assert out["amplitudes"] == pytest.approx(lin["zv_shaper"]["amplitudes"], rel=1e-12)
    assert [round(m["omega_n"]) for m in out["modes"]] == [3435, 10296]
    assert (out["omega_n"], out["zeta"]) == (out["modes"][0]["omega_n"], out["modes"][0]["zeta"])
    assert len(out["times"]) == 4
    assert [round(a, 3) for a in out["amplitudes"]] == [0.284, 0.279, 0.220, 0.217]  # Table 5.4


@pytest.mark.parametrize(
    ("body", "loc"),
    [
        ({"source": "step", "overshoot": 1.2, "peak_time": 0.01}, ["body", "overshoot"]),
        ({"source": "step", "overshoot": 0.2, "peak_time": -1}, ["body", "peak_time"]),
        ({"source": "step", "overshoot": 0.2}, ["body", "peak_time"]),
        (
            {"source": "step", "overshoot": 0.2, "peak_time": 0.01, "controller": {"name": "p"}},
            ["body", "controller"],
        ),
        ({"source": "step", "overshoot": 0.2, "peak_time": 0.01, "kind": "zvdd"}, ["body", "kind"]),
        ({"source": "step", "overshoot": 0.05, "peak_time": 0.01, "kind": "ei"}, ["body", "kind"]),
        ({"source": "model", "controller": {"name": "p"}}, ["body", "plant"]),
        (
            {
                "source": "model",
                "plant": {"model": "piezo_cruciform"},
                "controller": {"name": "zvp"},
                "overshoot": 0.2,
            },
            ["body", "overshoot"],
        ),
        (
            {"source": "model", "plant": {"model": "nope"}, "controller": {"name": "p"}},
            ["body", "plant", "model"],
        ),
        (
            {
                "source": "model",
                "plant": {"model": "dual_solenoid", "params": {"coulomb": -1}},
                "controller": {"name": "zvb"},
            },
            ["body", "plant", "params", "coulomb"],
        ),
        (
            {"source": "model", "plant": {"model": "dual_solenoid"}, "controller": {"name": "on_off"}},
            ["body", "controller", "name"],
        ),
        ({"source": "camera"}, ["body", "source"]),
    ],
)
def test_bad_input_is_a_422_naming_the_field(
    stagelab_server: tuple[str, str], body: dict[str, Any], loc: list[Any]
) -> None:
    r = design(stagelab_server, body, token=True)
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == loc


def _step_capture(lab: httpx.Client, position: float) -> dict[str, Any]:
    """Step the rig to ``position`` and return the capture of that step (once its window is complete)."""
    trigger = lab.post("/setpoint", json={"position": position}).json()["sample"]
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        found = [c for c in lab.get("/captures").json() if c["trigger"] == trigger]
        if found:
            return found[0]
        time.sleep(0.05)
    raise AssertionError(f"no capture of the step at sample {trigger}")


def test_a_shaper_from_a_capture_refuses_a_shaped_step(stagelab_server: tuple[str, str]) -> None:
    """The operator names the capture: one of an unshaped relay step gives the mode of its overshoot and
    peak time; one of a shaped step (mrzvb) is refused with 409 naming ``capture``, since its overshoot is
    the shaped loop's and a shaper designed from it does not cancel the plant's mode."""
    base, secret = stagelab_server
    headers = {"Authorization": f"Bearer {secret}"}
    with httpx.Client(base_url=f"{base}/api/rigs/solenoid-x", headers=headers, timeout=30) as lab:
        before = httpx.get(f"{base}/api/rigs/solenoid-x", headers=headers, timeout=30).json()
        assert lab.put("/controller", json={"name": "on_off", "params": {}}).status_code == 200
        assert lab.post("/arm").status_code == 200
        try:
            relay = _step_capture(lab, 0.6e-3)
            assert relay["controller"]["name"] == "on_off"
            r = design(stagelab_server, {"source": "capture", "rig": "solenoid-x", "capture": relay["id"]})
            assert r.status_code == 200, r.text
            out = r.json()
            m = relay["metrics"]
            log = math.log(m["overshoot_percent"] / 100)
            assert out["capture"] == relay["id"]
            assert out["zeta"] == pytest.approx(-log / math.sqrt(math.pi**2 + log**2), rel=1e-9)
            assert out["times"][1] == pytest.approx(m["peak_time"], rel=1e-9)  # ZV: t_2 = t_p (3.17)

            assert lab.put("/controller", json={"name": "mrzvb", "params": {}}).status_code == 200
            shaped = _step_capture(lab, 0.0)
            assert shaped["controller"]["name"] == "mrzvb"
            r = design(stagelab_server, {"source": "capture", "rig": "solenoid-x", "capture": shaped["id"]})
            assert r.status_code == 409, r.text
            detail = r.json()["detail"][0]
            assert detail["loc"] == ["body", "capture"]
            assert "shaped" in detail["msg"] and "mrzvb" in detail["msg"]
        finally:
            lab.post("/setpoint", json={"position": before["setpoint"]})
            lab.post("/disarm")
            lab.put("/controller", json=before["controller"])
        missing = design(stagelab_server, {"source": "capture", "rig": "solenoid-x", "capture": 10**9})
        assert missing.status_code == 422 and missing.json()["detail"][0]["loc"] == ["body", "capture"]
        assert design(stagelab_server, {"source": "capture", "rig": "nope", "capture": 1}).status_code == 404
        assert design(stagelab_server, {"source": "capture", "rig": "solenoid-x"}).status_code == 422
