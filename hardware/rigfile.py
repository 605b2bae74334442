"""The rig file: one TOML file per rig chooses the I/O, channels, calibrations, limits and the default
controller; :func:`parse_rig` and :func:`load_rig` validate it into a :class:`RigFile`, which
:mod:`hardware.build` turns into I/O, a controller and a running :class:`~hardware.station.Station`.

The thesis's two setups are the built-in files ``thesis-solenoid`` (NI PCI-6024E at 500 Hz) and
``thesis-piezo`` (the C6416 DSP at 10 kHz behind the target link); ``example-stage`` is a user's own
stage on simulated I/O. A bad file raises :class:`ConfigError` whose message names the key, e.g.
``rig.toml: outputs[u1].clamp: the lower limit must be below the upper one``. See docs/hardware.md.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, ValidationError, model_validator

from simulation.catalog import ControllerChoice, PlantSpec, ScenarioError, check_rate, first_error, resolve
from simulation.instruments import AMPLIFIER_PRESETS, AmplifierParams, FotonicParams
from simulation.params import Params, quantity

BUILTIN = ("thesis-solenoid", "thesis-piezo", "example-stage")


class ConfigError(ValueError):
    """A bad rig file; the message names the key."""


Range = tuple[float, float]


def _ordered(name: str, r: Range | None) -> None:
    if r is not None and not r[0] < r[1]:
        raise ValueError(f"{name}: the lower limit must be below the upper one")


class FotonicSensorConfig(Params):
    """MTI-1000 Fotonic sensor: (6.1) and its inverse (6.2) or the exact inverse."""

    kind: Literal["fotonic"]
    forward: tuple[float, float, float, float] = FotonicParams().forward
    inverse: tuple[float, float, float, float] = FotonicParams().inverse
    half_travel: float = quantity(1.5e-3, "m", "Half the plunger travel, (7.1)", gt=0.0)
    calibration: Literal["thesis", "exact"] = quantity("thesis", "", "(6.2) as printed, or (6.1) inverted")

    def params(self) -> FotonicParams:
        """The simulation library's parameter model."""
        return FotonicParams(
            forward=self.forward,
            inverse=self.inverse,
            half_travel=self.half_travel,
            calibration=self.calibration,
        )


class CapacitanceSensorConfig(Params):
    """ADE 3800 capacitance sensor, 2.5 um/V; ``bandwidth = 0`` when the plant model already holds it."""

    kind: Literal["capacitance"]
    sensitivity: float = quantity(2.5e-6, "m/V", "Metres per volt", gt=0.0)
    resolution: float = quantity(1e-9, "m", "Position quantisation step (0: none)", ge=0.0)
    bandwidth: Literal[0, 10, 100, 1000, 5000] = quantity(
        1000, "Hz", "First-order bandwidth set by jumpers; 0: none added in simulation"
    )


class LinearSensorConfig(Params):
    """Any linear sensor: ``value = scale * volts + offset``."""

    kind: Literal["linear"]
    scale: float = quantity(..., "m/V", "SI units per volt")
    offset: float = quantity(0.0, "m", "Value at 0 V")

    @model_validator(mode="after")
    def _nonzero(self) -> LinearSensorConfig:
        if self.scale == 0:
            raise ValueError("scale: must be nonzero")
        return self


SensorConfig = Annotated[
    FotonicSensorConfig | CapacitanceSensorConfig | LinearSensorConfig, Field(discriminator="kind")
]


class InputConfig(Params):
    """One analog input."""

    name: str = Field(..., pattern=r"^[A-Za-z][A-Za-z0-9_-]{0,31}$", description="Channel name")
    physical: str = quantity(..., "", "Terminal on the device, e.g. ai0")
    range: Range = quantity((-10.0, 10.0), "V", "Converter input range")
    valid: Range | None = quantity(None, "V", "Readings outside this trip the rig (default: range)")
    bits: int = quantity(12, "bit", "Converter resolution (simulated)", ge=2, le=24)
    noise: float = quantity(0.0, "V", "White noise at the connector, rms (simulated)", ge=0.0)
    seed: int = quantity(0, "", "Noise seed (simulated)", ge=0)
    stuck_tolerance: float = quantity(0.0, "V", "Readings this close count as unchanged", ge=0.0)
    sensor: SensorConfig

    @model_validator(mode="after")
    def _ranges(self) -> InputConfig:
        _ordered("range", self.range)
        _ordered("valid", self.valid)
        return self


class DutyConfig(Params):
    """Coil duty limit: a first-order thermal model of the power fraction ``(u / rated)**2``."""

    rated: float = quantity(..., "V", "Voltage at which the coil dissipates its rated power", gt=0.0)
    tau: float = quantity(5.0, "s", "Thermal time constant", gt=0.0)
    limit: float = quantity(0.5, "1", "Trip above this filtered power fraction", gt=0.0, le=1.0)


