"""Rig configuration: the thesis's two setups and a user's own stage; bad files name the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from hardware.build import build_io, build_station
from hardware.nidaq import NiDaqmx
from hardware.rigfile import BUILTIN, ConfigError, load_rig, parse_rig
from hardware.simdaq import SimulatedDaq

ROOT = Path(__file__).resolve().parents[2]
SOLENOID = (ROOT / "hardware" / "rigs" / "thesis-solenoid.toml").read_text()


def test_builtin_rigs_load_and_build() -> None:
    for name in BUILTIN:
        rig = load_rig(name)
        assert rig.id == name
        st = build_station(rig, kind="simulated")
        assert isinstance(st.io, SimulatedDaq)
        assert st.io.sample_rate == rig.sample_rate


def test_the_thesis_setups() -> None:
    sol = load_rig("thesis-solenoid")
    assert sol.sample_rate == 500.0 and sol.io.kind == "nidaqmx" and sol.io.timing == "software"
    assert [c.physical for c in sol.inputs] == ["ai0"] and [c.physical for c in sol.outputs] == ["ao0", "ao1"]
    assert sol.inputs[0].sensor.kind == "fotonic"
    assert isinstance(build_io(sol), NiDaqmx)  # nothing is imported or opened before start()
    pz = load_rig("thesis-piezo")
    assert pz.sample_rate == 10_000.0 and pz.io.kind == "target"
    sensor = pz.inputs[0].sensor
    assert sensor.kind == "capacitance" and sensor.sensitivity == 2.5e-6
    assert pz.outputs[0].amplifier.params().gain == 100.0 and pz.outputs[0].clamp == (-5.0, 5.0)
    with pytest.raises(ConfigError, match=r"io\.kind: a target runs its own loop"):
        build_station(pz)


def test_a_users_stage_from_a_file(tmp_path: Path) -> None:
    path = tmp_path / "mine.toml"
    path.write_text(
        (ROOT / "hardware" / "rigs" / "example-stage.toml").read_text().replace("example-stage", "mine")
    )
    rig = load_rig(path)
    assert rig.id == "mine" and rig.io.kind == "simulated"


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        (
            "clamp = [0.0, 10.0]          # V: a solenoid only pulls",
            "clamp = [10.0, 0.0]",
            "outputs[u1].clamp",
        ),
        (
            "safe = 0.0\nclamp = [0.0, 10.0]          # V",
            "safe = -1.0\nclamp = [0.0, 10.0]          # V",
            "outputs[u1].safe",
        ),
        ('kind = "nidaqmx"', 'kind = "labview"', "io.kind"),
        (
            'sensor = { kind = "fotonic", calibration = "thesis" }',
            'sensor = { kind = "fotonic", calibraton = "x" }',
            "inputs[fotonic].sensor.calibraton",
        ),
        (
            'sensor = { kind = "fotonic", calibration = "thesis" }',
            'sensor = { kind = "optical" }',
            "inputs[fotonic].sensor",
        ),
        ("sample_rate = 500.0", "sample_rate = -500.0", "sample_rate"),
        ('exclusive = [["u1", "u2"]]', 'exclusive = [["u1", "u3"]]', "interlocks.exclusive"),
        ('position_input = "fotonic"', 'position_input = "ade"', "interlocks.position_input"),
        ("travel = [-1.6e-3, 1.6e-3]", "travel = [1.6e-3, -1.6e-3]", "interlocks.travel"),
        (
            'controller = { name = "mrzvb", params = {} }',
            'controller = { name = "pid", params = {} }',
            "controller.name",
        ),
        ("coulomb = 0.72", "coulomb = -1.0", "plant.params.coulomb"),
        ("slew = 3000.0                # V/s", "slew = 0.0                # V/s", "outputs[u1].slew"),
        (
            "duty = { rated = 10.0, tau = 5.0, limit = 0.5 }\n\n[[outputs]]",
            "duty = { rated = 10.0, tau = 5.0, limit = 1.5 }\n\n[[outputs]]",
            "outputs[u1].duty.limit",
        ),
    ],
)
def test_bad_config_names_the_key(old: str, new: str, key: str) -> None:
    assert old in SOLENOID, old
    with pytest.raises(ConfigError) as e:
        parse_rig(SOLENOID.replace(old, new, 1), "rig.toml")
    assert str(e.value).startswith(f"rig.toml: {key}:"), str(e.value)


def test_wrong_number_of_outputs_and_unreadable_files(tmp_path: Path) -> None:
    start = SOLENOID.index('[[outputs]]\nname = "u2"')
    end = SOLENOID.index("[interlocks]")
    text = SOLENOID[:start] + SOLENOID[end:]
    with pytest.raises(ConfigError, match="outputs: dual_solenoid needs 2 outputs"):
        parse_rig(text.replace('exclusive = [["u1", "u2"]]', "exclusive = []"))
    with pytest.raises(ConfigError, match="not valid TOML"):
        parse_rig("id = ")
    with pytest.raises(ConfigError, match="cannot read"):
        load_rig(tmp_path / "missing.toml")


def test_emulate_target_verb_reports_a_bad_rig(capsys: pytest.CaptureFixture[str]) -> None:
    from backend.cli import main

    assert main(["emulate-target", "--rig", "no-such-rig.toml"]) == 2
    assert "error: no-such-rig.toml: cannot read" in capsys.readouterr().err
