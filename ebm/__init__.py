"""ebm: Estimation-Before-Modeling identification of nonlinear aircraft aerodynamics.

Sri-Jayantha & Stengel, "Determination of Nonlinear Aerodynamic Coefficients
Using the Estimation-Before-Modeling Method", J. Aircraft 25(9), 1988.

Modules, one per concept: :mod:`ebm.units`, :mod:`ebm.frames`,
:mod:`ebm.states`, :mod:`ebm.atmosphere`, :mod:`ebm.aircraft`,
:mod:`ebm.dynamics` (Eqs. 1-7), :mod:`ebm.measurements` (Eqs. 8-18),
:mod:`ebm.maneuver`, :mod:`ebm.subspaces` (Table 1), :mod:`ebm.flighttest`
(synthetic truth), :mod:`ebm.io` (files) and :mod:`ebm.cli`.
"""

__version__ = "0.1.0"
