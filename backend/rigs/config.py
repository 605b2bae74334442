"""Service configuration: a TOML file of rigs, validated by pydantic, with a built-in default.

Each ``[[rigs]]`` entry is one of two kinds:

- a rig of the simulation library (:class:`RigConfig`): a plant behind a sensor model, run block by
  block by ``simulation.loop.Loop``. Its plant may be a hardware rig file's simulated plant
  (``plant = { rig = "thesis-piezo" }``), so that the thesis's parameter sets have one definition;
- a rig of the hardware layer (:class:`HardwareRigConfig`): ``file = "thesis-solenoid"`` (a built-in
  rig file of ``hardware/rigs``) or a path, optionally on other I/O (``io = "simulated"``) or at another
  target address (``address = "tcp://HOST:PORT"``). Its id, title, travel and initial position default
  to the file's.

A bad file raises :class:`ConfigError` naming the key, e.g. ``rigs.toml: rigs[a].sample_rate: ...``.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, PrivateAttr, ValidationError, field_validator, model_validator

from hardware.rigfile import BUILTIN, RigFile, load_rig
from hardware.rigfile import ConfigError as RigFileError
from simulation.catalog import ControllerChoice, PlantSpec, ScenarioError, check_rate, field_error, resolve
from simulation.params import Params, quantity
from simulation.scenario import SensorSpec


class ConfigError(ValueError):
    """A bad rig configuration; the message names the key."""


class LiveRigConfig(Params):
    """What every live rig of the service has: its id, travel, publishing block and captures."""

    id: str = Field(..., pattern=r"^[a-z0-9][a-z0-9-]{0,31}$", description="Rig id used in URLs")
    title: str = quantity("", "", "Human-readable name")
    block: float = quantity(
        0.01, "s", "Samples are computed and published in blocks of this duration", gt=0.0, le=0.1
    )
    initial_position: float = quantity(0.0, "m", "Position at rest when the rig starts")
    travel: tuple[float, float] = quantity(..., "m", "Travel limits: set points must lie within them")
    display_unit: Literal["m", "mm", "um", "nm"] = quantity(
        "mm", "", "Unit the front panel shows positions in"
    )
    capture_pre: float = quantity(0.02, "s", "Pre-trigger time of a capture", ge=0.0)
    capture_post: float = quantity(0.2, "s", "Post-trigger time of a capture", gt=0.0)
    settling_band: float = quantity(0.02, "1", "Settling band of a capture's metrics", gt=0.0, lt=1.0)

    @model_validator(mode="after")
    def _consistent(self) -> LiveRigConfig:
        if not self.travel[0] < self.travel[1]:
            raise ValueError("travel: the lower limit must be below the upper one")
        if not self.travel[0] <= self.initial_position <= self.travel[1]:
            raise ValueError("initial_position: must lie within travel")
        return self


class StuckCheck(Params):
    """The stuck-sensor check of a simulated rig (backend/rigs/simulated.py says how it decides)."""

    window: float = quantity(
        0.02, "s", "A reading unchanged this long while armed trips sensor_stuck (0: off)", ge=0.0, le=10.0
    )
    motion: float = quantity(
        1.0, "", "Output change (summed, plant input units) within the window that counts as driven", gt=0.0
    )
    push_pull: bool = quantity(
        False,
        "",
        "The two inputs are a push-pull pair: only their difference drives (a common change does not)",
    )


class RigConfig(LiveRigConfig):
    """A rig of the simulation library: a plant behind a sensor, its controller, sample rate and limits."""

    plant: PlantSpec
    controller: ControllerChoice
    sensor: SensorSpec = Field(default_factory=SensorSpec)
    stuck: StuckCheck = Field(default_factory=StuckCheck)
    sample_rate: float = quantity(..., "Hz", "Controller sample rate", gt=0.0, le=1e6)
    time_scale: float = quantity(
        1.0, "1", "Wall seconds per simulated second (10: ten times slower)", ge=1.0, le=1000.0
    )
    safe_outputs: list[float] = quantity(
        ..., "", "Outputs of a disarmed or tripped rig, in the plant's input units"
    )

    @field_validator("plant", mode="before")
    @classmethod
    def _plant_of_a_rig_file(cls, value: Any) -> Any:
        """``{ rig = NAME }``: the simulated plant of a hardware rig file (built-in name or path)."""
        if not (isinstance(value, dict) and "rig" in value):
            return value
        if set(value) != {"rig"} or not isinstance(value["rig"], str):
            raise ValueError('rig: give only the rig file\'s name or path, e.g. { rig = "thesis-piezo" }')
        try:
            return load_rig(value["rig"]).plant
        except RigFileError as e:
            raise ValueError(f"rig: {e}") from None


class HardwareRigConfig(LiveRigConfig):
    """A rig of the hardware layer: a rig file run by a Station (or a target) in the service."""

    file: str = quantity(..., "", "Built-in rig file name (hardware/rigs) or a path to a rig TOML file")
    io: Literal["simulated", "nidaqmx", "target"] | None = quantity(
        None, "", "Run on this I/O instead of the file's io.kind"
    )
    address: str | None = Field(
        None,
        pattern=r"^(tcp://[^:/]+:[0-9]{1,5}|serial:/.+)$",
        description="Target address instead of the file's io.target.address",
    )
    _rig: RigFile | None = PrivateAttr(None)

    @property
    def rig(self) -> RigFile:
        """The rig file with this entry's I/O and address applied."""
        assert self._rig is not None, "built by parse_rigs"
        return self._rig

    @property
    def io_kind(self) -> str:
        """The I/O the rig runs on."""
        return self.rig.io.kind


