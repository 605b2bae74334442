"""The live rig a configuration entry describes."""

from __future__ import annotations

from backend.rigs.config import HardwareRigConfig, LiveRigConfig, RigConfig
from backend.rigs.rig import Rig
from backend.rigs.simulated import SimulatedRig
from backend.rigs.station_rig import StationRig
from backend.rigs.target_rig import TargetRig


def build_rig(config: LiveRigConfig) -> Rig:
    """A simulated rig, a Station on simulated or NI-DAQmx I/O, or a target behind its link."""
    if isinstance(config, RigConfig):
        return SimulatedRig(config)
    assert isinstance(config, HardwareRigConfig)
    return TargetRig(config) if config.io_kind == "target" else StationRig(config)
