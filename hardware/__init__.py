"""Hardware layer: the I/O interface, drivers, calibrations, interlocks and the target link.

- :mod:`hardware.io`: the ``Io`` protocol (read, write, the sample clock, stop safely), in volts at
  the connector; channels, ticks, clocks.
- :mod:`hardware.calibration`: volts <-> SI units (Fotonic (6.1)/(6.2), ADE 3800 2.5 um/V,
  amplifiers) and the channel map.
- :mod:`hardware.simdaq`: the simulated stage behind ``Io``; :mod:`hardware.nidaq`: NI-DAQmx.
- :mod:`hardware.control`: a controller stepped on measurements from outside; controller images.
- :mod:`hardware.interlocks`: the gate in front of every output, trips, latches, watchdogs.
- :mod:`hardware.station`: one rig's per-sample pipeline.
- :mod:`hardware.rigfile`: rig TOML files; :mod:`hardware.build`: the I/O, controller and station they build.
- :mod:`hardware.link`: the target-link protocol, host driver, transports and emulator.

See docs/hardware.md and docs/target-link.md. ``hardware`` imports ``simulation``, never ``backend``.
"""