class AmplifierConfig(Params):
    """An amplifier preset (``simulation.instruments.AMPLIFIER_PRESETS``) or its own values."""

    preset: Literal["trek_601c", "solenoid"] | None = quantity(None, "", "Preset name")
    gain: float | None = quantity(None, "V/V", "DC gain", gt=0.0)
    saturation: float | None = quantity(None, "V", "Output rails at +-saturation", gt=0.0)
    bandwidth: float | None = quantity(None, "Hz", "First-order bandwidth (None: static)", gt=0.0)

    def params(self) -> AmplifierParams:
        """The simulation library's amplifier parameters."""
        base = AMPLIFIER_PRESETS[self.preset] if self.preset else AMPLIFIER_PRESETS["solenoid"]
        changes = {k: v for k, v in (("gain", self.gain), ("saturation", self.saturation)) if v is not None}
        if self.bandwidth is not None:
            changes["bandwidth"] = self.bandwidth
        return base.model_copy(update=changes)


class OutputConfig(Params):
    """One analog output with its amplifier, calibration and limits."""

    name: str = Field(..., pattern=r"^[A-Za-z][A-Za-z0-9_-]{0,31}$", description="Channel name")
    physical: str = quantity(..., "", "Terminal on the device, e.g. ao0")
    range: Range = quantity((-10.0, 10.0), "V", "Converter output range")
    bits: int = quantity(12, "bit", "Converter resolution (simulated)", ge=2, le=24)
    amplifier: AmplifierConfig = Field(default_factory=AmplifierConfig)
    scale: float = quantity(1.0, "", "Plant units (V or m) per volt at the connector")
    safe: float = quantity(0.0, "V", "Output of a disarmed or tripped rig")
    clamp: Range | None = quantity(None, "V", "Output clamp (default: range)")
    slew: float | None = quantity(None, "V/s", "Slew limit (None: none)", gt=0.0)
    duty: DutyConfig | None = None

    @model_validator(mode="after")
    def _limits(self) -> OutputConfig:
        _ordered("range", self.range)
        _ordered("clamp", self.clamp)
        if self.scale == 0:
            raise ValueError("scale: must be nonzero")
        lo, hi = self.clamp or self.range
        if self.clamp and not (self.range[0] <= lo and hi <= self.range[1]):
            raise ValueError(f"clamp: [{lo}, {hi}] V must lie within the range {list(self.range)} V")
        if not lo <= self.safe <= hi:
            raise ValueError(f"safe: {self.safe} V must lie within the clamp [{lo}, {hi}] V")
        return self


class SimulatedConfig(Params):
    """Simulated I/O (also the target emulator's own I/O)."""

    latency: int = quantity(0, "", "Whole samples between a write and the plant seeing it", ge=0, le=1000)
    realtime: bool = quantity(False, "", "Pace the simulated clock to the wall clock")


class TargetConfig(Params):
    """The real-time target behind the link (docs/target-link.md)."""

    address: str = Field(
        "tcp://127.0.0.1:7700",
        pattern=r"^(tcp://[^:/]+:[0-9]{1,5}|serial:/.+)$",
        description="tcp://HOST:PORT or serial:/dev/ttyXXX",
    )
    baudrate: int = quantity(921600, "bit/s", "Serial baud rate", gt=0)
    telemetry_timeout: float = quantity(0.5, "s", "No telemetry for this long trips the host", gt=0.0)
    heartbeat: float = quantity(0.05, "s", "Host heartbeat period", gt=0.0)
    host_timeout: float = quantity(
        0.25, "s", "The target goes safe after this long without a host frame", gt=0.0
    )
    decimation: int = quantity(10, "", "Telemetry keeps every n-th sample", ge=1, le=65535)
    records: int = quantity(10, "", "Telemetry records per frame", ge=1, le=64)
    block: int = quantity(10, "", "Samples per paced block on the target", ge=1, le=10000)


class IoConfig(Params):
    """Which I/O the rig uses."""

    kind: Literal["simulated", "nidaqmx", "target"] = quantity(..., "", "simulated, nidaqmx or target")
    device: str = quantity("Dev1", "", "NI-DAQmx device name")
    timing: Literal["software", "hardware"] = quantity("software", "", "NI-DAQmx loop timing")
    timeout: float = quantity(1.0, "s", "NI-DAQmx read/write timeout", gt=0.0)
    simulated: SimulatedConfig = Field(default_factory=SimulatedConfig)
    target: TargetConfig = Field(default_factory=TargetConfig)


