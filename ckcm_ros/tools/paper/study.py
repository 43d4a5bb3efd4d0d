"""Section 4 of Nguyen & Pooran (1989) redone with `ckcm_ros.model`.

The force tables, the shares behind the simplification claim (eq 57 vs eq 45) and the parameter
studies of Figs 8-11.

Everything here is computation (numpy, no plotting, no text). The end-effector tracks the ellipse
of eq (55) around the home pose. Three time laws ("readings") are offered because the paper's
Tables 1 and 2 cannot both come from one path scaled in time (docs/paper_errata.md):

* ``speed``    -- the rest-to-rest ellipse timed so that the peak actuator speed is Vmax
                  (`EllipseTrajectory`); the duration follows (the reading used for every claim);
* ``duration`` -- the same rest-to-rest ellipse run in the paper's stated durations (3 s and 0.5
  s);
* ``uniform``  -- one revolution at constant angular rate, period fitted to the published gravity
                  column (`data.fit_uniform_rate`): what the published numbers look like.

Shares are defined per actuator i over the whole path (samples dense in time):
peak share = max_t abs(term_i) / max_t abs(total_i); RMS share = rms_t(term_i) / rms_t(total_i).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ckcm_ros.model import CkcmModel, CkcmParams, ForceSplit
from ckcm_ros.model.trajectory import EllipseTrajectory, TimedPath, ellipse_path

Array = np.ndarray

LINK_MODELS = ("paper", "point_mass")
READINGS = ("speed", "duration", "uniform")
#: the two extreme Vmax of section 4.1 [m/s]
SPEEDS = (0.007, 0.17)
#: the speed of the parameter studies (Figs 8-11): the paper's fast case
SWEEP_SPEED = 0.17


class UniformEllipse:
    """Eq (55) at the home pose: one revolution at the rate 2 pi / period (not rest-to-rest)."""

    def __init__(self, model: CkcmModel, period: float) -> None:
        if not period > 0.0:
            raise ValueError(f"period must be positive, got {period!r}")
        self._path = ellipse_path(model.home_pose())
        self.duration = float(period)

    def sample(self, t: Array) -> tuple[Array, Array, Array]:
        """(phi, phidot, phiddot) at times t (clamped to one revolution), each (..., 6)."""
        s = np.clip(np.asarray(t, dtype=float), 0.0, self.duration) / self.duration
        phi, d1, d2 = self._path(s)
        return phi, d1 / self.duration, d2 / self.duration**2


def ellipse(model: CkcmModel, reading: str, speed: float, duration: float | None = None):
    """The timed ellipse of one reading.

    ``speed`` is Vmax [m/s]; ``duration`` [s] is the paper's stated duration (reading ``duration``)
    or revolution period (reading ``uniform``).
    """
    if reading == "speed":
        return EllipseTrajectory(model, speed)
    if duration is None:
        raise ValueError(f"reading {reading!r} needs a duration")
    if reading == "duration":
        return TimedPath(ellipse_path(model.home_pose()), duration)
    if reading == "uniform":
        return UniformEllipse(model, duration)
    raise ValueError(f"reading must be one of {READINGS}, got {reading!r}")


def peak_actuator_speed(model: CkcmModel, trajectory, samples: int = 2001) -> float:
    """Max over the path and the actuators of abs(ldot) [m/s]."""
    phi, phid, _ = trajectory.sample(np.linspace(0.0, trajectory.duration, samples))
    return float(np.max(np.abs(model.actuator_velocities(phi, phid))))


@dataclass(frozen=True)
class ForceRun:
    """Actuator forces along one timed ellipse."""

    duration: float
    peak_speed: float  # [m/s]
    times: Array  # (k,) [s]
    forces: ForceSplit  # each (k, 6) [N]
    simplified: ForceSplit  # eq (57): the same with the velocity term dropped


def force_run(model: CkcmModel, trajectory, times: Array) -> ForceRun:
    """Eq (45) and eq (57) actuator forces at the given times along ``trajectory``."""
    times = np.asarray(times, dtype=float)
    phi, phid, phidd = trajectory.sample(times)
    return ForceRun(
        duration=float(trajectory.duration),
        peak_speed=peak_actuator_speed(model, trajectory),
        times=times,
        forces=model.actuator_forces(phi, phid, phidd),
        simplified=model.actuator_forces(phi, phid, phidd, simplified=True),
    )


def table_times(duration: float, rows: int) -> Array:
    """The paper's sampling: ``rows`` equally spaced times from 0 to the end of the path."""
    return np.linspace(0.0, duration, rows)


