"""Synthetic flight tests: the truth the estimator and modeler are checked against.

A nonlinear Schweizer 2-32 aerodynamic model through stall and post-stall
(:mod:`~ebm.flighttest.aero`), a 6-DOF quaternion truth simulator with trim
(:mod:`~ebm.flighttest.simulator`), the instrumentation with presampling
filter, noise, quantisation and calibration errors
(:mod:`~ebm.flighttest.sensors`), the paper's maneuvers flown by a pilot
model (:mod:`~ebm.flighttest.maneuvers`), concealed effects that plug in by
name (:mod:`~ebm.flighttest.effects`), and :func:`simulate_campaign`, which
puts it together (:mod:`~ebm.flighttest.campaign`).
"""
from .aero import TRUTH_AERO, SeparatedFlowAero, navion_aero, schweizer_2_32_aero
from .campaign import DEFAULT_MANEUVERS, Campaign, SimulatedManeuver, simulate_campaign
from .effects import EFFECTS, Effect, make_effect, parse_effect_spec
from .maneuvers import PAPER_CAMPAIGN, ManeuverProgram
from .sensors import SensorModel
from .simulator import SimConfig, SimulationError, TruthModel

__all__ = [
    "TRUTH_AERO", "SeparatedFlowAero", "navion_aero", "schweizer_2_32_aero",
    "DEFAULT_MANEUVERS", "Campaign", "SimulatedManeuver", "simulate_campaign",
    "EFFECTS", "Effect", "make_effect", "parse_effect_spec",
    "PAPER_CAMPAIGN", "ManeuverProgram", "SensorModel", "SimConfig", "SimulationError", "TruthModel",
]