class InterlockSection(Params):
    """Limits that involve more than one channel, and the watchdogs."""

    position_input: str | None = quantity(None, "", "Input the controller measures (default: the first)")
    travel: Range | None = quantity(None, "m", "Travel limits of the position input")
    exclusive: list[tuple[str, str]] = quantity([], "", "Push-pull coil pairs, by output name")
    exclusive_above: float | None = quantity(None, "V", "Both coils of a pair above this at once trips")
    stuck_samples: int = quantity(0, "", "Input unchanged this long while outputs move trips (0: off)", ge=0)
    stuck_motion: float = quantity(1.0, "V", "Total output change that counts as moving", gt=0.0)
    loop_margin: float | None = quantity(None, "s", "A sample later than this trips (None: off)", gt=0.0)
    stall_timeout: float | None = quantity(
        None, "s", "No sample for this long trips (watchdog thread)", gt=0.0
    )

    @model_validator(mode="after")
    def _travel(self) -> InterlockSection:
        _ordered("travel", self.travel)
        return self


class RigFile(Params):
    """One rig."""

    id: str = Field(..., pattern=r"^[a-z0-9][a-z0-9-]{0,31}$", description="Rig id")
    title: str = quantity("", "", "Human-readable name")
    sample_rate: float = quantity(..., "Hz", "Loop sample rate", gt=0.0, le=1e6)
    block: int = quantity(1, "", "Samples per block: set points and switches apply at block boundaries", ge=1)
    initial_position: float = quantity(0.0, "m", "Position of the simulated plant at rest at start")
    plant: PlantSpec
    controller: ControllerChoice
    io: IoConfig
    inputs: list[InputConfig] = Field(..., min_length=1)
    outputs: list[OutputConfig] = Field(..., min_length=1)
    interlocks: InterlockSection = Field(default_factory=InterlockSection)

    @model_validator(mode="after")
    def _names(self) -> RigFile:
        for what, names in (
            ("inputs", [c.name for c in self.inputs]),
            ("outputs", [c.name for c in self.outputs]),
        ):
            for n in names:
                if names.count(n) > 1:
                    raise ValueError(f"{what}: duplicate channel name {n!r}")
        outs = [c.name for c in self.outputs]
        ins = [c.name for c in self.inputs]
        il = self.interlocks
        if il.position_input is not None and il.position_input not in ins:
            raise ValueError(f"interlocks.position_input: no input named {il.position_input!r}")
        for a, b in il.exclusive:
            for n in (a, b):
                if n not in outs:
                    raise ValueError(f"interlocks.exclusive: no output named {n!r}")
            if a == b:
                raise ValueError("interlocks.exclusive: a pair needs two different outputs")
        return self

    @property
    def position_index(self) -> int:
        """Index of the position input."""
        name = self.interlocks.position_input
        return 0 if name is None else [c.name for c in self.inputs].index(name)


def _key(loc: tuple[int | str, ...], data: dict[str, Any]) -> str:
    parts: list[str] = []
    node: Any = data
    for p in loc:
        if isinstance(p, int) and parts and parts[-1] in ("inputs", "outputs"):
            name = node[p].get("name", p) if isinstance(node, list) and p < len(node) else p
            parts[-1] = f"{parts[-1]}[{name}]"
        elif (
            isinstance(p, str)
            and p in ("fotonic", "capacitance", "linear")
            and parts
            and parts[-1] == "sensor"
        ):
            continue  # pydantic's union tag
        else:
            parts.append(str(p))
        node = node[p] if isinstance(node, (dict, list)) and _has(node, p) else None  # type: ignore[index]
    return ".".join(parts)


def _has(node: dict[str, Any] | list[Any], p: int | str) -> bool:
    if isinstance(node, dict):
        return p in node
    return isinstance(p, int) and p < len(node)


def parse_rig(text: str, source: str = "rig.toml") -> RigFile:
    """Parse and validate a rig file; the plant and the controller are built once as a check."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{source}: not valid TOML: {e}") from None
    try:
        rig = RigFile.model_validate(data)
    except ValidationError as e:
        loc, msg = first_error(e)
        raise ConfigError(f"{source}: {_key(loc, data)}: {msg}") from None
    try:
        plant, design = resolve(rig.plant, rig.controller)
        check_rate(design, rig.sample_rate)
    except ScenarioError as e:
        raise ConfigError(f"{source}: {e.field}: {e.detail}") from None
    if len(rig.outputs) != plant.n_inputs:
        raise ConfigError(
            f"{source}: outputs: {plant.name} needs {plant.n_inputs} outputs ({', '.join(plant.inputs)}), "
            f"got {len(rig.outputs)}"
        )
    return rig


def load_rig(name_or_path: str | Path) -> RigFile:
    """A built-in rig by name (``BUILTIN``) or a rig file by path."""
    if isinstance(name_or_path, str) and name_or_path in BUILTIN:
        text = resources.files("hardware.rigs").joinpath(f"{name_or_path}.toml").read_text()
        return parse_rig(text, f"{name_or_path}.toml")
    path = Path(name_or_path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ConfigError(f"{path}: cannot read: {e.strerror}") from None
    return parse_rig(text, str(path))
