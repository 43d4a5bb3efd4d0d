"""ckcm_paper against physics.

Time scaling of the force terms, eq (57) vs eq (45), mass linearity, symmetry, workspace flagging,
and the command end to end (quick run, and the committed report regenerated in full).

No expected output is copied from the tool: every figure is recomputed here from the model, or
follows from an exact law (forces of a path run in T seconds: inertial and velocity terms ~ 1/T^2,
gravity unchanged).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ckcm_ros.model import CkcmModel, CkcmParams
from ckcm_ros.model.trajectory import EllipseTrajectory
from ckcm_ros.tools.paper import cli, study
from ckcm_ros.tools.paper import data as published
from ckcm_ros.tools.paper.report import render

REPO = Path(__file__).resolve().parents[2]
COMMITTED = REPO / "docs" / cli.REPORT_NAME
S = np.linspace(0.0, 1.0, 301)  # path fractions shared by the runs compared below


@pytest.fixture(scope="module")
def quick_study():
    return study.run_study(quick=True)


def _run_at_fractions(model, trajectory):
    return study.force_run(model, trajectory, S * trajectory.duration)


# ---------------------------------------------------------------------------------- published data
@pytest.mark.parametrize("table", published.TABLES, ids=lambda t: t.name)
def test_published_rows_add_up(table):
    """The transcription.

    Inertial + velocity + gravity = total in every printed row (to print precision).
    """
    a = table.array
    assert np.allclose(a[:, 1] + a[:, 2] + a[:, 3], a[:, 4], atol=0.01)
    assert np.allclose(np.diff(a[:, 0]), table.step)
    assert a[-1, 0] == pytest.approx(table.duration)


def test_uniform_rate_fit_recovers_a_known_rate():
    w = 2.0 * np.pi / 7.3
    rows = tuple(
        (t, 0.0, 0.0, 12.0 * np.cos(w * t), 12.0 * np.cos(w * t))
        for t in np.arange(0.0, 3.01, 0.5)
    )
    fit = published.fit_uniform_rate(published.PublishedTable("synthetic", 0.01, 3.0, 0.5, rows))
    assert fit.period == pytest.approx(7.3, rel=1e-3)
    assert fit.rms_residual < 0.05


# ------------------------------------------------------------------------------------ time scaling
def test_duration_is_inversely_proportional_to_peak_speed():
    model = CkcmModel(CkcmParams.paper())
    slow, fast = (EllipseTrajectory(model, v) for v in study.SPEEDS)
    assert slow.duration / fast.duration == pytest.approx(
        study.SPEEDS[1] / study.SPEEDS[0], rel=1e-9
    )
    for trajectory, v in ((slow, study.SPEEDS[0]), (fast, study.SPEEDS[1])):
        assert study.peak_actuator_speed(model, trajectory, samples=4001) == pytest.approx(
            v, rel=1e-3
        )


@pytest.mark.parametrize("link_model", study.LINK_MODELS)
def test_inertial_and_velocity_terms_scale_as_inverse_duration_squared(link_model):
    """Same path, durations T1 and T2.

    At the same path fraction D phidd and h scale by (T1/T2)^2, G is equal.
    """
    model = CkcmModel(CkcmParams.paper(), link_model=link_model, platform_inertia="paper")
    T1, T2 = 3.0, 0.5
    a = _run_at_fractions(model, study.ellipse(model, "duration", 0.0, T1)).forces
    b = _run_at_fractions(model, study.ellipse(model, "duration", 0.0, T2)).forces
    k = (T1 / T2) ** 2
    scale = np.max(np.abs(b.inertial))
    assert scale > 1.0
    assert np.allclose(b.inertial, k * a.inertial, atol=1e-9 * scale)
    assert np.allclose(b.velocity, k * a.velocity, atol=1e-9 * scale)
    assert np.allclose(b.gravity, a.gravity, atol=1e-9)


@pytest.mark.parametrize("link_model", study.LINK_MODELS)
def test_velocity_share_follows_the_speed_ratio_squared(link_model):
    """Peak |h| scales by (v_slow / v_fast)^2 between the speeds.

    So the slow share is far smaller.
    """
    model = CkcmModel(CkcmParams.paper(), link_model=link_model, platform_inertia="paper")
    slow, fast = (
        study.shares(_run_at_fractions(model, EllipseTrajectory(model, v))) for v in study.SPEEDS
    )
    ratio = (study.SPEEDS[0] / study.SPEEDS[1]) ** 2
    expected = fast.peak_velocity * ratio * fast.peak_total / slow.peak_total
    assert np.allclose(slow.peak_velocity, expected, rtol=1e-7)
    assert np.allclose(
        slow.peak_inertial,
        fast.peak_inertial * ratio * fast.peak_total / slow.peak_total,
        rtol=1e-7,
    )
    assert np.all(slow.peak_velocity < fast.peak_velocity / 100.0)


@pytest.mark.parametrize("link_model", study.LINK_MODELS)
def test_simplified_model_error_is_exactly_the_velocity_term(link_model):
    model = CkcmModel(CkcmParams.paper(), link_model=link_model, platform_inertia="paper")
    run = _run_at_fractions(model, EllipseTrajectory(model, study.SPEEDS[1]))
    assert np.max(np.abs(run.forces.velocity)) > 1e-3
    assert np.allclose(run.forces.total - run.simplified.total, run.forces.velocity, atol=1e-10)
    assert np.allclose(
        run.simplified.inertial + run.simplified.gravity, run.simplified.total, atol=1e-10
    )
    s = study.shares(run)
    assert np.allclose(s.simplified_error, s.peak_velocity, rtol=1e-9)


def test_platform_inertia_convention_cannot_matter_on_a_translation(quick_study):
    model = CkcmModel(CkcmParams.paper())
    phi, phid, phidd = EllipseTrajectory(model, 0.17).sample(np.linspace(0.0, 2.0, 101))
    assert np.allclose(phi[:, 3:], 0.0) and np.allclose(phid[:, 3:], 0.0)
    a, b = (
        CkcmModel(CkcmParams.paper(), platform_inertia=pi).actuator_forces(phi, phid, phidd).total
        for pi in ("paper", "body")
    )
    assert np.allclose(a, b, atol=1e-9)
    assert quick_study.inertia_difference < 1e-9


# ---------------------------------------------------------------------------------- mass, symmetry
@pytest.mark.parametrize("link_model", study.LINK_MODELS)
def test_forces_are_affine_in_link_mass_at_fixed_centroid(link_model):
    """With d1 = m1/(2m) fixed every link term of the Lagrangian is linear in m.

    tau(m) = P + m L exactly.
    """
    base = CkcmParams.paper()
    phi, phid, phidd = EllipseTrajectory(CkcmModel(base), 0.17).sample(np.linspace(0.0, 2.0, 41))
    tau = [
        CkcmModel(
            base.replace(m=m, m1=m * base.m1 / base.m),
            link_model=link_model,
            platform_inertia="paper",
        )
        .actuator_forces(phi, phid, phidd)
        .total
        for m in (10.0, 20.0, 30.0)
    ]
    assert np.allclose(tau[2] - tau[1], tau[1] - tau[0], atol=1e-8)
    assert np.max(np.abs(tau[2] - tau[1])) > 1.0


def test_gravity_force_is_affine_in_m_at_fixed_m1():
    """P = M g z + g sum_i (m d0 + m1 l_i / 2) sin(theta_i).

    The static forces are affine in m (m1 fixed).
    """
    g = [study.gravity_at_start(CkcmParams.paper(m=m)) for m in (10.0, 20.0, 30.0)]
    assert g[2] - g[1] == pytest.approx(g[1] - g[0], abs=1e-9)


def test_mirroring_the_payload_through_the_base_plane_negates_the_static_force(quick_study):
    for z, _, g in quick_study.sensitivity:
        assert study.gravity_at_start(CkcmParams.paper(z_home=-z)) == pytest.approx(-g, rel=1e-9)


# ----------------------------------------------------------------------------------------- sweeps
def test_trend_classification():
    x = np.array([1.0, 2.0, 3.0])
    peaks = np.array([[1.0, 3.0, 1.0], [2.0, 2.0, 3.0], [3.0, 1.0, 2.0]])
    assert study.trend(x, peaks).tolist() == [1, -1, 0]
    assert study.trend(x[::-1], peaks[::-1]).tolist() == [1, -1, 0]
    assert np.allclose(study.relative_change(peaks), [2.0, -2.0 / 3.0, 1.0])


def test_monotone_range_around_a_value():
    x = np.arange(6.0)
    col = np.array([2.0, 1.0, 2.0, 3.0, 4.0, 3.0])
    peaks = np.stack([col, col + 1.0], axis=-1)
    assert study.monotone_range(x, peaks, +1, 2.2) == (1.0, 4.0)
    assert study.monotone_range(x, peaks, -1, 0.1) == (0.0, 1.0)
    assert study.monotone_range(x, peaks, -1, 2.0) is None
    peaks[3, 1] = 10.0  # one actuator breaks the step 3 -> 4
    assert study.monotone_range(x, peaks, +1, 2.0) == (1.0, 3.0)


def test_sweep_peaks_match_a_direct_computation(quick_study):
    for result in quick_study.sweeps:
        k = int(np.flatnonzero(result.valid)[-1])
        params = CkcmParams.paper().replace(**{result.spec.field: result.values[k]})
        model = CkcmModel(
            params, link_model="point_mass", platform_inertia="paper"
        )  # as the study
        trajectory = EllipseTrajectory(model, study.SWEEP_SPEED)
        phi, phid, phidd = trajectory.sample(np.linspace(0.0, trajectory.duration, 4001))
        direct = np.max(np.abs(model.actuator_forces(phi, phid, phidd).total), axis=0)
        assert np.allclose(result.peaks["point_mass"][k], direct, rtol=2e-3)
        assert result.durations[k] == pytest.approx(trajectory.duration)


def test_values_outside_the_workspace_are_flagged_and_skipped():
    spec = study.SweepSpec("x", "z_home", (-0.6, -0.1), "z_home [m]")
    result = study.run_sweep(spec, CkcmParams.paper(), samples=101)
    assert result.valid.tolist() == [True, False]
    assert result.reasons[0] == "" and result.reasons[1]
    assert np.all(np.isnan(result.peaks["paper"][1])) and np.all(
        np.isfinite(result.peaks["paper"][0])
    )


def test_quick_study_shares_order(quick_study):
    """Slow motion: velocity and inertial shares far below the fast case, for both link models."""
    for lm in study.LINK_MODELS:
        slow = quick_study.share[(study.SPEEDS[0], "speed", lm)]
        fast = quick_study.share[(study.SPEEDS[1], "speed", lm)]
        assert np.all(slow.peak_velocity < fast.peak_velocity / 100.0)
        assert np.all(slow.peak_inertial < fast.peak_inertial / 100.0)


# ----------------------------------------------------------------------------------- verdict rules
def test_verdict_rules_on_their_boundaries():
    from ckcm_ros.tools.paper import report as r

    assert r.velocity_verdict(0.01, 0.012) == r.HOLDS
    assert r.velocity_verdict(1e-5, 0.012) == r.DIFFERENT
    assert r.velocity_verdict(1e-5, 0.03) == r.FAILS
    assert r.inertial_verdict(0.01, 1.0) == r.HOLDS
    assert r.inertial_verdict(0.001, 0.5) == r.DIFFERENT
    assert r.inertial_verdict(0.05, 0.5) == r.FAILS and r.inertial_verdict(0.001, 0.1) == r.FAILS
    assert r.error_verdict(0.001, 0.02) == r.HOLDS and r.error_verdict(0.001, 0.021) == r.FAILS


def test_guideline_verdict_follows_the_peaks():
    from ckcm_ros.tools.paper import report as r

    spec = study.SweepSpec("x", "m", (1.0, 2.0, 3.0), "m", expected=+1)
    up = np.outer([1.0, 2.0, 3.0], np.ones(6))
    bumpy = up.copy()
    bumpy[1, 0] = 3.5

    def result(peaks, fixed=None):
        both = {lm: peaks for lm in study.LINK_MODELS}
        return study.SweepResult(
            spec,
            np.array(spec.values),
            np.ones(3, bool),
            ("",) * 3,
            np.ones(3),
            np.ones(3),
            both,
            both if fixed is None else {lm: fixed for lm in study.LINK_MODELS},
        )

    assert r.guideline_verdict(result(up))[0] == r.HOLDS
    assert r.guideline_verdict(result(bumpy))[0] == r.DIFFERENT
    assert r.guideline_verdict(result(up[::-1].copy()))[0] == r.FAILS
    # the verdict is on the fixed-time peaks; the re-timed ones are judged apart
    assert r.guideline_verdict(result(up[::-1].copy(), fixed=up))[0] == r.HOLDS
    assert r.guideline_verdict(result(up[::-1].copy(), fixed=up), "retimed")[0] == r.FAILS


def test_singular_span_is_marked_and_left_out_of_the_judgement():
    """theta_A = theta_B makes the hexagons similar: J is singular at home.

    The sweep of theta_A marks it at the eq (58) theta_B and judges only the values on the design
    point's side, outside the span.
    """
    base = CkcmParams.paper()
    model = CkcmModel(base.replace(theta_A=base.theta_B))
    assert np.linalg.cond(model.jacobian(model.home_pose())) > 1e12
    spec = next(s for s in study.sweep_specs() if s.field == "theta_A")
    values = np.radians([20.0, 30.0, 60.0, 90.0, 100.0, 110.0])
    result = study.SweepResult(
        spec,
        values,
        np.ones(6, bool),
        ("",) * 6,
        np.ones(6),
        np.ones(6),
        singular=base.theta_B,
        design=base.theta_A,
    )
    assert result.judged.tolist() == [True, True, True, False, False, False]


def test_velocity_share_three_metrics(quick_study):
    """Actuator 1, the worst actuator and the common scale are in the report's table.

    Each is recomputed here from the force terms; the paper's metric (one actuator) is named as
    such.
    """
    from ckcm_ros.tools.paper.report import pct

    text = render(quick_study)
    assert (
        "| Vmax | link model | actuator 1 (the paper's metric) | worst actuator | common scale |"
        in text
    )
    for sp in study.SPEEDS:
        for lm in study.LINK_MODELS:
            f = quick_study.dense[(sp, "speed", lm)].forces
            per = np.max(np.abs(f.velocity), axis=0) / np.max(np.abs(f.total), axis=0)
            common = np.max(np.abs(f.velocity)) / np.max(np.abs(f.total))
            worst = int(np.argmax(per))
            row = f"| {100 * sp:g} cm/s | {lm} | {pct(per[0])} (peak total "
            assert row in text, row
            assert f"{pct(per[worst])} (actuator {worst + 1}, " in text
            assert f"| {pct(common)} |" in text
            assert common <= per[worst]


# ------------------------------------------------------------------------------------- the command
def test_quick_command_end_to_end_is_deterministic(tmp_path):
    assert cli.main(["--out", str(tmp_path / "a"), "--quick"]) == 0
    report = (tmp_path / "a" / cli.REPORT_NAME).read_text()
    for heading in (
        "## Summary of verdicts",
        "## 1. Tables 1 and 2",
        "## 2. The simplification claim",
        "## 3. The parameter studies",
        "## 4. What the paper's link simplification costs",
    ):
        assert heading in report
    for png in (
        "tables_actuator1.png",
        "fig8_m.png",
        "fig9_m1.png",
        "fig10_theta_A.png",
        "fig11_theta_B.png",
    ):
        data = (tmp_path / "a" / cli.FIGURE_DIR / png).read_bytes()
        assert data.startswith(b"\x89PNG") and f"paper/{png}" in report
    assert cli.main(["--out", str(tmp_path / "b"), "--quick", "--no-plots"]) == 0
    assert (tmp_path / "b" / cli.REPORT_NAME).read_text() == report


def test_python_m_entry_point():
    done = subprocess.run(
        [sys.executable, "-m", "ckcm_ros.tools.paper", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0 and "--out" in done.stdout


def test_committed_report_matches_a_full_regeneration():
    """docs/paper_reproduction.md is what `ckcm_paper --out docs` writes today (full settings)."""
    assert COMMITTED.exists(), "run: ckcm_paper --out docs"
    assert render(study.run_study()) == COMMITTED.read_text(), (
        "stale: regenerate with ckcm_paper --out docs"
    )
    for name in (
        "tables_actuator1.png",
        "fig8_m.png",
        "fig9_m1.png",
        "fig10_theta_A.png",
        "fig11_theta_B.png",
    ):
        assert (COMMITTED.parent / cli.FIGURE_DIR / name).exists()