@dataclass(frozen=True)
class Shares:
    """Per-actuator shares of the terms in the total actuator force over a path, each (6,)."""

    peak_inertial: Array
    peak_velocity: Array
    rms_inertial: Array
    rms_velocity: Array
    simplified_error: Array  # max_t abs(tau_45 - tau_57) / max_t abs(tau_45)
    peak_total: Array  # max_t abs(tau_45) [N]
    common_velocity: float = float(
        "nan"
    )  # max_(t,i) abs(h_i) / max_(t,i) abs(tau_i): one scale for all six
    common_inertial: float = float("nan")  # the same for the inertial term


def _rms(x: Array) -> Array:
    return np.sqrt(np.mean(x * x, axis=0))


def shares(run: ForceRun) -> Shares:
    """Shares of a dense `ForceRun` (see the module docstring for the definitions)."""
    f = run.forces
    peak = np.max(np.abs(f.total), axis=0)
    rms = _rms(f.total)
    error = np.max(np.abs(f.total - run.simplified.total), axis=0)
    return Shares(
        peak_inertial=np.max(np.abs(f.inertial), axis=0) / peak,
        peak_velocity=np.max(np.abs(f.velocity), axis=0) / peak,
        rms_inertial=_rms(f.inertial) / rms,
        rms_velocity=_rms(f.velocity) / rms,
        simplified_error=error / peak,
        peak_total=peak,
        common_velocity=float(np.max(np.abs(f.velocity)) / np.max(peak)),
        common_inertial=float(np.max(np.abs(f.inertial)) / np.max(peak)),
    )


# ------------------------------------------------------------------------------- parameter studies
@dataclass(frozen=True)
class SweepSpec:
    """One parameter study: the CkcmParams field, its values (SI) and how to show them."""

    figure: str  # the paper's figure number
    field: str
    values: tuple
    label: str  # axis label
    scale: float = 1.0  # display value = SI value * scale
    claim: str = ""  # the paper's guideline, in words
    expected: int = +1  # +1: the paper says the peak forces grow with the field, -1: they fall
    unit: str = ""  # display unit
    singular_with: str = (
        ""  # the field whose value makes the architecture singular when equal to this one
    )


def sweep_specs(quick: bool = False) -> tuple[SweepSpec, ...]:
    """Figs 8-11 around eq (58).

    m >= m1 = 4.4 kg (eq 42 needs m1 <= m); theta_A, theta_B < 120 deg
    (joint 2 would pass joint 3). theta_A = theta_B is an architecture singularity (the two
    hexagons are similar, cond J unbounded at home): theta_A sweeps across it, theta_B starts near
    it (``singular_with``). ``quick`` keeps 3 values per study for the test suite.
    """

    def grid(lo, hi, n_full):
        return tuple(float(v) for v in np.linspace(lo, hi, 3 if quick else n_full))

    deg = np.pi / 180.0
    return (
        SweepSpec(
            "8",
            "m",
            grid(5.0, 40.0, 15),
            "link mass m [kg]",
            claim="the actuating forces increase with the link mass m",
            expected=+1,
            unit="kg",
        ),
        SweepSpec(
            "9",
            "m1",
            grid(0.0, 20.0, 11),
            "moving-part mass m1 [kg] (centroid l_ci = d0 + m1/(2m) l_i)",
            claim=(
                "moving the link centroid closer to the base (smaller m1) reduces the actuating "
                "forces"
            ),
            expected=+1,
            unit="kg",
        ),
        SweepSpec(
            "10",
            "theta_A",
            tuple(v * deg for v in grid(10.0, 110.0, 11)),
            "theta_A [deg]",
            1.0 / deg,
            claim="reducing theta_A reduces the actuating forces",
            expected=+1,
            unit="deg",
            singular_with="theta_B",
        ),
        SweepSpec(
            "11",
            "theta_B",
            tuple(v * deg for v in grid(40.0, 115.0, 16)),
            "theta_B [deg]",
            1.0 / deg,
            claim="increasing theta_B reduces the actuating forces",
            expected=-1,
            unit="deg",
            singular_with="theta_A",
        ),
    )


#: half-width of the span marked around an architecture singularity [rad] (and the values judged
#: are those on the design point's side of it, beyond this span)
SINGULAR_SPAN = 10.0 * np.pi / 180.0


