"""System identification: excitation signals, their injection into a closed loop, frequency-response
estimation, margins, and model fits (modal from a frequency response, plant parameters from a trace).

The same code serves offline runs on the simulation library (``stagelab identify``) and, later, a
live rig: nothing here knows about rigs or HTTP. docs/identification.md says how each estimate is made
and where it fails.
"""