def _validated(model: type[LiveRigConfig], raw: dict[str, Any], label: str, source: str) -> Any:
    """``raw`` validated by ``model``; the ConfigError names ``rigs[label].key`` (a validator's own
    ``"key: message"`` included)."""
    try:
        return model.model_validate(raw)
    except ValidationError as e:
        error = field_error(e, f"rigs[{label}].")
        raise ConfigError(f"{source}: {error.field}: {error.detail}") from None


def _hardware(raw: dict[str, Any], label: str, source: str, base: Path) -> HardwareRigConfig:
    """A hardware entry: the file loaded, its I/O and address overridden, defaults taken from it."""
    name = raw.get("file")
    if not isinstance(name, str):
        raise ConfigError(f"{source}: rigs[{label}].file: must be a rig file name or path")
    where: str | Path = name if name in BUILTIN else base / name
    try:
        rig = load_rig(where)
    except RigFileError as e:
        raise ConfigError(f"{source}: rigs[{label}].file: {e}") from None
    label = str(raw.get("id", rig.id))
    defaults: dict[str, Any] = {"id": rig.id, "title": rig.title, "initial_position": rig.initial_position}
    if rig.interlocks.travel is not None:
        defaults["travel"] = rig.interlocks.travel
    config: HardwareRigConfig = _validated(HardwareRigConfig, {**defaults, **raw}, label, source)
    io = rig.io.model_copy(update={"kind": config.io or rig.io.kind})
    if config.address is not None:
        io = io.model_copy(update={"target": io.target.model_copy(update={"address": config.address})})
    config._rig = rig.model_copy(update={"id": config.id, "title": config.title, "io": io})
    return config


def parse_rigs(text: str, source: str = "rigs.toml", base: Path | None = None) -> list[LiveRigConfig]:
    """Parse and validate a rigs TOML document (rig file paths relative to ``base``, default the current
    folder); each simulated rig's plant and controller are built once as a check."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{source}: not valid TOML: {e}") from None
    unknown = sorted(set(data) - {"rigs"})
    if unknown:
        raise ConfigError(f"{source}: {unknown[0]}: unknown key (the file holds [[rigs]] entries)")
    raw = data.get("rigs")
    if not isinstance(raw, list) or not raw or not all(isinstance(r, dict) for r in raw):
        raise ConfigError(f"{source}: rigs: needs at least one [[rigs]] entry")
    rigs: list[LiveRigConfig] = []
    for index, entry in enumerate(raw):
        label = str(entry.get("id", index))
        if "file" in entry:
            rigs.append(_hardware(entry, label, source, base or Path.cwd()))
        else:
            rigs.append(_simulated(entry, label, source))
    seen: set[str] = set()
    for rig in rigs:
        if rig.id in seen:
            raise ConfigError(f"{source}: rigs[{rig.id}].id: duplicate rig id")
        seen.add(rig.id)
    return rigs


def _simulated(raw: dict[str, Any], label: str, source: str) -> RigConfig:
    rig: RigConfig = _validated(RigConfig, raw, label, source)
    try:
        plant, design = resolve(rig.plant, rig.controller)
        check_rate(design, rig.sample_rate)
    except ScenarioError as e:
        raise ConfigError(f"{source}: rigs[{rig.id}].{e.field}: {e.detail}") from None
    if len(rig.safe_outputs) != plant.n_inputs:
        raise ConfigError(
            f"{source}: rigs[{rig.id}].safe_outputs: needs {plant.n_inputs} values "
            f"({', '.join(plant.inputs)})"
        )
    return rig


def load_rigs(path: Path | None = None) -> list[LiveRigConfig]:
    """The rigs of ``path``, or the built-in default rigs."""
    if path is None:
        text = resources.files("backend.rigs").joinpath("default_rigs.toml").read_text()
        return parse_rigs(text, "default_rigs.toml")
    try:
        text = path.read_text()
    except OSError as e:
        raise ConfigError(f"{path}: cannot read: {e.strerror}") from None
    return parse_rigs(text, str(path), path.parent)
