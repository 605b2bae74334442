"""The identify contract's answer as typed models: ``stagelab identify`` prints it, a live rig's
identification (``GET /api/identifications/{id}``) carries it. Values that are not finite are None."""

from __future__ import annotations

from pydantic import BaseModel, Field

Numbers = list[float | None]


class Bode(BaseModel):
    """A response on the answer's frequencies."""

    magnitude_db: Numbers = Field(description="20 log10 |H|, dB")
    phase_deg: Numbers = Field(description="Unwrapped phase, deg")


class Mode(BaseModel):
    """One fitted second-order mode (or, with ``omega_n`` None, a real pole at ``rate``)."""

    omega_n: float | None = Field(description="Natural frequency, rad/s")
    zeta: float | None = Field(description="Damping ratio, 1")
    gain: float | None = Field(description="Static gain of the mode, unit of the fitted response")
    rate: float | None = Field(description="Time constant of a real pole, s")


class Fit(BaseModel):
    """The modal model fitted to one measured response."""

    of: str = Field(description="plant or closed_loop")
    dc_gain: float | None = Field(description="Unit of the fitted response")
    delay: float | None = Field(description="s")
    error: float | None = Field(description="Relative rms misfit over the band, 1")
    modes: list[Mode]


class Margins(BaseModel):
    """Stability margins of the measured loop gain."""

    gain_margin_db: float | None = Field(description="dB")
    phase_margin_deg: float | None = Field(description="deg")
    crossover_hz: float | None = Field(description="Hz")
    modulus_margin: float | None = Field(description="min |1 + L|, 1")


class PlantParameters(BaseModel):
    """The plant's own parameters fitted to the recorded time traces (time-domain least squares)."""

    values: dict[str, float] = Field(description="The fitted parameters, SI units (the plant's)")
    uncertainty: dict[str, float | None] = Field(description="Standard uncertainty of each, same unit")
    params: dict[str, object] = Field(
        description="Every plant parameter with the fitted ones: a scenario's or a rig file's plant.params"
    )
    residual_rms: float | None = Field(description="RMS of measured minus simulated position, m")
    signal_rms: float | None = Field(description="RMS of the measured position about its mean, m")


class Nominal(BaseModel):
    """The model's exact responses of the sampled loop (the rig's model of its plant; offline, the
    simulated plant itself), for comparison with the measured ones."""

    plant: Bode
    closed_loop: Bode


class IdentifyResult(BaseModel):
    """Measured responses on log-spaced frequencies, coherence, the fitted model and the margins."""

    frequencies: Numbers = Field(description="Hz")
    plant: Bode = Field(description="Position per scalar plant input (m per input unit)")
    closed_loop: Bode = Field(description="Position per set point, m/m")
    loop_gain: Bode
    sensitivity: Bode
    coherence: Numbers = Field(description="Of the closed loop, 0-1")
    fit: Fit
    fitted: Bode = Field(description="The fitted model's response (of the response ``fit.of``)")
    parameters: PlantParameters | None = Field(
        description="The plant's own parameters fitted in the time domain (None unless fit.parameters)"
    )
    nominal: Nominal
    margins: Margins
    tripped: bool = Field(description="The loop tripped during the excitation (what ran was used)")
    units: dict[str, str] = Field(description="The unit of each quantity")


class PredictedLoop(BaseModel):
    """A loop on the measured plant: its responses on the answer's frequencies and its margins."""

    loop_gain: Bode
    sensitivity: Bode
    closed_loop: Bode = Field(description="From the set point, m/m")
    margins: Margins


class Prediction(BaseModel):
    """Today's measured loop beside the loop a candidate controller would make with the measured plant."""

    frequencies: Numbers = Field(description="Hz")
    coherence: Numbers = Field(description="Of the identification the plant was measured in, 0-1")
    controller: dict[str, object] = Field(description="The candidate (name, params)")
    current: PredictedLoop = Field(description="As measured, with the controller of the identification")
    candidate: PredictedLoop
