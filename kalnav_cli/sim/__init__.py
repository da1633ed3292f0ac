"""Simulated Ackermann-car drives with exact ground truth and the sample vehicle's sensor log.

``simulate(scenario, seed)`` returns a :class:`SimResult` (long-format log, truth, metadata);
``SCENARIOS`` holds the built-in scenarios by name. numpy only: files are written by the io layer.
"""

from kalnav_cli.sim.route import DriveLimits, Leg, Wave, stop, straight, turn
from kalnav_cli.sim.scenario import FIELD_UNITS, Scenario, SensorSpec, Vehicle
from kalnav_cli.sim.scenarios import SAMPLE_SENSORS, SAMPLE_VEHICLE, SCENARIOS
from kalnav_cli.sim.simulate import TRUTH_COLUMNS, SimResult, simulate

__all__ = [
    "DriveLimits",
    "FIELD_UNITS",
    "Leg",
    "SAMPLE_SENSORS",
    "SAMPLE_VEHICLE",
    "SCENARIOS",
    "Scenario",
    "SensorSpec",
    "SimResult",
    "TRUTH_COLUMNS",
    "Vehicle",
    "Wave",
    "simulate",
    "stop",
    "straight",
    "turn",
]
