"""The ``ebm`` command line.

``ebm simulate`` makes a synthetic flight-test campaign (the Schweizer 2-32 of
the paper by default) with its truth; later steps of the pipeline add their
own subcommands.  Errors are one line on stderr with a non-zero exit status
(2 for bad usage, 1 for anything else); no tracebacks.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from . import __version__
from .io import write_report
from .progress import Progress
from .regression import RegressionConfig
from .threads import one_blas_thread
from .units import display

__all__ = ["main", "build_parser"]

_DESCRIPTION = """\
Estimation-Before-Modeling (Sri-Jayantha & Stengel, J. Aircraft 1988): turn
flight-test logs of stalls, doublets and post-stall gyrations into nonlinear
aerodynamic models.  Units are SI inside; files say their units in brackets.

commands:
  simulate   make a synthetic flight-test campaign (logs + truth) to try the method on
  estimate   filter and smooth maneuver logs: states, forces, moments, sensor calibrations
  run        estimation, modeling and validation: logs in, coefficient tables and model out
  evaluate   evaluate an identified model (model.json) at points from a CSV file
  demo       simulate the default Schweizer 2-32 campaign and run it
  convert    convert maneuver logs between CSV, MATLAB .mat and Parquet
  import     import foreign flight-test recordings (MAT, ASCII, CSV) into Maneuver logs by a mapping file
  export     write an identified model as a JSBSim aircraft, or its tables as JSON or CSV

Maneuver logs may be CSV (Maneuver log v1), MATLAB .mat (v5-v7.2) or Parquet;
each is told by its content and held to the same rules (see 'ebm convert -h').
"""

_CONVERT_DESCRIPTION = """\
Convert maneuver logs between the formats ebm reads: CSV (Maneuver log v1),
MATLAB .mat (levels 5 to 7.2) and Parquet.  Each input is read and validated
as 'ebm run' reads it, told by its content; the output holds every channel in
SI units with its unit named, the metadata and the comments, so converting
back gives the same samples exactly.

MATLAB: one variable per channel, or one struct whose fields are the
channels; a 'units' struct (units.alpha_r = 'deg') or the unit in the name
(alpha_r_deg, V_kt, q_deg_s, ax_ft_s2); optional 'metadata' struct and
'comments'.  v7.3 (HDF5) files are not read: save with save(file, '-v7').
Parquet: a column per channel named as in the CSV header ('alpha_r [deg]') or
with the unit in the field metadata 'unit'; the schema metadata are the log's
metadata.  Channel names that are not MATLAB names cannot go into a .mat file.

  ebm convert flight.mat --out flight.csv
  ebm convert logs/ --to parquet --out logs-parquet/
"""

_IMPORT_DESCRIPTION = """\
Import flight-test recordings in their own layout into Maneuver log v1 CSV
files (OUT/<maneuver>.csv, SI units), through a mapping file (TOML or JSON)
that says how to read the files and which columns make which channel:

  version = 1
  [source]                  how to read a file (format told by its content)
  format = "auto"           auto | mat | ascii | csv
  columns = ["T", "AXCG", ...]   names of a 2-D MAT array's / header-less table's columns
  header_line = 4           or: the line of a text file that names the columns
  [time]
  from = "T"                the time column (or sample_rate_hz = 25)
  unit = "s"
  split_gap_seconds = 1.0   a larger time step starts a new maneuver
  [metadata]
  trim_seconds = 1.0        copied into every log
  [channels]                log channel = sign * sum(gain * column) + offset, in unit
  p  = { from = "PRGX", unit = "deg/s" }
  da = { from = { DAIL_R = 0.5, DAIL_L = -0.5 }, unit = "deg" }
  dr = { from = "DRUD", unit = "deg", sign = -1 }
  [[files]]                 per-file overrides, first glob match wins
  match = "flight_*.asc"
  channels.h = { from = "HQNH", unit = "m" }

Source columns no channel uses are kept as extra channels under their own
name (keep_unmapped = true, the default), except those listed in drop.  Each
log gets the metadata maneuver, source, source_variable, source_rows and
mapping.  Every key, its default and what is refused: docs/import.md; an
example for the DLR ATTAS recordings: examples/attas/mapping.toml.