@dataclass(frozen=True)
class SweepResult:
    """Peak actuating force per actuator for each value of one parameter, for each link model.

    On the ellipse re-timed for every value (peak actuator speed SWEEP_SPEED: ``peaks``) and on the
    ellipse run in the design point's duration (``peaks_fixed``).
    """

    spec: SweepSpec
    values: Array  # (n,) SI
    valid: Array  # (n,) bool: the whole ellipse is inside the workspace
    reasons: tuple  # (n,) str: why a value is flagged ("" when valid)
    durations: Array  # (n,) [s] duration at SWEEP_SPEED (nan where flagged)
    cond: Array  # (n,) largest condition number of J along the ellipse
    peaks: dict = field(
        default_factory=dict
    )  # link model -> (n, 6) max_t abs(tau_i) [N] (nan where flagged)
    peaks_fixed: dict = field(
        default_factory=dict
    )  # the same, fixed time (duration of the design point)
    peaks_57: dict = field(default_factory=dict)  # timing -> (n, 6): eq (57), link model `paper`
    fixed_duration: float = float("nan")  # [s] the design point's duration at SWEEP_SPEED
    singular: float = float("nan")  # the swept value of the architecture singularity
    design: float = float("nan")  # the eq (58) value of the swept field

    @property
    def judged(self) -> Array:
        """(n,) bool: valid values on the design point's side of the singularity, off its span."""
        if not np.isfinite(self.singular):
            return self.valid
        outside = np.abs(self.values - self.singular) > SINGULAR_SPAN * (
            1.0 - 1e-9
        )  # the edges are outside
        return (
            self.valid
            & outside
            & (np.sign(self.values - self.singular) == np.sign(self.design - self.singular))
        )

    def timed(self, timing: str) -> dict:
        """``peaks`` (timing ``retimed``) or ``peaks_fixed`` (``fixed``)."""
        return {"retimed": self.peaks, "fixed": self.peaks_fixed}[timing]


TIMINGS = ("fixed", "retimed")


def run_sweep(
    spec: SweepSpec, base: CkcmParams, speed: float = SWEEP_SPEED, samples: int = 601
) -> SweepResult:
    """The parameter study of one figure, both link models, both timings.

    The ellipse re-timed for every value so that its peak actuator speed is ``speed``, and the
    ellipse run in the design point's duration at ``speed`` (the same motion for every value). The
    eq (57) peaks (link model `paper`) beside.

    A value whose ellipse leaves the workspace (stroke, joint angle, near-singular) is flagged and
    not evaluated.
    """
    n = len(spec.values)
    valid = np.zeros(n, dtype=bool)
    reasons = []
    durations = np.full(n, np.nan)
    cond = np.full(n, np.nan)
    peaks = {lm: np.full((n, 6), np.nan) for lm in LINK_MODELS}
    fixed = {lm: np.full((n, 6), np.nan) for lm in LINK_MODELS}
    p57 = {t: np.full((n, 6), np.nan) for t in TIMINGS}
    fixed_duration = EllipseTrajectory(CkcmModel(base), speed).duration
    for k, value in enumerate(spec.values):
        params = base.replace(**{spec.field: value})
        models = {
            lm: CkcmModel(params, link_model=lm, platform_inertia="paper") for lm in LINK_MODELS
        }
        kin = models[LINK_MODELS[0]]
        probe = ellipse_path(kin.home_pose())(np.linspace(0.0, 1.0, samples))[0]
        report = kin.check_workspace(probe)
        cond[k] = float(np.max(np.linalg.cond(kin.jacobian(probe))))  # cond(J) [m/rad], as printed
        if not np.all(report.ok):
            worst = int(np.argmin(report.ok))
            reasons.append("; ".join(kin.workspace_reasons(probe[worst])))
            continue
        reasons.append("")
        valid[k] = True
        trajectory = EllipseTrajectory(kin, speed)
        durations[k] = trajectory.duration
        for timing, traj, out in (
            ("retimed", trajectory, peaks),
            ("fixed", TimedPath(ellipse_path(kin.home_pose()), fixed_duration), fixed),
        ):
            phi, phid, phidd = traj.sample(np.linspace(0.0, traj.duration, samples))
            for lm, model in models.items():
                out[lm][k] = np.max(np.abs(model.actuator_forces(phi, phid, phidd).total), axis=0)
            p57[timing][k] = np.max(
                np.abs(kin.actuator_forces(phi, phid, phidd, simplified=True).total), axis=0
            )
    singular = getattr(base, spec.singular_with) if spec.singular_with else float("nan")
    return SweepResult(
        spec,
        np.asarray(spec.values),
        valid,
        tuple(reasons),
        durations,
        cond,
        peaks,
        fixed,
        p57,
        fixed_duration,
        singular,
        getattr(base, spec.field),
    )


