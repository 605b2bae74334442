"""The plant parameters an identification measured: what a measured model means in the plant's own terms.

One definition for every use of a measured model as plant parameters (a rig's design model, a replay):

- a time-domain fit (``fit.parameters``) gives its fitted values as they are;
- otherwise the measured plant response is fitted by the plant's own parameters, in two steps. The
  modal fit of the plant (``fit.of == "plant"``) gives the start: the friction oscillator's ``omega_n``
  (rad/s) and ``zeta`` are its dominant under-damped mode (the mode of largest static gain, as for the
  reference model (3.41)); the piezo's (5.4) parameters are the two dominant modes of the fitted
  actuator ``P`` closed by the identification loop, ``P / (1 + k_id P)`` (the plant's
  ``identification_gain`` k_id), each mode's static share its gain. The fit's delay and its extra
  modes stand for the zero-order hold, so the start is off in the damping (measured on the piezo: ζ_2
  0.009 for 0.02). Then least squares (``scipy.optimize.least_squares``) adjusts those parameters
  until the exact zero-order-hold sampled plant of the parameters
  (:func:`simulation.identify.sampled.plant_response`) matches the measured response, weighted by
  coherence as the modal fit is: the hold is then the model's, not the fit's.

A closed-loop fit is not taken (its modes are the controller's doing), nor is a modal fit of the dual
solenoid: its parameters (mass, coil resistance, magnetic constant) are not modes; fit them in the time
domain.
"""

from __future__ import annotations

import numpy as np
import scipy.optimize

from simulation.catalog import ScenarioError
from simulation.controllers.base import ControllerDesign
from simulation.identify.answer import IdentifyResult
from simulation.identify.experiment import input_direction
from simulation.identify.sampled import plant_response
from simulation.params import Params
from simulation.plants import build_plant
from simulation.plants.base import PlantModel
from simulation.plants.piezo_cruciform import PiezoCruciformParams

MODAL_PLANTS = ("friction_oscillator", "piezo_cruciform")
"""Plants whose parameters a modal fit of the plant gives."""


def _state_space(result: IdentifyResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, C)`` of the fitted modes (block-diagonal, as ``ModalModel.state_space``; no delay)."""
    modes = [m for m in result.fit.modes if None not in (m.omega_n, m.zeta, m.gain, m.rate)]
    n = 2 * len(modes)
    a, b, c = np.zeros((n, n)), np.zeros(n), np.zeros(n)
    for k, m in enumerate(modes):
        assert m.omega_n is not None and m.zeta is not None and m.gain is not None and m.rate is not None
        i = 2 * k
        a[i, i + 1] = 1.0
        a[i + 1, i], a[i + 1, i + 1] = -(m.omega_n**2), -2 * m.zeta * m.omega_n
        b[i + 1] = 1.0
        c[i], c[i + 1] = m.omega_n**2 * m.gain, m.omega_n**2 * m.rate
    return a, b, c


def _modes(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> list[tuple[float, float, float]]:
    """The under-damped modes of ``(A, B, C)``: ``(omega_n rad/s, zeta, static gain share)``, the
    largest static gain first. A pair of poles ``p, p*`` with residue ``rho`` contributes
    ``-2 Re(rho p*) / |p|^2`` to the DC gain."""
    poles, vectors = np.linalg.eig(a)
    residues = (c @ vectors) * np.linalg.solve(vectors, b.astype(complex))
    modes = [
        (float(abs(p)), float(-p.real / abs(p)), float(-2 * (r * np.conj(p)).real / abs(p) ** 2))
        for p, r in zip(poles, residues, strict=True)
        if p.imag > 1e-9 * abs(p) and p.real < 0
    ]
    return sorted(modes, key=lambda m: -abs(m[2]))


def _start(result: IdentifyResult, plant: str, params: Params) -> dict[str, float]:
    """The parameters the modal fit of the plant gives (see the module docstring)."""
    a, b, c = _state_space(result)
    if plant == "friction_oscillator":
        modes = _modes(a, b, c)
        if not modes:
            raise ScenarioError("identification", "its fit of the plant has no under-damped mode")
        omega, zeta, _ = modes[0]
        return {"omega_n": omega, "zeta": zeta}
    assert isinstance(params, PiezoCruciformParams)
    k_id = params.identification_gain
    modes = sorted(_modes(a - k_id * np.outer(b, c), b, c)[:2])
    if len(modes) < 2:
        raise ScenarioError(
            "identification", "its fit of the plant has fewer than two under-damped modes for (5.4)"
        )
    (w1, z1, g1), (w2, z2, g2) = modes
    return {"omega_1": w1, "zeta_1": z1, "gain_1": g1, "omega_2": w2, "zeta_2": z2, "gain_2": g2}


def _complex(result: IdentifyResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frequencies (Hz), the measured plant response and its weights, where all are known."""
    f = np.array([np.nan if v is None else v for v in result.frequencies], dtype=float)
    db = np.array([np.nan if v is None else v for v in result.plant.magnitude_db], dtype=float)
    deg = np.array([np.nan if v is None else v for v in result.plant.phase_deg], dtype=float)
    g = np.clip(np.array([np.nan if v is None else v for v in result.coherence], dtype=float), 0.0, 0.9999)
    h = 10 ** (db / 20) * np.exp(1j * np.radians(deg))
    keep = np.isfinite(f) & np.isfinite(h) & np.isfinite(g) & (g > 0)
    return f[keep], h[keep], np.sqrt(g[keep] / (1.0 - g[keep]))


def measured_params(
    result: IdentifyResult, plant: PlantModel, design: ControllerDesign, sample_rate: float
) -> dict[str, float]:
    """The parameters of ``plant`` (the model whose parameters it lays them over, under ``design`` at
    ``sample_rate`` Hz: the loop the identification ran) that ``result`` measured, SI units. ScenarioError
    naming ``identification`` when it gives none."""
    if result.parameters is not None:
        return dict(result.parameters.values)
    if plant.name not in MODAL_PLANTS:
        raise ScenarioError(
            "identification",
            f"a modal fit does not give the {plant.name} plant's parameters: fit them in the time domain "
            "(fit.parameters)",
        )
    if result.fit.of != "plant":
        raise ScenarioError(
            "identification",
            "its fit is of the closed loop, whose modes are the controller's doing: identify at the plant "
            "input, fit the plant (fit.of), or fit the plant's parameters (fit.parameters)",
        )
    start = _start(result, plant.name, plant.params)
    f, measured, w = _complex(result)
    if f.size < len(start):
        raise ScenarioError("identification", "too few frequencies of good coherence to fit the plant")
    names, direction = list(start), input_direction(plant)
    logs = np.array([not n.startswith("gain") for n in names])  # frequencies and dampings: in log

    def values(x: np.ndarray) -> dict[str, float]:
        return dict(zip(names, np.where(logs, np.exp(x), x).tolist(), strict=True))

    def residual(x: np.ndarray) -> np.ndarray:
        model = build_plant(plant.name, plant.params.model_copy(update=values(x)))
        r = (plant_response(model, design, sample_rate, direction, f) - measured) / measured * w
        return np.concatenate([r.real, r.imag])

    x0 = np.array(
        [np.log(max(start[n], 1e-12)) if log else start[n] for n, log in zip(names, logs, strict=True)]
    )
    return values(scipy.optimize.least_squares(residual, x0, x_scale="jac").x)