A SOURCE folder contributes its files that a [[files]] entry matches and
those named *.mat, *.asc, *.txt, *.dat or *.csv.  A file that cannot be
imported is reported on one line and left out; the others are written, and
the exit status is 1.

  ebm import --map mapping.toml flights/*.mat --out logs/
"""

_BATCH_DESCRIPTION = """\
'ebm run' for a whole folder of maneuvers (thousands): each maneuver is
estimated in parallel, on a pool of local processes (--workers, default one
per core) or on a Dask distributed cluster (--scheduler ADDRESS of its
scheduler, e.g. tcp://10.0.0.5:8786; the logs travel with the tasks, so the
cluster's workers need no shared folder), then all of them are modeled and
validated here, as 'ebm run' does: the tables are the same as 'ebm run''s
on the same logs.

A file that cannot be read, a maneuver that cannot be estimated (whatever the
error) or whose filter diverges is reported and left out; the batch goes on,
and ends with a summary of every failure (which file, why) and exit status 1.
The exit status is 1 too when the model has no fit for some coefficient in any
subspace (it then is not flown; the reason is printed).

Writes the results folder of 'ebm run' (see 'ebm run --help'), without the
figures unless --figures, and without the diagnosis (run 'ebm diagnose OUT'
afterwards for it).
"""

_RUN_DESCRIPTION = """\
The whole EBM method on a set of maneuver logs of one aircraft:

1. estimation: each log is filtered and smoothed (see 'ebm estimate');
2. modeling: the smoothed coefficients CX..Cn of all healthy maneuvers are
   sorted into the alpha/beta subspaces of the paper's Table 1 (the aircraft
   file's grid; negative sideslip folded onto |beta| with the lateral
   quantities mirrored) and each coefficient is fitted per subspace by
   stepwise regression (alpha and beta always in where they are excited);
   --selection names the rule that admits a term: 'robust' (the default)
   tests it at 5 % with standard errors corrected for the autocorrelated
   residuals of each maneuver's samples and robust to a lack of fit that
   grows with a regressor, 'effective' likewise without the latter (both
   test the moments' damping and primary control terms, p_hat and da in Cl,
   q_hat and de in Cm, r_hat and dr in Cn, on their own, the other
   candidates against the best of many: --bonferroni-primary tests them
   alike), 'nominal' by the partial F
   against --f-enter / --f-remove, 'pse' by Morelli's predicted squared
   error, 'cv' by leave-one-maneuver-out prediction (see ebm.regression);
   --maneuver-offsets gives each maneuver its own offset in every fit, for
   maneuvers flown at trims, configurations or thrust the logs do not carry;
3. validation: the identified model flies each maneuver's logged controls
   from its smoothed initial state (6-DOF), and the predicted measurements are
   compared with the recording (RMS, Theil U, R^2 per channel).

Maneuvers named with --holdout are estimated and validated but not used for
modeling.  A maneuver that cannot be read or estimated, or whose filter
diverges, is reported and left out; the run goes on.  A subspace where alpha
and beta hardly move (less than --min-excitation times their estimation
sigma) is reported as poorly excited and not fitted; a validation flight that
leaves the envelope stops there and says when.  The exit status is 1 when a
maneuver was left out or the model has no fit for some coefficient anywhere
(then it is not flown); the results folder is written either way.

Writes the results folder
  OUT/smoothed/<maneuver>.csv     states, sigmas, alpha, beta, V, CX..Cn, CL, CD, p_hat..r_hat
  OUT/innovations/<maneuver>.csv  innovations and predicted sigmas per channel
  OUT/model.json                  the identified model (ebm evaluate reads it)
  OUT/coefficients.json           per subspace: bounds, samples, terms, values, standard errors
                                  (se corrected for the residuals' autocorrelation, se_nominal
                                  beside it), partial F, R^2, s^2, n_eff, regressor means
  OUT/validation.json             per maneuver and channel: RMS, Theil U, R^2
  OUT/coefficients.csv, OUT/validation.csv   the same two tables flat, one row per term / channel
  OUT/figures/*.png               the paper's figures 1-10 (and the diagnosis')
  OUT/report.html                 all of it on one self-contained page (figures embedded; open it in a browser)
  OUT/inputs/, OUT/run.json       the logs (bytes unchanged), the aircraft file and the settings
  OUT/diagnosis.json              the diagnosis of missing physics (see 'ebm diagnose';
                                  --no-diagnose skips it), augmented/<effect>/ per claimed effect
"""

_DIAGNOSE_DESCRIPTION = """\
Find the physics the identified model left out, from a results folder of
'ebm run' (which keeps its inputs in inputs/ and run.json).

The run is repeated from its inputs; then:
1. locate: where the filter's innovations are biased, coloured or out of
   their chi-square bounds (maneuver, channel, time window), which subspace
   fits lack fit, which validation channels depart, each with a p-value;
2. test each hypothesis of the library: fit its physical parameters by
   maximum likelihood, with standard errors and a likelihood-ratio test
   against "no such effect":
     vane-lag          air-data vanes that read late (tau [s])
     accel-lever-arm   accelerometer elsewhere than the file says (dx dy dz [m])
     structural-mode   a lightly damped structural mode in az (f_n [Hz],
                       zeta [-], rms [m/s^2])
     engine-gyro       a rotating engine's angular momentum (H [kg m^2/s])
     ixz-error         a product of inertia off the file's (dIxz [kg m^2])
     unlogged-input    a force/moment following a log channel the model does
                       not use, e.g. an undeclared thrust (kX kZ kM per unit)
     step-input        an input no channel records, switched in steps (a
                       spoiler, airbrake, flap): dCL dCD dCm while deployed,
                       and the deployment windows of each maneuver
     separation-lag    dynamic-stall hysteresis in lift and pitching moment
                       (tau1 tau2 [c/V])
3. claim an effect only when the test is significant (p < 0.001) and the
   augmentation removes at least 15 % of the held-out mismatch beyond the
   noise (fitted on the modeled maneuvers, judged on the held-out ones and,
   for the mass-property and unlogged-input hypotheses, by a 4-fold
   cross-validation over the modeled maneuvers); claims are made one at a
   time, each later hypothesis tested with the earlier claims applied;
4. significant mismatches that no claimed effect acts on are reported as
   unexplained, and for the coefficient fits among them a sparse search of
   the residual over a term library shows the best few terms.

Writes RESULTS_DIR/diagnosis.json (findings with parameters, statistics,
held-out error before and after; the located evidence; the unexplained
mismatches and terms), figures/diagnosis-*.png (residuals before and after
with the located windows shaded; hysteresis loops for separation-lag)
and, per claimed effect, augmented/<effect>/ (aircraft.json, model.json,
validation.json of the run repeated with the claims so far, and logs/ with
the channel a step input adds, its inferred schedule; not for separation-lag,
whose state model.json cannot hold yet: its fitted lift model is in the
finding).
"""

_EVALUATE_DESCRIPTION = """\
Evaluate an identified model at the points of a CSV file.

POINTS holds one point per row: alpha and beta (beta = asin(v/V)), the
dimensionless rates p_hat, q_hat, r_hat (alpha_dot_hat optional, default 0)
and the controls the model uses, in rad unless a unit is given in brackets
('alpha [deg]').  OUT gets the input columns and CX CY CZ Cl Cm Cn CL CD.
"""

_EXPORT_DESCRIPTION = """\
Write an identified model (model.json of 'ebm run') as tables over angle of
attack and sideslip, or as a JSBSim aircraft that flies them.

Each body-axis coefficient CX CY CZ (x forward, y right, z down) and Cl Cm Cn
(about the aircraft's aero_reference) is written as
    C = C_0(alpha, beta) + sum_v dC/dv(alpha, beta) * v
over the rates p_hat = p b/2V, q_hat = q c/2V, r_hat = r b/2V, alpha_dot_hat =
alpha_dot c/2V and the controls [rad] the model uses (the model's fits are
linear in them).  The breakpoints are the subspace edges and centres and zero
sideslip, refined (--refine-alpha, --refine-beta), over the model's alpha range
and beta in [-max, +max] (a folded model's mirror applied); where the model
steps across a line (a subspace without a fit handing over, zero sideslip) a
breakpoint pair 1e-7 rad apart holds the step.  Between breakpoints the tables
are bilinear, beyond the ends held.  The tables equal the model where every
rate and control lies inside all subspaces' factor bounds (the "linear range"
the files give; beyond it the model clamps a term and the tables do not).

--format jsbsim   DIR/aircraft/<name>/<name>.xml, for jsbsim.FGFDMExec(root_dir=DIR)
                  .load_model('<name>'): metrics (wing area, span, chord, AERORP at
                  the aero_reference, CG at the origin), mass_balance (mass, Ixx Iyy
                  Izz Ixz), no propulsion or ground contact (a glider in the air), and
                  the aerodynamics.  Set the controls [rad] through the properties
                    fcs/ebm-de-rad   elevator, trailing edge down positive
                    fcs/ebm-da-rad   aileron, right aileron down positive
                    fcs/ebm-dr-rad   rudder, trailing edge left positive
                    fcs/ebm-<d...>-rad  any other control of the model
                  The rates are computed from velocities/p-aero-rad_sec,
                  aero/alphadot-rad_sec, aero/bi2vel, aero/ci2vel (aero/ebm/<rate>).
                  Needs the aircraft's mass, inertia and geometry: --aircraft, else
                  the results folder's inputs/aircraft.json next to MODEL, else the
                  built-in aircraft the model names.
--format json     DIR/aero_tables.json: breakpoints [rad], variables (definition,
                  unit, linear range; null = unbounded), per coefficient C_0 and one
                  table per variable as lists of alpha rows.
--format csv      DIR/CX.csv ... DIR/Cn.csv, one per coefficient in long format:
                  alpha [rad], beta [rad], <C>_0, <C>_<variable> (per unit rate, per
                  rad of a control), one row per breakpoint pair; '#' metadata first.

  ebm export results/model.json --format jsbsim --out jsbsim-model
"""

_DEMO_DESCRIPTION = """\
Simulate the default Schweizer 2-32 campaign (the paper's 15 maneuvers and an
all-attitude loop, see 'ebm simulate') into OUT/campaign, then run the whole
method on its logs into OUT/results (see 'ebm run'), holding out one stall
for validation, and diagnoses it (see 'ebm diagnose'; the default campaign
hides no effect, so none should be claimed).  Prints the Table-1 sample
counts, a short comparison of identified and true derivatives, and where the
results are.
"""

_ESTIMATE_DESCRIPTION = """\
Step one of EBM: estimate the 38 states of each maneuver (velocities, rates,
attitude quaternion, altitude, the specific forces and moments X Y Z L M N as
third-order Gauss-Markov processes, gyro biases and vane calibrations) with an
extended Kalman-Bucy filter and a modified Bryson-Frazier smoother.

The initial condition comes from the trim segment at the start of each log
('# trim_seconds:' metadata, default 2 s); the tuning is the same for every
maneuver, from the aircraft file's sensor sigmas and its 'filter' section.

Writes
  OUT/smoothed/<maneuver>.csv     t, every state by name, sigma_<name>, alpha, beta, V
  OUT/innovations/<maneuver>.csv  t, per channel the innovation and its predicted sigma
and prints per maneuver: samples, innovation RMS per channel over its
predicted sigma (1 for a consistent filter), the estimated sensor
calibrations with their sigma, and the health verdict.  A maneuver whose
innovations stay outside their chi-square bound for longer than the aircraft
file's filter.divergence_seconds (default 2 s) is reported as diverged (with
the time and channel) and gets no smoothed file.  The exit status is 1 when
any maneuver diverged or could not be read.
"""

_SIMULATE_DESCRIPTION = """\
Simulate a flight-test campaign and write it as an aircraft would bring it home.

The default campaign is the paper's: elevator pumping (short period), aileron
and rudder pumping (Dutch roll), rudder pumping, and twelve random three-axis
maneuvers into the stall, seven with post-stall gyrations; then an inside loop
through 90 deg pitch that Euler-angle code cannot follow.  Each maneuver is
about 25 s after a 3 s trim segment, sampled at 20 Hz through the paper's
6.5 Hz Bessel presampling filter with 12-bit quantisation, noise of the
aircraft file's sigmas, gyro biases and vane scale and bias errors.

Writes
  OUT/aircraft.json         the Aircraft file v1 the logs belong to
  OUT/logs/NN-<name>.csv    Maneuver log v1 files (SI units in the header)
  OUT/truth/NN-<name>.csv   true states (every estimation state by name),
                            coefficients CX..Cn, CL, CD, alpha, beta, ... at the samples
  OUT/truth/campaign.json   seed, concealed effects, truth parameters, calibrations,
                            noise levels and the Table-1 sample counts
and prints the number of samples in each alpha/beta subspace of Table 1.

Concealed effects (--effect) change only the truth; the aircraft file and the
logs' metadata do not mention them.  Everything follows from --seed.
"""


class _Formatter(argparse.RawDescriptionHelpFormatter):
    pass


def build_parser() -> argparse.ArgumentParser:
    from .builtin_aircraft import BUILTIN_AIRCRAFT, DEFAULT_AIRCRAFT
    from .flighttest import DEFAULT_MANEUVERS, EFFECTS, TRUTH_AERO

    parser = argparse.ArgumentParser(prog="ebm", description=_DESCRIPTION, formatter_class=_Formatter)
    parser.add_argument("--version", action="version", version=f"ebm {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    def _params(cls):
        return ", ".join(f"{k}={v:g} {cls.units.get(k, '')}".strip() for k, v in cls.defaults.items())

    effects_help = "; ".join(f"{name} ({_params(cls)}): {cls.description}" for name, cls in EFFECTS.items())
    s = sub.add_parser("simulate", help="make a synthetic flight-test campaign", description=_SIMULATE_DESCRIPTION, formatter_class=_Formatter)
    s.add_argument("--aircraft", default=DEFAULT_AIRCRAFT, metavar="NAME|FILE",
                   help=f"built-in aircraft ({', '.join(BUILTIN_AIRCRAFT)}) or an Aircraft file v1 (JSON); default {DEFAULT_AIRCRAFT}")
    s.add_argument("--aero", choices=sorted(TRUTH_AERO), default=None,
                   help="truth aerodynamic model (default: the built-in aircraft's own; schweizer-2-32 for a file)")
    s.add_argument("--seed", type=int, default=0, help="seed of every random choice: inputs, calibrations, noise (default 0)")
    s.add_argument("--maneuvers", type=int, default=DEFAULT_MANEUVERS, metavar="N",
                   help=f"number of maneuvers: the first N of the paper's 15 and the loop; more adds random and stall maneuvers (default {DEFAULT_MANEUVERS})")
    s.add_argument("--effect", action="append", default=[], metavar="NAME[:param=value,...]",
                   help=f"concealed effect in the truth, repeatable. Effects: {effects_help}")
    s.add_argument("--noise-scale", type=float, default=1.0, help="factor on the aircraft file's sensor sigmas; 0 for noise-free logs (default 1)")
    s.add_argument("--no-quantization", action="store_true", help="skip the 12-bit quantisation")
    s.add_argument("--no-presample-filter", action="store_true", help="skip the 6.5 Hz Bessel presampling filter")
    s.add_argument("--out", required=True, metavar="DIR", help="output folder")
    s.add_argument("--force", action="store_true", help="replace the logs and truth of an earlier run in DIR")
    s.add_argument("--quiet", action="store_true", help="print only errors")
    s.set_defaults(func=_simulate)

    def log_command(name, help_, description, func, force_help, quiet_help):
        """A subcommand over maneuver logs: LOG..., --aircraft, --out, --force, --quiet."""
        c = sub.add_parser(name, help=help_, description=description, formatter_class=_Formatter)
        c.add_argument("logs", nargs="+", metavar="LOG",
                       help="maneuver log files (CSV, MATLAB .mat or Parquet), or folders of them")
        c.add_argument("--aircraft", required=True, metavar="NAME|FILE",
                       help=f"Aircraft file v1 (JSON) the logs belong to, or a built-in aircraft ({', '.join(BUILTIN_AIRCRAFT)})")
        c.add_argument("--out", required=True, metavar="DIR", help="output folder")
        c.add_argument("--force", action="store_true", help=force_help)
        c.add_argument("--quiet", action="store_true", help=quiet_help)
        c.set_defaults(func=func)
        return c

    log_command("estimate", "filter and smooth maneuver logs", _ESTIMATE_DESCRIPTION, _estimate,
                "replace smoothed and innovations files of an earlier run in DIR", "print only errors and diverged maneuvers")
    r = log_command("run", "estimation, modeling and validation", _RUN_DESCRIPTION, _run,
                    "replace the results of an earlier run in DIR", "print only errors")
    r.add_argument("--holdout", nargs="+", default=[], metavar="NAME", help="maneuvers to validate on but not model")
    r.add_argument("--no-figures", action="store_true", help="skip the figures (faster)")
    r.add_argument("--no-diagnose", action="store_true",
                   help="skip the diagnosis of missing physics (run it later with 'ebm diagnose OUT')")
    rc = RegressionConfig()
    _selection_option(r)
    r.add_argument("--f-enter", type=float, default=None, metavar="F",
                   help=f"the 'nominal' rule's partial F a candidate term needs to enter a fit (default {rc.f_enter:g}); "
                        "given without --selection, it selects that rule")
    r.add_argument("--f-remove", type=float, default=None, metavar="F",
                   help=f"the 'nominal' rule's partial F below which a selected term leaves (default {rc.f_remove:g}; "
                        "must be below --f-enter); given without --selection, it selects that rule")
    r.add_argument("--max-lack-of-fit", type=float, default=rc.max_lack_of_fit, metavar="RATIO",
                   help=f"residual s / estimation sigma above which a fit is flagged as lacking fit (default "
                        f"{rc.max_lack_of_fit:g})")
    r.add_argument("--min-excitation", type=float, default=rc.min_excitation, metavar="RATIO",
                   help=f"spread of alpha (beta) in a subspace over its estimation sigma below which the variable "
                        f"counts as not excited and its derivatives are not fitted there (default {rc.min_excitation:g}; "
                        f"0 turns the check off)")

    b = sub.add_parser("batch", help="estimate a folder of maneuvers in parallel (processes or Dask), then model them",
                       description=_BATCH_DESCRIPTION, formatter_class=_Formatter)
    b.add_argument("logs", nargs="+", metavar="LOGDIR", help="folders of maneuver logs (CSV, MATLAB .mat or Parquet), or log files")
    b.add_argument("--aircraft", required=True, metavar="NAME|FILE",
                   help=f"Aircraft file v1 (JSON) the logs belong to, or a built-in aircraft ({', '.join(BUILTIN_AIRCRAFT)})")
    b.add_argument("--out", required=True, metavar="DIR", help="output folder")
    where = b.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, metavar="N",
                       help="local worker processes (default: one per core this process may use)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="a Dask distributed scheduler (tcp://host:8786): estimate on its cluster instead")
    b.add_argument("--holdout", nargs="+", default=[], metavar="NAME", help="maneuvers to validate on but not model")
    b.add_argument("--figures", action="store_true", help="also draw the figures (slow for thousands of maneuvers)")
    _selection_option(b)
    b.add_argument("--force", action="store_true", help="replace the results of an earlier run in DIR")
    b.add_argument("--quiet", action="store_true", help="print only errors and the failure summary")
    b.set_defaults(func=_batch)

    v = sub.add_parser("evaluate", help="evaluate a model at points", description=_EVALUATE_DESCRIPTION, formatter_class=_Formatter)
    v.add_argument("model", metavar="MODEL", help="model.json of an 'ebm run'")
    v.add_argument("--points", required=True, metavar="POINTS", help="CSV file of points")
    v.add_argument("--out", required=True, metavar="OUT", help="CSV file to write")
    v.add_argument("--force", action="store_true", help="replace OUT if it exists")
    v.set_defaults(func=_evaluate)

    ex = sub.add_parser("export", help="write a model as a JSBSim aircraft or as JSON/CSV tables",
                        description=_EXPORT_DESCRIPTION, formatter_class=_Formatter)
    ex.add_argument("model", metavar="MODEL", help="model.json of an 'ebm run'")
    ex.add_argument("--format", required=True, choices=("jsbsim", "json", "csv"), help="what to write (see above)")
    ex.add_argument("--out", required=True, metavar="DIR", help="output folder")
    ex.add_argument("--aircraft", default=None, metavar="NAME|FILE",
                    help=f"the aircraft's mass, inertia and geometry for --format jsbsim: an Aircraft file v1 or a "
                         f"built-in aircraft ({', '.join(BUILTIN_AIRCRAFT)}); default: inputs/aircraft.json beside "
                         "MODEL, else the built-in aircraft the model names")
    ex.add_argument("--name", default=None, help="JSBSim aircraft name (default: from the model's aircraft name)")
    ex.add_argument("--refine-alpha", type=int, default=4, metavar="N",
                    help="alpha steps between subspace edges and centres (default 4)")
    ex.add_argument("--refine-beta", type=int, default=2, metavar="N",
                    help="beta steps between subspace edges and centres (default 2)")
    ex.add_argument("--force", action="store_true", help="replace what an earlier export wrote in DIR")
    ex.set_defaults(func=_export)

    cv = sub.add_parser("convert", help="convert maneuver logs between CSV, MAT and Parquet",
                        description=_CONVERT_DESCRIPTION, formatter_class=_Formatter)
    cv.add_argument("logs", nargs="+", metavar="LOG", help="maneuver log files (any format), or folders of them")
    cv.add_argument("--out", required=True, metavar="FILE|DIR",
                    help="the file to write (one LOG; its suffix .csv, .mat, .parquet or .pq gives the format), "
                         "or a folder for LOG.<format>")
    cv.add_argument("--to", choices=("csv", "mat", "parquet"), default=None,
                    help="the format to write into the --out folder (needed when --out is a folder)")
    cv.add_argument("--aircraft", default=None, metavar="NAME|FILE",
                    help="the aircraft file whose controls (d<name>) the logs carry; default: de, da, dr only")
    cv.add_argument("--force", action="store_true", help="replace files that exist")
    cv.add_argument("--quiet", action="store_true", help="print only errors")
    cv.set_defaults(func=_convert)

    im = sub.add_parser("import", help="import foreign recordings (MAT, ASCII, CSV) by a mapping file",
                        description=_IMPORT_DESCRIPTION, formatter_class=_Formatter)
    im.add_argument("sources", nargs="+", metavar="SOURCE", help="recordings to import, or folders of them")
    im.add_argument("--map", required=True, metavar="MAP", help="the mapping file (.toml or .json)")
    im.add_argument("--out", required=True, metavar="DIR", help="output folder for the Maneuver log v1 files")
    im.add_argument("--force", action="store_true", help="replace logs of the same name in DIR")
    im.set_defaults(func=_import)

    d = sub.add_parser("demo", help="simulate the default campaign and run it", description=_DEMO_DESCRIPTION, formatter_class=_Formatter)
    d.add_argument("--out", default="demo-output", metavar="DIR", help="output folder (default demo-output)")
    d.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")
    d.add_argument("--force", action="store_true", help="replace an earlier demo in DIR")
    d.add_argument("--quiet", action="store_true", help="no progress bars (the summary is still printed)")
    d.set_defaults(func=_demo)

    dg = sub.add_parser("diagnose", help="find the physics the model left out", description=_DIAGNOSE_DESCRIPTION,
                        formatter_class=_Formatter)
    dg.add_argument("results", metavar="RESULTS_DIR", help="results folder of 'ebm run' (it keeps its inputs)")
    dg.add_argument("--hypotheses", nargs="+", default=None, metavar="NAME",
                    help="test only these (default: the whole library)")
    dg.add_argument("--no-figures", action="store_true", help="skip the figures")
    dg.add_argument("--force", action="store_true", help="replace an earlier diagnosis.json and augmented/")
    dg.add_argument("--quiet", action="store_true", help="print only errors (no progress, no summary)")
    dg.set_defaults(func=_diagnose)

    env = ("Settings come from the environment: EBM_DATABASE_URL (default sqlite:///<EBM_DATA_DIR>/ebm.sqlite3), "
           "EBM_DATA_DIR (default ./ebm-data), EBM_MAX_UPLOAD_BYTES, EBM_LEASE_SECONDS, EBM_MAX_ATTEMPTS.")
    sv = sub.add_parser("serve", help="run the web service (API + one embedded worker)", formatter_class=_Formatter,
                        description="Run the flight-test processing service: the REST API under /api/v1 (docs at "
                                    "/docs) and, unless --no-worker, one worker thread that runs the queued "
                                    "estimation and modeling jobs. The database is brought to the current schema "
                                    "on start.\n\n" + env)
    sv.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1; 0.0.0.0 for all)")
    sv.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    sv.add_argument("--no-worker", action="store_true", help="API only; run 'ebm worker' processes for the jobs")
    sv.set_defaults(func=_serve)
    wk = sub.add_parser("worker", help="run a job worker for the service's queue", formatter_class=_Formatter,
                        description="Claim and run queued jobs until interrupted (several may run side by side, on "
                                    "the service's database).\n\n" + env)
    wk.add_argument("--once", action="store_true", help="run the jobs queued now, then exit")
    wk.set_defaults(func=_worker)
    tk = sub.add_parser("token", help="make API tokens", formatter_class=_Formatter,
                        description="Bearer tokens for the service. The token is printed once; only its SHA-256 is "
                                    "stored.\n\n" + env)
    tks = tk.add_subparsers(dest="token_command", metavar="ACTION", required=True)
    tc = tks.add_parser("create", help="make a token and print it")
    tc.add_argument("--role", required=True, choices=("reader", "uploader", "admin"),
                    help="reader: GET only; uploader: + upload logs, create campaigns, start models; "
                         "admin: + register aircraft")
    tc.add_argument("--label", default="", help="who or what the token is for")
    tc.add_argument("--team", default=None, metavar="NAME",
                    help="the token's team: it sees its team's campaigns and those of no team, and the campaigns it "
                         "makes belong to its team; without --team it sees only campaigns of no team (an admin "
                         "token without a team sees every campaign)")
    tc.set_defaults(func=_token_create)
    return parser


def _diagnose(args) -> int:
    from .hypotheses import LIBRARY
    from .io import aircraft_files_for, read_inputs
    from .pipeline import run

    root = Path(args.results)
    if not root.is_dir():
        raise _UsageError(f"{root}: no such results folder")
    unknown = [h for h in (args.hypotheses or ()) if h not in LIBRARY]
    if unknown:
        raise _UsageError(f"--hypotheses {', '.join(unknown)}: unknown (library: {', '.join(LIBRARY)})")
    _prepare_out(root, ("diagnosis.json", "augmented"), args.force)
    aircraft, logs, holdout, reg = read_inputs(root)
    own, _ = aircraft_files_for(logs, root / "inputs" / "aircraft.json")
    config = RegressionConfig(**reg)
    say = (lambda *a: None) if args.quiet else print
    say(f"re-running {len(logs)} maneuvers of {aircraft.name} from {root / 'inputs'}")
    with Progress(quiet=args.quiet) as progress:
        result = run(logs, aircraft, holdout, config=config, progress=progress, aircraft_for=own)
        _diagnose_and_report(result, root, not args.no_figures, say, config, args.hypotheses, progress)
    say(f"report: {write_report(root, result)}")
    return 0


def _diagnose_and_report(result, out: Path, figures: bool, say, config, hypotheses=None, progress=None) -> None:
    from .diagnosis import DiagnosisConfig, augmented_runs, diagnose
    from .io import write_diagnosis

    t0 = time.perf_counter()
    dcfg = DiagnosisConfig() if hypotheses is None else DiagnosisConfig(hypotheses=tuple(hypotheses))
    say("\ndiagnosis (hypotheses fitted on the modeled maneuvers, judged on held-out ones):")
    d = diagnose(result, dcfg, progress=progress)
    aug = augmented_runs(result, d, config, progress=progress)
    if progress is not None:
        progress.close()
    write_diagnosis(out, d, result, aug, figures=figures)
    say(f"done in {time.perf_counter() - t0:.0f} s")
    for f in d.findings:
        pars = ", ".join(f"{k} = {v['value']:.4g} +- {v['se']:.2g} {v['unit']}" for k, v in f.fit.parameters().items())
        verdict = "CLAIMED" if f.claimed else "not claimed"
        detail = f" ({f.fit.message})" if f.fit.message else ""
        say(f"  {f.rank}. {f.effect:16s} {verdict:12s} {pars or 'nothing to fit'}{detail}; LR {f.fit.lr:.1f} "
            f"(p {f.fit.p_value:.2g}), held-out {f.layer} error {-100 * f.improvement:+.0f} %")
    if not d.claimed:
        say("  no effect claimed")
    if d.unexplained:
        say(f"  unexplained: {len(d.unexplained)} significant mismatches no claimed effect acts on (diagnosis.json)")
        for r in d.unexplained_terms:
            found = ", ".join(f"{n} ({v:+.3g}, F {F:.0f})" for n, v, F in r.terms) or "no term of the library helps"
            say(f"    {r.coefficient} in {r.subspace}: lack of fit {r.lack_of_fit_before:.1f} -> "
                f"{r.lack_of_fit_after:.1f} with {found}")
    say(f"  -> {out / 'diagnosis.json'}" + (f", augmented models in {out / 'augmented'}" if aug else ""))


def _service_db():
    from pydantic import ValidationError
    from sqlalchemy.exc import OperationalError

    from service.db import SchemaError, database_label, error_line, make_engine, make_sessionmaker, migrate
    from service.settings import Settings

    try:
        settings = Settings()
    except ValidationError as e:
        raise _UsageError("; ".join(f"EBM_{'_'.join(map(str, err['loc'])).upper() or 'SETTINGS'}: {err['msg']}"
                                    for err in e.errors())) from None
    engine = make_engine(settings)
    try:
        migrate(engine)
    except SchemaError as e:
        raise _UsageError(str(e)) from None
    except OperationalError as e:
        raise _UsageError(f"cannot open the database {database_label(settings)}: {error_line(e)}") from None
    return settings, engine, make_sessionmaker(engine)


def _serve(args) -> int:
    import uvicorn

    from service.app import create_app

    # migrate, or refuse a database of a newer schema, with a one-line message before the server starts
    # (inside uvicorn a start-up error is only logged)
    settings, engine, _ = _service_db()
    engine.dispose()
    from service.db import database_label

    print(f"ebm serve: http://{args.host}:{args.port}/api/v1 (docs /docs), database {database_label(settings)}, "
          f"{'no worker' if args.no_worker else 'one embedded worker'}", flush=True)
    uvicorn.run(create_app(settings, embedded_worker=not args.no_worker), host=args.host, port=args.port,
                log_level="info")
    return 0


def _worker(args) -> int:
    import logging
    import threading

    from service.worker import Worker

    settings, engine, sessions = _service_db()  # before logging is set up: the migration's INFO lines are noise
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    from service.db import database_label

    w = Worker(settings, sessions)
    print(f"ebm worker {w.worker_id}: database {database_label(settings)}", flush=True)
    if args.once:
        print(f"ran {w.drain()} jobs")
        return 0
    stop = threading.Event()
    try:
        w.run_forever(stop)
    except KeyboardInterrupt:
        stop.set()
    return 0


def _token_create(args) -> int:
    from service.auth import check_team, create_token
    from service.models import Role

    try:
        check_team(args.team)
    except ValueError as e:
        raise _UsageError(f"--team: {e}") from None
    _, engine, sessions = _service_db()
    with sessions() as s:
        token = create_token(s, Role(args.role), args.label, team=args.team)
    engine.dispose()
    print(token)
    return 0


def _log_paths(items) -> list[Path]:
    from .io.formats import LOG_FORMATS

    paths: list[Path] = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            found = sorted(f for f in p.iterdir() if f.is_file() and f.suffix.lower() in LOG_FORMATS)
            if not found:
                raise _UsageError(f"{p}: a folder with no logs ({', '.join(sorted(LOG_FORMATS))})")
            paths.extend(found)
        elif p.exists():
            paths.append(p)
        else:
            raise _UsageError(f"{p}: no such file or folder")
    return paths


def _prepare_out(out: Path, results, force: bool) -> None:
    """Check the output folder before any work: a folder (created if missing) holding none of ``results``
    (files or folders of an earlier run) unless ``force``."""
    from .io import refuse_existing

    if out.exists() and not out.is_dir():
        raise _UsageError(f"--out {out}: is a file, not a folder")
    refuse_existing(out, results, force)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise _UsageError(f"--out {out}: cannot create the output folder ({e.strerror or e})") from None


def _estimate(args) -> int:
    from .aircraft import for_maneuver
    from .estimation import EstimationError, estimate, tuning_for
    from .io import aircraft_files_for, resolve_aircraft, write_innovations, write_smoothed

    aircraft = resolve_aircraft(args.aircraft)
    paths = _log_paths(args.logs)
    out = Path(args.out)
    _prepare_out(out, ("smoothed", "innovations"), args.force)
    say = (lambda *a: None) if args.quiet else print
    logs, unreadable = _read_logs(paths, aircraft)
    for _, why in unreadable:
        print(f"ebm estimate: {why}", file=sys.stderr)
    failed = len(unreadable)
    own, _ = aircraft_files_for(logs, args.aircraft)
    progress = Progress(quiet=args.quiet)
    for k, m in enumerate(logs):
        progress("estimate", m.name, k, len(logs))
        try:
            t0 = time.perf_counter()
            ac = for_maneuver(own.get(m.name, aircraft), m.metadata, m.source or m.name)
            sh = estimate(m, ac, tuning_for(ac))
        except EstimationError as err:
            print(f"ebm estimate: {m.source}: {err}", file=sys.stderr)
            failed += 1
            continue
        write_innovations(out / "innovations" / f"{sh.name}.csv", sh)
        smoothed = out / "smoothed" / f"{sh.name}.csv"
        if sh.health.diverged:
            smoothed.unlink(missing_ok=True)  # no earlier run's file may pass for this one's
            print(f"{sh.name}: {sh.health.message}; no smoothed file written", file=sys.stderr)
            failed += 1
        else:
            write_smoothed(smoothed, sh)
        say(f"\n{sh.name}: {m.n} samples, {time.perf_counter() - t0:.1f} s; {sh.health.message}")
        if sh.dropped_channels:
            say(f"  channels without any value, not used: {', '.join(sh.dropped_channels)}")
        say("  innovation RMS / predicted sigma: "
            + "  ".join(f"{c.channel} {c.rms_ratio:.2f}" for c in sh.health.channels))
        say("  calibrations (value +- standard error; '?': not separable, the data hardly narrowed its prior): "
            + "  ".join(_calibration_text(c) for c in sh.calibrations()))
        if sh.noise is not None:
            n = sh.noise
            say(f"  noise estimated from the log ({n.message}): {_noise_text(n)}")
    progress.close()
    say(f"\n{len(paths) - failed} of {len(paths)} maneuvers smoothed; results in {out}")
    return 1 if failed else 0


def _in_display_unit(channel: str, sigma: float) -> str:
    """A channel's noise sigma in the unit a user reads it in (deg, deg/s, ... for angles)."""
    from .maneuver import channel_quantity
    from .units import SI_UNIT

    q = channel_quantity(channel)
    v, unit = display(sigma, SI_UNIT[q] if q else "")
    return f"{v:.3g} {unit}".rstrip()


def _noise_text(noise) -> str:
    """The estimated sigmas of a :class:`~ebm.noise.NoiseEstimate` for the terminal, in display units."""
    return "  ".join(f"{c} {_in_display_unit(c, s_)}" for c, s_, e in zip(noise.channels, noise.sigma, noise.estimated)
                     if e)


def _calibration_text(c) -> str:
    """One calibration for the terminal: value +- standard error in display units, '?' when not separable."""
    v, unit = display(c.value, c.unit)
    s_, _ = display(c.sigma, c.unit)
    return f"{c.name} {v:+.3g}+-{s_:.2g} {unit}" + ("" if c.separable else "?")


def _simulate(args) -> int:
    from .builtin_aircraft import BUILTIN_AIRCRAFT
    from .flighttest import (
        TRUTH_AERO,
        SensorModel,
        parse_effect_spec,
        simulate_campaign,
    )
    from .flighttest.campaign import CAMPAIGN_ALTITUDE
    from .io import refuse_existing, resolve_aircraft, write_campaign

    if args.maneuvers < 1:
        raise _UsageError(f"--maneuvers {args.maneuvers}: need at least 1")
    if args.noise_scale < 0:
        raise _UsageError(f"--noise-scale {args.noise_scale}: must be >= 0")
    refuse_existing(args.out, ("aircraft.json", "logs", "truth"), args.force)  # before minutes of work, not after
    aircraft = resolve_aircraft(args.aircraft)
    aero_name = args.aero or (args.aircraft if args.aircraft in BUILTIN_AIRCRAFT else "schweizer-2-32")
    effects = [parse_effect_spec(spec) for spec in args.effect]
    sensors = SensorModel(
        noise_scale=args.noise_scale,
        quantization_bits=None if args.no_quantization else 12,
        presample_cutoff_hz=None if args.no_presample_filter else 6.5,
    )
    say = (lambda *a: None) if args.quiet else print
    say(f"simulating {args.maneuvers} maneuvers of {aircraft.name} (truth aerodynamics: {aero_name}, seed {args.seed}"
        + (f", effects: {', '.join(map(repr, effects))}" if effects else "") + ")")
    t0 = time.perf_counter()
    with Progress(quiet=args.quiet) as progress:
        campaign = simulate_campaign(aircraft, TRUTH_AERO[aero_name](), args.maneuvers, args.seed, effects, sensors,
                                     progress=_integration(progress))
    written = write_campaign(args.out, campaign, force=args.force)
    if args.quiet:
        return 0
    say(f"done in {time.perf_counter() - t0:.1f} s; stall speed {campaign.stall_speed:.1f} m/s TAS at {CAMPAIGN_ALTITUDE:.0f} m\n")
    say(f"{'maneuver':28s} {'samples':>7s} {'alpha [deg]':>14s} {'|beta| max':>10s} {'V [m/s]':>12s}")
    for m in campaign.maneuvers:
        a, b, V = np.degrees(m.truth["alpha"]), np.degrees(np.abs(m.truth["beta"])), m.truth["V"]
        say(f"{m.name:28s} {m.log.n:7d} {a.min():6.1f}..{a.max():5.1f} {b.max():10.1f} {V.min():5.1f}..{V.max():5.1f}")
    say("")
    say(campaign.sample_counts().format())
    out = Path(args.out)
    say(f"\nwrote {out / 'aircraft.json'}, {len(written['logs'])} logs in {out / 'logs'}, truth in {out / 'truth'}")
    return 0


def _read_logs(paths, aircraft):
    from .io import LogError
    from .io.formats import read_log

    logs, failed = [], []
    for path in paths:
        try:
            logs.append(read_log(path, controls=aircraft.controls))
        except LogError as err:
            failed.append((Path(path).stem, str(err)))
    seen: dict[str, str] = {}
    for m in logs:
        if m.name in seen:
            raise _UsageError(f"{m.source} and {seen[m.name]} are both maneuver '{m.name}'; their results would overwrite each other")
        seen[m.name] = m.source
    return logs, failed


def _run_and_report(logs, aircraft, out: Path, holdout, figures: bool, say,
                    config: RegressionConfig = RegressionConfig(), inputs=None, progress=None,
                    mapper=None, report_failed: bool = True, aircraft_path=None) -> tuple[object, int]:
    from .io import aircraft_files_for, write_inputs, write_run
    from .pipeline import run

    t0 = time.perf_counter()
    own, where = aircraft_files_for(logs, aircraft_path)
    for name, (value, path) in where.items():
        say(f"  {name}: its own aircraft file {path} (metadata aircraft_file: {value})")
    result = run(logs, aircraft, holdout, config=config, progress=progress, mapper=mapper, aircraft_for=own)
    if progress is not None:
        progress.close()
    say(f"  {'write':12s} {out}")
    write_run(out, result, figures=figures)
    write_inputs(out, aircraft, logs if inputs is None else inputs, holdout, config,
                 log_aircraft={value: own[name] for name, (value, _) in where.items()})
    say(f"done in {time.perf_counter() - t0:.0f} s\n")
    _maneuver_summary(result, say)
    say(result.counts.format("Samples per subspace used for modeling (Table 1 layout)"))
    n_fit = sum(f.status == "fitted" for f in result.model.fits.values())
    n_lack = sum(f.status == "fitted" and not f.adequate for f in result.model.fits.values())
    n_quiet = sum(f.status == "poorly excited" for f in result.model.fits.values())
    say(f"\n{n_fit} of {len(result.model.fits)} subspace fits made "
        f"(others: too few samples, ill-conditioned or poorly excited; see coefficients.json)")
    if n_quiet:
        quiet = sorted({f.subspace for f in result.model.fits.values() if f.status == "poorly excited"})
        say(f"{n_quiet} fits not made for too little excitation (alpha and beta hardly move) in subspace(s) "
            f"{', '.join(quiet)}: their messages in coefficients.json say by how much")
    if n_lack:
        lim = result.model.config.max_lack_of_fit
        say(f"{n_lack} of them show lack of fit (residual above {lim:g} x the estimation sigma): "
            f"their derivatives are subspace averages; 'adequate': false in coefficients.json")
    say("\nvalidation (Theil U, 0 = perfect; * held out):")
    for v in result.validation:
        parts = [f"{c.channel} {c.theil:.2f}" for c in v.channels if c.channel in ("az", "qdot", "q", "p", "r", "V")]
        stop = f"  [{v.message}]" if v.stopped_at is not None else ""
        say(f"  {'*' if v.held_out else ' '}{v.maneuver:24s} " + "  ".join(parts) + stop)
    for name, why in result.failed if report_failed else ():
        print(f"ebm: {name}: {why}", file=sys.stderr)
    unfitted = result.model.unfitted()
    if unfitted:
        why = sorted({r for reasons in unfitted.values() for r in reasons})
        print(f"ebm: the model has no fit for {', '.join(unfitted)} in any subspace ({', '.join(why)}), so it "
              f"cannot be flown; coefficients.json gives each subspace's reason", file=sys.stderr)
    return result, len(result.failed) + bool(unfitted)


def _maneuver_summary(result, say) -> None:
    """What became of each maneuver: modeled, held out, kept with windows outside the filter's bounds, left out
    (with the reason); and the noise the filter estimated from the logs, where it did."""
    failed = dict(result.failed)
    warned = dict(result.warnings)
    smoothed = {sh.name: sh for sh in result.smoothed}
    say("maneuvers:")
    for name in [sh.name for sh in result.smoothed] + [n for n in failed if n not in smoothed]:
        if name in failed:
            say(f"  {name:24s} left out: {failed[name]}")
            continue
        status = "held out (validated only)" if name in result.holdout else "modeled"
        if name in warned:
            status += f"; kept, but {smoothed[name].health.excursion_text}"
        say(f"  {name:24s} {status}")
    for check in result.compatibility:
        res = check.result
        if res is None:
            say(f"data compatibility check of {check.aircraft}: not made ("
                + "; ".join(f"{n}: {r}" for n, r in check.excluded) + ")")
            continue
        applied = [p for p in res.parameters.values() if p.estimated and p.applied]
        withheld = [p.name for p in res.parameters.values() if p.estimated and not p.separable and not p.initial_state]
        say(f"data compatibility check of {check.aircraft} over {len(res.maneuvers)} maneuvers ({res.status.value}, "
            f"compatibility.json); applied to the logs: "
            + ", ".join(f"{p.name} {display(p.value, p.unit)[0]:+.3g}+-{display(p.standard_error, p.unit)[0]:.2g} "
                        f"{display(p.value, p.unit)[1]}" for p in applied)
            + (f"; not separable, not applied: {', '.join(withheld)}" if withheld else ""))
        for n, r in check.excluded:
            say(f"  {n}: left out of the check ({r}); estimated as recorded")
    noisy = [sh for sh in result.smoothed if sh.noise is not None]
    if noisy:
        say(f"noise estimated from the logs in {len(noisy)} maneuvers (noise.json); e.g. {noisy[0].name}: "
            f"{_noise_text(noisy[0].noise)}")
    say("")


#: what ``ebm run`` and ``ebm batch`` write into their results folder (refused there without --force)
_RUN_RESULTS = ("smoothed", "innovations", "model.json", "coefficients.json", "validation.json", "coefficients.csv",
                "validation.csv", "noise.json", "compatibility.json", "figures", "inputs", "run.json", "diagnosis.json",
                "augmented", "report.html")


def _selection_option(parser) -> None:
    """``--selection``: the structure-selection rule of the regression (ebm.regression.SELECTIONS)."""
    from .regression import SELECTIONS

    parser.add_argument("--selection", choices=tuple(SELECTIONS), default=None,
                        help=f"the rule that admits a term into a subspace's fit (default {RegressionConfig().selection}): "
                             + "; ".join(f"{k}: {v}" for k, v in SELECTIONS.items()))
    parser.add_argument("--maneuver-offsets", action="store_true",
                        help="give every maneuver of a subspace an offset of its own in each fit, so that the "
                             "derivatives come from the variation within each maneuver: for maneuvers flown at "
                             "different trims, configurations or thrust that no log channel describes (default: "
                             "one pooled fit, as the paper)")
    parser.add_argument("--bonferroni-primary", action="store_true",
                        help="test the moments' damping and primary control terms (p_hat, da in Cl; q_hat, de in Cm; "
                             "r_hat, dr in Cn) like every other candidate, against the best of many (default: "
                             "'effective' and 'robust' test each of them on its own, at 5 %%, since physics names "
                             "them before the search)")


def _run(args) -> int:
    from .io import resolve_aircraft

    thresholds = [flag for flag, v in (("--f-enter", args.f_enter), ("--f-remove", args.f_remove)) if v is not None]
    selection = args.selection or ("nominal" if thresholds else RegressionConfig().selection)
    if thresholds and selection != "nominal":
        raise _UsageError(f"{' and '.join(thresholds)}: thresholds of --selection nominal; --selection {selection} "
                          "does not use them")
    rc = RegressionConfig()
    args.f_enter = rc.f_enter if args.f_enter is None else args.f_enter
    args.f_remove = rc.f_remove if args.f_remove is None else args.f_remove
    if not 0 < args.f_remove < args.f_enter:
        raise _UsageError(f"--f-remove {args.f_remove:g} --f-enter {args.f_enter:g}: need 0 < f-remove < f-enter "
                          "(else the stepwise search can cycle)")
    if not args.max_lack_of_fit > 0:
        raise _UsageError(f"--max-lack-of-fit {args.max_lack_of_fit:g}: must be positive")
    for flag, value in (("--f-enter", args.f_enter), ("--f-remove", args.f_remove),
                        ("--max-lack-of-fit", args.max_lack_of_fit), ("--min-excitation", args.min_excitation)):
        if not math.isfinite(value):
            raise _UsageError(f"{flag} {value:g}: must be a finite number")
    if not args.min_excitation >= 0:
        raise _UsageError(f"--min-excitation {args.min_excitation:g}: must be 0 or more")
    config = RegressionConfig(f_enter=args.f_enter, f_remove=args.f_remove, max_lack_of_fit=args.max_lack_of_fit,
                              min_excitation=args.min_excitation, selection=selection,
                              maneuver_offsets=args.maneuver_offsets, primary_uncorrected=not args.bonferroni_primary)
    aircraft = resolve_aircraft(args.aircraft)
    paths = _log_paths(args.logs)
    out = Path(args.out)
    _prepare_out(out, _RUN_RESULTS, args.force)
    logs, failed = _read_logs(paths, aircraft)
    for _, why in failed:
        print(f"ebm run: {why}", file=sys.stderr)
    say = (lambda *a: None) if args.quiet else print
    say(f"{len(logs)} maneuvers of {aircraft.name}")
    with Progress(quiet=args.quiet) as progress:
        result, n_failed = _run_and_report(logs, aircraft, out, args.holdout, not args.no_figures, say, config,
                                           inputs=[p for p in paths if p.stem not in {n for n, _ in failed}],
                                           progress=progress, aircraft_path=args.aircraft)
        if not args.no_diagnose:
            _diagnose_and_report(result, out, not args.no_figures, say, config, progress=progress)
    say(f"report: {write_report(out, result, diagnosed=not args.no_diagnose)}")
    say(f"\nresults in {out}")
    return 1 if (failed or n_failed) else 0


def _batch(args) -> int:
    from .batch import dask_mapper, default_workers, process_mapper
    from .io import resolve_aircraft
    from .pipeline import RunError

    if args.workers is not None and args.workers < 1:
        raise _UsageError(f"--workers {args.workers}: must be at least 1")
    aircraft = resolve_aircraft(args.aircraft)
    paths = _log_paths(args.logs)
    out = Path(args.out)
    _prepare_out(out, _RUN_RESULTS, args.force)
    say = (lambda *a: None) if args.quiet else print
    logs, unread = _read_logs(paths, aircraft)
    source = {Path(p).stem: str(p) for p in paths}
    if args.scheduler:
        where, mapper = f"the Dask cluster at {args.scheduler}", dask_mapper(args.scheduler)
    else:
        n = default_workers() if args.workers is None else args.workers
        where, mapper = f"{n} local process{'es' if n > 1 else ''}", process_mapper(n)
    say(f"{len(logs)} maneuvers of {aircraft.name} ({len(unread)} unreadable), estimated on {where}")
    try:
        with mapper as m, Progress(quiet=args.quiet) as progress:
            result, _ = _run_and_report(logs, aircraft, out, args.holdout, args.figures, say,
                                        RegressionConfig(selection=args.selection or RegressionConfig().selection,
                                                         maneuver_offsets=args.maneuver_offsets,
                                                         primary_uncorrected=not args.bonferroni_primary),
                                        inputs=[p for p in paths if p.stem not in {n for n, _ in unread}],
                                        progress=progress, mapper=m, report_failed=False, aircraft_path=args.aircraft)
    except OSError as e:  # distributed: the scheduler cannot be reached
        raise _UsageError(f"--scheduler {args.scheduler}: {e}") from None
    except RunError as e:
        raise _UsageError(str(e)) from None
    say(f"report: {write_report(out, result, diagnosed=False)}")
    failures = [(source.get(name, name), why) for name, why in unread]
    failures += [(next((m.source for m in logs if m.name == name), name), why) for name, why in result.failed]
    if failures:
        print(f"\nebm batch: {len(failures)} of {len(paths)} maneuvers failed (left out of the model):", file=sys.stderr)
        for where_, why in failures:
            print(f"  {why if why.startswith(where_) else f'{where_}: {why}'}", file=sys.stderr)
    held = sum(sh.name in args.holdout for sh in result.smoothed)
    say(f"\n{len(result.smoothed)} of {len(paths)} maneuvers estimated, {len(result.smoothed) - held} modeled; "
        f"results in {out}")
    return 1 if failures or result.model.unfitted() else 0


def _convert(args) -> int:
    from .io import LogError
    from .io.formats import LOG_FORMATS, read_log, write_log
    from .maneuver import BASE_CONTROLS

    controls = BASE_CONTROLS
    if args.aircraft:
        from .io import resolve_aircraft

        controls = resolve_aircraft(args.aircraft).controls
    paths = _log_paths(args.logs)
    out = Path(args.out)
    if out.suffix.lower() in LOG_FORMATS and not out.is_dir():
        if len(paths) != 1:
            raise _UsageError(f"--out {out}: a file, but {len(paths)} logs are given; give a folder and --to")
        if args.to and LOG_FORMATS[out.suffix.lower()] != args.to:
            raise _UsageError(f"--out {out} --to {args.to}: the suffix asks for {LOG_FORMATS[out.suffix.lower()]}")
        targets = [(paths[0], out, LOG_FORMATS[out.suffix.lower()])]
    else:
        if not args.to:
            raise _UsageError(f"--out {out}: a folder; say which format to write with --to csv|mat|parquet")
        if out.exists() and not out.is_dir():
            raise _UsageError(f"--out {out}: is a file; a folder is needed for several logs")
        targets = [(p, out / f"{p.stem}.{args.to}", args.to) for p in paths]
    names = [t for _, t, _ in targets]
    clash = sorted({str(t) for t in names if names.count(t) > 1} | {str(t) for p, t, _ in targets if t.resolve() == p.resolve()})
    if clash:
        raise _UsageError(f"would write {', '.join(clash)} from more than one log, or over its own input")
    exists = [str(t) for t in names if t.exists()]
    if exists and not args.force:
        raise _UsageError(f"{', '.join(exists)}: exists; pass --force to replace")
    say = (lambda *a: None) if args.quiet else print
    failed = 0
    for src, dst, fmt in targets:
        try:
            m = read_log(src, controls=controls)
            write_log(dst, m, fmt)
        except (LogError, ValueError) as err:
            print(f"ebm convert: {err}", file=sys.stderr)
            failed += 1
            continue
        say(f"{src} -> {dst} ({m.n} samples, {len(m.channels) + len(m.text)} channels, SI units)")
    return 1 if failed else 0


def _import(args) -> int:
    from .io import LogError, OutputExistsError
    from .io.importer import IMPORT_SUFFIXES, import_file, load_mapping, write_imported

    mapping = load_mapping(args.map)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise _UsageError(f"--out {out}: is a file, not a folder")
    paths: list[Path] = []
    for item in args.sources:
        p = Path(item)
        if p.is_dir():
            found = sorted(f for f in p.iterdir() if f.is_file() and not f.name.startswith(".") and
                           (mapping.matches(f.name) or f.suffix.lower() in IMPORT_SUFFIXES))
            if not found:
                raise _UsageError(f"{p}: a folder with no file a [[files]] entry of {args.map} matches, nor any "
                                  f"{', '.join('*' + s for s in IMPORT_SUFFIXES)}")
            paths.extend(found)
        elif p.exists():
            paths.append(p)
        else:
            raise _UsageError(f"{p}: no such file or folder")
    refused = 0
    written: dict[str, Path] = {}
    print(f"{'maneuver':28s} {'samples':>7s} {'duration [s]':>12s} {'rate [Hz]':>9s} {'channels':>8s}  source")
    for src in paths:
        try:
            maneuvers = import_file(src, mapping)
            clash = [m.name for m in maneuvers if m.name in written]
            if clash:
                raise ValueError(f"{src}: maneuver '{clash[0]}' was already imported from {written[clash[0]]}; "
                                 "name the maneuvers apart with time.names")
            write_imported(maneuvers, out, force=args.force)
        except (LogError, ValueError, OutputExistsError) as err:
            msg = str(err)
            print(f"ebm import: {msg if msg.startswith(str(src)) else f'{src}: {msg}'}", file=sys.stderr)
            refused += 1
            continue
        for m in maneuvers:
            written[m.name] = src
            duration = float(m.t[-1] - m.t[0])
            rows = m.metadata.get("source_rows", f"1-{m.n}")
            print(f"{m.name:28s} {m.n:7d} {duration:12.2f} {1.0 / float(np.median(np.diff(m.t))):9.4g} "
                  f"{len(m.channels) + 1:8d}  {src.name} rows {rows}")
    print(f"{len(written)} logs from {len(paths) - refused} of {len(paths)} files written into {out}"
          + (f"; {refused} refused" if refused else ""))
    return 1 if refused else 0


def _evaluate(args) -> int:
    from .io import load_model, read_table, write_table

    model = load_model(args.model)
    out = Path(args.out)
    if out.exists() and not args.force:
        raise _UsageError(f"--out {out}: exists; pass --force to replace it")
    points, units = read_table(args.points)
    C = model.evaluate(points)
    cols = {**points, **{k: C[k] for k in ("CX", "CY", "CZ", "Cl", "Cm", "Cn", "CL", "CD")}}
    write_table(out, cols, {**units, **{k: "-" for k in C}}, metadata={"model": str(args.model), "points": str(args.points)})
    print(f"{len(next(iter(points.values())))} points evaluated into {out}")
    return 0


def _export_aircraft(args, model):
    """The aircraft for a JSBSim export: --aircraft, else inputs/aircraft.json beside MODEL, else a built-in."""
    from .builtin_aircraft import BUILTIN_AIRCRAFT, builtin_aircraft
    from .io import load_aircraft, resolve_aircraft

    if args.aircraft:
        aircraft = resolve_aircraft(args.aircraft)
        if model.aircraft and aircraft.name != model.aircraft:
            print(f"ebm export: warning: {args.model} was identified for '{model.aircraft}', --aircraft "
                  f"{args.aircraft} is '{aircraft.name}'; its geometry and moment reference must be the model's",
                  file=sys.stderr)
        return aircraft, f"--aircraft {args.aircraft}"
    beside = Path(args.model).resolve().parent / "inputs" / "aircraft.json"
    if beside.is_file():
        aircraft = load_aircraft(beside)
        if not model.aircraft or aircraft.name == model.aircraft:
            return aircraft, str(beside)
    for key in BUILTIN_AIRCRAFT:
        ac = builtin_aircraft(key)
        if model.aircraft in (key, ac.name):
            return ac, f"built-in aircraft '{key}'"
    raise _UsageError(f"{args.model}: the model names aircraft '{model.aircraft}', which is no built-in aircraft "
                      f"({', '.join(BUILTIN_AIRCRAFT)}) and has no inputs/aircraft.json beside it; give its Aircraft "
                      "file with --aircraft (JSBSim needs the mass, inertia and geometry)")


def _export(args) -> int:
    from .export import aero_tables, jsbsim_aircraft_xml, jsbsim_name
    from .io import load_model
    from .io.export import export_targets, write_export

    if args.refine_alpha < 1 or args.refine_beta < 1:
        raise _UsageError(f"--refine-alpha {args.refine_alpha} --refine-beta {args.refine_beta}: must be >= 1")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise _UsageError(f"--out {out}: is a file, not a folder")
    model = load_model(args.model)
    name = ""
    aircraft = None
    if args.format == "jsbsim":
        aircraft, where = _export_aircraft(args, model)
        name = jsbsim_name(args.name or model.aircraft or aircraft.name)
    from .io import refuse_existing

    refuse_existing(out, export_targets(args.format, name), args.force)  # before the work, not after
    tables = aero_tables(model, refine_alpha=args.refine_alpha, refine_beta=args.refine_beta)
    xml = jsbsim_aircraft_xml(tables, aircraft, name, source=str(args.model)) if aircraft is not None else ""
    written = write_export(out, tables, args.format, xml=xml, name=name, source=str(args.model), force=args.force)
    print(f"{args.model}: {len(tables.alpha)} alpha x {len(tables.beta)} beta breakpoints "
          f"({np.degrees(tables.alpha[0]):.1f}..{np.degrees(tables.alpha[-1]):.1f} deg, "
          f"+-{np.degrees(tables.beta[-1]):.1f} deg), variables {', '.join(tables.variables) or 'none'}")
    err = ", ".join(f"{c} {e:.2g}" for c, e in tables.interpolation_error_fitted.items())
    print(f"largest |table - model| between breakpoints inside the fitted subspaces: {err}")
    if args.format == "jsbsim":
        print(f"mass, inertia and geometry from {where}; JSBSim: FGFDMExec(root_dir='{out}').load_model('{name}'); "
              f"controls [rad] in {', '.join(f'fcs/ebm-{c}-rad' for c in tables.controls) or 'none'}")
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _demo(args) -> int:
    import numpy as np

    from .flighttest import schweizer_2_32_aero, simulate_campaign
    from .io import write_campaign

    out = Path(args.out)
    _prepare_out(out, ("campaign", "results"), args.force)
    print(f"simulating the default Schweizer 2-32 campaign (seed {args.seed}) into {out / 'campaign'}")
    with Progress(quiet=args.quiet) as progress:
        campaign = simulate_campaign(seed=args.seed, progress=_integration(progress))
        progress.close()
        write_campaign(out / "campaign", campaign, force=True)
        logs = [m.log for m in campaign.maneuvers]
        holdout = [m.name for m in campaign.maneuvers if m.program.kind == "stall"][:1]
        print(f"running estimation, modeling and validation into {out / 'results'} (held out: {', '.join(holdout)})")
        result, _ = _run_and_report(logs, campaign.aircraft, out / "results", holdout, True, print,
                                    progress=progress)
        _diagnose_and_report(result, out / "results", True, print, RegressionConfig(), progress=progress)
    print(f"report: {write_report(out / 'results', result)} (open it in a browser)")
    aero = schweizer_2_32_aero()
    print("\nidentified vs true derivatives at subspace centres (|beta| 0-2 deg):")
    print(f"  {'subspace':8s} {'alpha':>6s} {'Cm_q':>15s} {'Cm_de':>15s} {'Cl_p':>15s}")
    for j in range(result.model.grid.shape[1]):
        sid = result.model.grid.subspace_id(0, j)
        ss = result.subspaces.get(sid)
        if ss is None:
            continue
        a = float(np.mean(ss.data["alpha"]))
        row = [f"  {sid:8s} {np.degrees(a):6.1f}"]
        for coef, term, truth in (("Cm", "q_hat", lambda x: _slope(aero, a, "Cm", "q_hat")),
                                  ("Cm", "de", lambda x: _slope(aero, a, "Cm", "de")),
                                  ("Cl", "p_hat", lambda x: _slope(aero, a, "Cl", "p_hat"))):
            fit = result.model.fit(sid, coef)
            t = fit.term(term) if fit is not None else None
            row.append(f"{t.value:7.2f}/{truth(a):6.2f}" if t is not None else f"{'-':>7s}/{truth(a):6.2f}")
        print(" ".join(row))
    print(f"\nlogs and truth: {out / 'campaign'}; results: {out / 'results'} "
          "(model.json, coefficients.json, validation.json, diagnosis.json, figures/)")
    print(f"open the report in a browser: {(out / 'results' / 'report.html').resolve()}")
    print("the default campaign hides no effect; to see the diagnosis find one:\n"
          "  ebm simulate --effect vane-lag --out sim && ebm run --aircraft sim/aircraft.json sim/logs "
          "--holdout 05-stall-1 --out res")
    return 0


def _slope(aero, alpha, coef, var, h=1e-5):
    """d coef / d var of the truth model at alpha (other inputs zero): the 'true derivative'."""
    args = dict(beta=0.0, p_hat=0.0, q_hat=0.0, r_hat=0.0, alpha_dot_hat=0.0, de=0.0, da=0.0, dr=0.0)
    lo, hi = dict(args), dict(args)
    lo[var], hi[var] = -h, h
    return float((getattr(aero.coefficients(alpha, **hi), coef) - getattr(aero.coefficients(alpha, **lo), coef)) / (2 * h))


def _integration(progress):
    """The campaign simulator's ``(step, steps)`` callback as a progress stage, every 10 % of the steps."""
    def report(k, n):
        if k == n or k % max(1, n // 10) == 0:
            progress("simulate", f"{100 * k // n} % of the integration", k, n)
    return report


class _UsageError(ValueError):
    pass


def main(argv=None) -> int:
    """Entry point of the ``ebm`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    try:
        with one_blas_thread():  # small matrices: one BLAS thread does them fastest (ebm.threads)
            return args.func(args)
    except _UsageError as e:
        parser.exit(2, f"ebm {args.command}: error: {e}\n")
    except KeyboardInterrupt:
        print("ebm: interrupted", file=sys.stderr)
        return 130
    except (ValueError, OSError, RuntimeError, KeyError) as e:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
        print(f"ebm {args.command}: error: {msg}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