def trend(values: Array, peaks: Array) -> Array:
    """Per actuator (columns of ``peaks``, NaN rows skipped): the strict trend in the value.

    +1 strictly increasing in the value, -1 strictly decreasing, 0 neither (or fewer than two valid
    values).
    """
    ok = np.all(np.isfinite(peaks), axis=-1)
    p = peaks[ok][np.argsort(np.asarray(values)[ok])]
    if p.shape[0] < 2:
        return np.zeros(peaks.shape[-1], dtype=int)
    d = np.diff(p, axis=0)
    return np.where(np.all(d > 0, axis=0), 1, np.where(np.all(d < 0, axis=0), -1, 0))


def monotone_range(
    values: Array, peaks: Array, direction: int, around: float
) -> tuple[float, float] | None:
    """The widest interval of the swept values around ``around`` with a strict trend.

    The interval contains the value nearest ``around``; on it every actuator's peak force moves
    strictly in ``direction`` (+1 up, -1 down) from each value to the next (NaN rows skipped); None
    when no step next to ``around`` qualifies.
    """
    ok = np.all(np.isfinite(peaks), axis=-1)
    order = np.argsort(np.asarray(values)[ok])
    x, p = np.asarray(values)[ok][order], peaks[ok][order]
    if x.size < 2:
        return None
    good = np.all(
        np.sign(np.diff(p, axis=0)) == direction, axis=1
    )  # step k joins x[k] and x[k + 1]
    c = int(np.argmin(np.abs(x - around)))
    lo = hi = c
    while lo > 0 and good[lo - 1]:
        lo -= 1
    while hi < x.size - 1 and good[hi]:
        hi += 1
    return None if lo == hi else (float(x[lo]), float(x[hi]))


def relative_change(peaks: Array) -> Array:
    """Per actuator: (peak at the largest valid value) / (peak at the smallest valid value) - 1."""
    ok = np.all(np.isfinite(peaks), axis=-1)
    p = peaks[ok]
    if p.shape[0] < 2:
        return np.full(peaks.shape[-1], np.nan)
    return p[-1] / p[0] - 1.0


def gravity_at_start(params: CkcmParams, actuator: int = 0) -> float:
    """Static (gravity) force [N] of one actuator at the first ellipse point (x, y) = (5 cm, 0)."""
    model = CkcmModel(params, link_model="paper", platform_inertia="paper")
    phi = ellipse_path(model.home_pose())(np.zeros(()))[0]
    zero = np.zeros(6)
    return float(model.actuator_forces(phi, zero, zero).gravity[actuator])


# --------------------------------------------------------------------------------- the whole study
#: actuator rows of the paper's tables: Table 1 has 7 rows (0..3 s), Table 2 has 6 rows (0..0.5 s)
SENSITIVITY_L_S = (0.0, 0.25, 0.5, 0.75, 1.0)
SENSITIVITY_Z_HOME = tuple(
    float(z) for z in np.round(np.arange(-1.2, 1.2001, 0.1), 10) if abs(z) > 1e-9
)


@dataclass(frozen=True)
class Study:
    """Every figure of the report, computed once."""

    params: CkcmParams
    quick: bool
    samples: int
    fits: dict  # published table name -> data.UniformRateFit
    tables: dict  # (table name, reading, link model) -> ForceRun at the table's rows
    dense: dict  # (speed, reading, link model) -> ForceRun on `samples` points
    share: dict  # (speed, reading, link model) -> Shares
    inertia_difference: float  # max abs(tau(body) - tau(paper)) over the 17 cm/s ellipse [N]
    sensitivity: tuple  # ((z_home, ok, tau_G1 at start [N]), ...)
    # ((l_s, z_home, ok, tau_G1 at start [N]), ...) over SENSITIVITY_L_S x SENSITIVITY_Z_HOME
    sensitivity_l_s: tuple
    sweeps: tuple  # SweepResult per figure
    # ((z_home, duration at 0.7 cm/s [s], at 17 cm/s [s], tau_G1 at start [N]), ...)
    z_home_table: tuple = ()


def z_home_sensitivity(params: CkcmParams) -> tuple:
    """The home height sensitivity: a labelled sensitivity study, never a change of the defaults.

    ((z_home, whole ellipse in the workspace, tau_G1 at the start [N]), ...) over
    SENSITIVITY_Z_HOME.
    """
    rows = []
    for z in SENSITIVITY_Z_HOME:
        p = params.replace(z_home=z)
        model = CkcmModel(p, link_model="paper", platform_inertia="paper")
        probe = ellipse_path(model.home_pose())(np.linspace(0.0, 1.0, 181))[0]
        rows.append((z, bool(np.all(model.check_workspace(probe).ok)), gravity_at_start(p)))
    return tuple(rows)


#: home heights of the dependence table (below the base, inside the workspace for eq 58)
Z_HOME_TABLE = (-0.4, -0.5, -0.6, -0.7, -0.8, -0.9, -1.0)


def z_home_dependence(params: CkcmParams) -> tuple:
    """The figures the report quotes for each home height of Z_HOME_TABLE.

    ((z_home, duration at SPEEDS[0], duration at SPEEDS[1], tau_G1 at the start), ...), values
    whose ellipse leaves the workspace left out: what the paper's unstated home height does to the
    figures the report quotes. The ratio of the two durations is SPEEDS[1] / SPEEDS[0] for every
    z_home.
    """
    rows = []
    for z in Z_HOME_TABLE:
        p = params.replace(z_home=z)
        model = CkcmModel(p)
        probe = ellipse_path(model.home_pose())(np.linspace(0.0, 1.0, 181))[0]
        if not np.all(model.check_workspace(probe).ok):
            continue
        slow, fast = (EllipseTrajectory(model, v).duration for v in SPEEDS)
        rows.append((z, slow, fast, gravity_at_start(p)))
    return tuple(rows)


def _trajectory(model: CkcmModel, table, reading: str, fit) -> object:
    duration = {"speed": None, "duration": table.duration, "uniform": fit.period}[reading]
    return ellipse(model, reading, table.speed, duration)


def run_study(
    quick: bool = False, samples: int | None = None, params: CkcmParams | None = None
) -> Study:
    """Section 4 with the eq (58) parameters (``params`` overrides) and the documented defaults."""
    from .data import TABLES, fit_uniform_rate

    params = CkcmParams.paper() if params is None else params
    samples = (401 if quick else 2001) if samples is None else int(samples)
    fits = {t.name: fit_uniform_rate(t) for t in TABLES}
    tables, dense, share = {}, {}, {}
    for lm in LINK_MODELS:
        model = CkcmModel(params, link_model=lm, platform_inertia="paper")
        for table in TABLES:
            for reading in READINGS:
                trajectory = _trajectory(model, table, reading, fits[table.name])
                rows = len(table.rows)
                if (
                    reading == "uniform"
                ):  # the paper's own time points (Table 1 shows 3 s of the revolution)
                    times = table.array[:, 0]
                else:  # the paper's sampling, spread over the whole path
                    times = table_times(trajectory.duration, rows)
                tables[(table.name, reading, lm)] = force_run(model, trajectory, times)
                run = force_run(model, trajectory, np.linspace(0.0, trajectory.duration, samples))
                dense[(table.speed, reading, lm)] = run
                share[(table.speed, reading, lm)] = shares(run)
    paper = CkcmModel(params, link_model="paper", platform_inertia="paper")
    fast = EllipseTrajectory(paper, SPEEDS[1])
    phi, phid, phidd = fast.sample(np.linspace(0.0, fast.duration, samples))
    by_inertia = [
        CkcmModel(params, link_model="paper", platform_inertia=pi)
        .actuator_forces(phi, phid, phidd)
        .total
        for pi in ("paper", "body")
    ]
    inertia_difference = float(np.max(np.abs(by_inertia[1] - by_inertia[0])))
    sensitivity_l_s = tuple(
        (l_s, *row)
        for l_s in SENSITIVITY_L_S
        for row in z_home_sensitivity(params.replace(l_s=l_s))
    )
    sensitivity = z_home_sensitivity(params)
    sweeps = tuple(
        run_sweep(spec, params, samples=max(201, samples // 4)) for spec in sweep_specs(quick)
    )
    return Study(
        params=params,
        quick=quick,
        samples=samples,
        fits=fits,
        tables=tables,
        dense=dense,
        share=share,
        inertia_difference=inertia_difference,
        sensitivity=sensitivity,
        sensitivity_l_s=sensitivity_l_s,
        sweeps=sweeps,
        z_home_table=z_home_dependence(params),
    )
