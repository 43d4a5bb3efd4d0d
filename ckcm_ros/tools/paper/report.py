"""The markdown report of the paper reproduction.

Published numbers beside ours, assumptions, verdicts.

Deterministic: the text depends on the study's numbers and settings only (no dates, no timings, no
paths). Verdicts use fixed, stated rules (`VERDICT_RULES`) so a reader can check every one against
its figure.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .data import (
    CLAIMED_INERTIAL_SHARES,
    CLAIMED_VELOCITY_SHARE,
    TABLE_1,
    TABLE_2,
    TABLES,
    published_shares,
)
from .study import (
    LINK_MODELS,
    READINGS,
    SINGULAR_SPAN,
    SPEEDS,
    SWEEP_SPEED,
    Study,
    SweepResult,
    monotone_range,
    relative_change,
    trend,
)

HOLDS, DIFFERENT, FAILS = "holds", "holds with a different figure", "does not hold"

#: the figures of ``bench/bench_model.py --json docs/paper/model_bench.json`` (committed beside the
#: report's figures, so that the report stays a function of committed data): eq (57) against eq
#: (45)
MODEL_BENCH = Path(__file__).resolve().parents[3] / "docs" / "paper" / "model_bench.json"
MODEL_BENCH_COMMAND = "python bench/bench_model.py --json docs/paper/model_bench.json"

VERDICT_RULES = (
    "Durations: *holds* if both durations are within 10 % of the printed 3 s and 0.5 s.",
    "Velocity-product share (about 1 % at both speeds), judged like the paper on its tabulated "
    "actuator 1 (peak |h_1| / peak |tau_1|): *holds* if it is between 0.5 % and 2 % at both "
    "speeds; *holds with a different figure* if it stays below 2 % at both speeds; *does not "
    "hold* if it exceeds 2 % at either speed. The same rule applied to each actuator says for "
    "which ones the claim holds.",
    "Inertial share (about 1 % slow, about 100 % fast): *holds* if the largest peak share is "
    "within a factor 2 of 1 % (slow) and of 100 % (fast); *holds with a different figure* if it "
    "still grows from below 2 % to above 30 %; otherwise *does not hold*.",
    "Eq (57) error (about 1 % at most): *holds* if the largest error relative to the peak total "
    "force is at most 2 % at both speeds; otherwise *does not hold* (with the figure).",
    "Guidelines of Figs 8-11, judged on the fixed-time ellipse and on the values on the design "
    "point's side of an architecture singularity (theta_A = theta_B), outside the span marked "
    "around it: *holds* if, for both link models, the peak force of all six actuators moves "
    "strictly monotonically in the paper's direction; *holds with a different figure* if every "
    "actuator ends up in the paper's direction (largest vs smallest judged value) but some not "
    "monotonically; *does not hold* if some actuator ends up against it.",
)


# ------------------------------------------------------------------------------------- formatting
def num(x: float) -> str:
    """A force as the paper prints it: 4 significant digits, scientific outside [0.01, 1e4)."""
    x = float(x)
    if not math.isfinite(x):
        return "-"
    if x == 0.0 or abs(x) < 5e-13:
        return "0"
    if abs(x) >= 1e4 or abs(x) < 1e-2:
        return f"{x:.3e}"
    return f"{x:.4g}"


def pct(x: float) -> str:
    """A share as a percentage."""
    x = 100.0 * float(x)
    if not math.isfinite(x):
        return "-"
    return f"{x:.2e} %" if 0.0 < abs(x) < 0.01 else f"{x:.3g} %"


def _list(items) -> str:
    return ", ".join(str(i) for i in items) if items else "none"


def _row(cells) -> str:
    return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"


def _table(header, rows) -> list[str]:
    return [_row(header), _row(["---"] * len(header))] + [_row(r) for r in rows]


# --------------------------------------------------------------------------------------- verdicts
def velocity_verdict(slow: float, fast: float) -> str:
    """The verdict on the velocity-product share at the two speeds (`VERDICT_RULES`)."""
    if max(slow, fast) > 0.02:
        return FAILS
    return HOLDS if min(slow, fast) >= 0.005 else DIFFERENT


def inertial_verdict(slow: float, fast: float) -> str:
    """The verdict on the inertial share at the two speeds (`VERDICT_RULES`)."""
    lo, hi = CLAIMED_INERTIAL_SHARES
    if lo / 2 <= slow <= 2 * lo and hi / 2 <= fast <= 2 * hi:
        return HOLDS
    return DIFFERENT if slow < 0.02 and fast > 0.3 else FAILS


def error_verdict(slow: float, fast: float) -> str:
    """The verdict on the eq (57) error at the two speeds (`VERDICT_RULES`)."""
    return HOLDS if max(slow, fast) <= 0.02 else FAILS


def _judged(result: SweepResult, timing: str, lm: str) -> tuple[np.ndarray, np.ndarray]:
    """(values, peaks) of the judged values (`SweepResult.judged`): one timing, one link model."""
    ok = result.judged
    return result.values[ok], result.timed(timing)[lm][ok]


def guideline_range(study: Study, result: SweepResult, lm: str, timing: str = "fixed") -> str:
    """Where around eq (58) all six actuators follow the paper's direction, in display units."""
    spec = result.spec
    base = getattr(study.params, spec.field)
    r = monotone_range(*_judged(result, timing, lm), spec.expected, base)
    return (
        "nowhere next to eq (58)"
        if r is None
        else f"{r[0] * spec.scale:g} .. {r[1] * spec.scale:g} {spec.unit}"
    )


def guideline_verdict(result: SweepResult, timing: str = "fixed") -> tuple[str, dict, dict]:
    """The verdict on a guideline, from the judged values of one timing.

    Returns (verdict, link model -> per-actuator strict trend, link model -> per-actuator relative
    change).
    """
    want = result.spec.expected
    trends = {lm: trend(*_judged(result, timing, lm)) for lm in LINK_MODELS}
    changes = {lm: relative_change(_judged(result, timing, lm)[1]) for lm in LINK_MODELS}
    if any(np.any(np.sign(changes[lm]) != want) for lm in LINK_MODELS):
        return FAILS, trends, changes
    if all(np.all(trends[lm] == want) for lm in LINK_MODELS):
        return HOLDS, trends, changes
    return DIFFERENT, trends, changes


def velocity_by_actuator(study: Study, lm: str) -> tuple[list, list]:
    """The actuators on which the velocity-share claim holds, and those on which it fails.

    Holds: at most 2 % at both speeds, by the rule of `velocity_verdict` applied per actuator.
    """
    slow, fast = (study.share[(sp, "speed", lm)].peak_velocity for sp in SPEEDS)
    verdicts = [velocity_verdict(slow[i], fast[i]) for i in range(6)]
    return [i + 1 for i, v in enumerate(verdicts) if v != FAILS], [
        i + 1 for i, v in enumerate(verdicts) if v == FAILS
    ]


# --------------------------------------------------------------------------------------- sections
def _max_share(study: Study, speed: float, lm: str, attr: str, reading: str = "speed") -> float:
    return float(np.max(getattr(study.share[(speed, reading, lm)], attr)))


def _assumptions(study: Study) -> list[str]:
    p = study.params
    deg = 180.0 / math.pi
    g0 = study.tables[(TABLE_1.name, "speed", "paper")].forces.gravity[0]
    pulling = [i + 1 for i in range(6) if g0[i] < 0]
    pushing = [i + 1 for i in range(6) if g0[i] >= 0]
    lines = [
        "## Model, parameters and assumptions",
        "",
        "Parameters of eq (58): "
        f"m = {p.m:g} kg, m1 = {p.m1:g} kg, M = {p.M:g} kg, r_A = {p.r_A:g} m, r_B = {p.r_B:g} m, "
        f"theta_A = {p.theta_A * deg:g} deg, theta_B = {p.theta_B * deg:g} deg.",
        "",
        "What the paper does not give, with the documented defaults of `CkcmParams.paper()` "
        "(none of them was tuned to match the paper):",
        "",
        f"* link stationary length l_s = {p.l_s:g} m (so d0 = l_s/2 = {p.d0:g} m, d1 = m1/(2m) = "
        f"{p.d1:g});",
        f"* platform inertias I = ({', '.join(f'{v:g}' for v in p.I)}) kg m^2: a thin uniform "
        f"{p.M:g} kg disc of radius {math.sqrt(2.0 * p.I[2] / p.M):.3g} m (I3 = M r^2/2, I1 = I2 "
        f"= M r^2/4), reaching {math.sqrt(2.0 * p.I[2] / p.M) - p.r_A:.2g} m beyond the r_A = "
        f"{p.r_A:g} m circle its joints sit on;",
        f"* payload home height z_home = {p.z_home:g} m: the ellipse plane is {abs(p.z_home):g} m "
        f'{"below" if p.z_home < 0 else "above"} the base (section 4: "a horizontal plane below '
        'the base"), ellipse centred on the base axis, platforms parallel;',
        f"* gravity g = ({', '.join(f'{v:g}' for v in p.g)}) m/s^2 in the base frame;",
        "* time law: rest-to-rest quintic s(t/T) = 10 (t/T)^3 - 15 (t/T)^4 + 6 (t/T)^5 along the "
        "ellipse, starting at (x, y) = (5 cm, 0) and running once around counter-clockwise "
        "(`EllipseTrajectory`);",
        f"* workspace limits for the parameter studies: stroke {p.l_min:g}..{p.l_max:g} m, "
        f"universal-joint angle <= {p.joint_angle_max * deg:g} deg, Jacobian condition number <= "
        f"{p.cond_max:g}.",
        "",
        "Link models (both are used throughout): `paper` keeps only the elevation rate of each "
        "link, as eq (39) does; `point_mass` is the same lumped mass with its full velocity (adds "
        "the azimuthal rotation of the link). Actuator forces are tau = J^-T F (eq 56 corrected: "
        "F = J^T tau); tau > 0 pushes (extends) the actuator, tau < 0 pulls. At the start of the "
        f"ellipse the gravity forces pull on actuators {_list(pulling)} and push on actuators "
        f"{_list(pushing)}.",
        "",
        "Platform inertia convention (`platform_inertia` = `paper` or `body`): the ellipse is a "
        "pure translation, so the platform never rotates and the convention cannot matter; "
        "measured: the largest difference in any actuator force over the 17 cm/s ellipse is "
        f"{num(study.inertia_difference)} N.",
        "",
    ]
    return lines


def _durations(study: Study) -> list[str]:
    t1 = {r: study.tables[(TABLE_1.name, r, "paper")] for r in READINGS}
    t2 = {r: study.tables[(TABLE_2.name, r, "paper")] for r in READINGS}
    ratio = t1["speed"].duration / t2["speed"].duration
    fit1, fit2 = study.fits[TABLE_1.name], study.fits[TABLE_2.name]
    ok = all(
        abs(t["speed"].duration / tab.duration - 1) <= 0.1
        for t, tab in ((t1, TABLE_1), (t2, TABLE_2))
    )
    lines = [
        "### Durations: why Tables 1 and 2 cannot both hold",
        "",
        "On a fixed path traversed with a fixed time law in T seconds every actuator speed is "
        "(path derivative) / T, so the peak actuator speed is proportional to 1/T: Vmax = 0.7 and "
        f"17 cm/s need durations in the ratio 17/0.7 = {0.17 / 0.007:.2f}, whatever the geometry. "
        "The printed 3 s and 0.5 s are in the ratio 6. We reproduce the **speed reading** (the "
        "duration follows from Vmax) for every claim, and show the other two readings beside it.",
        "",
    ]
    lines += _table(
        ["", "Table 1 (0.7 cm/s)", "Table 2 (17 cm/s)", "ratio"],
        [
            [
                "paper: printed duration",
                f"{TABLE_1.duration:g} s",
                f"{TABLE_2.duration:g} s",
                f"{TABLE_1.duration / TABLE_2.duration:.3g}",
            ],
            [
                "ours, speed reading: duration for the peak speed",
                f"{t1['speed'].duration:.4g} s",
                f"{t2['speed'].duration:.4g} s",
                f"{ratio:.4g}",
            ],
            [
                "ours, duration reading: peak actuator speed in the printed duration",
                f"{100 * t1['duration'].peak_speed:.4g} cm/s",
                f"{100 * t2['duration'].peak_speed:.4g} cm/s",
                f"{t1['duration'].peak_speed / t2['duration'].peak_speed:.3g}",
            ],
            [
                "paper's gravity column fitted as G0 cos(w t): period of one revolution",
                f"{fit1.period:.4g} s",
                f"{fit2.period:.4g} s",
                f"{fit1.period / fit2.period:.4g}",
            ],
            [
                "ours, uniform reading (that period, constant rate): peak actuator speed",
                f"{100 * t1['uniform'].peak_speed:.4g} cm/s",
                f"{100 * t2['uniform'].peak_speed:.4g} cm/s",
                f"{t1['uniform'].peak_speed / t2['uniform'].peak_speed:.4g}",
            ],
        ],
    )
    lines += [
        "",
        f"Verdict on the durations (3 s and 0.5 s): **{HOLDS if ok else FAILS}** - ours are "
        f"{t1['speed'].duration:.4g} s and {t2['speed'].duration:.4g} s with the default "
        "geometry; no geometry can give both printed durations with the printed speeds on one "
        "path.",
        "",
        "The durations, and the static force of actuator 1, depend on the home height z_home, "
        f"which the paper does not give (our default is {study.params.z_home:g} m); their ratio "
        f"does not, since it is 17/0.7 = {0.17 / 0.007:.4g} for any path and any geometry, "
        "against the paper's 3 s / 0.5 s = 6:",
        "",
    ]
    lines += _table(
        [
            "z_home [m]",
            "duration at 0.7 cm/s [s]",
            "duration at 17 cm/s [s]",
            "ratio",
            "tau_G1 at t = 0 [N]",
        ],
        [
            [f"{z:g}", f"{slow:.4g}", f"{fast:.4g}", f"{slow / fast:.4g}", num(g)]
            for z, slow, fast, g in study.z_home_table
        ],
    )
    lines += [
        "",
        "What the published numbers themselves say (no model involved): both gravity columns "
        f"follow G0 cos(w t) with G0 = {fit2.amplitude:g} N (rms residual {fit1.rms_residual:.2g} "
        f"N and {fit2.rms_residual:.2g} N), as a force that varies with x = 5 cm cos(w t) would, "
        "and the inertial columns are proportional to -cos(w t), as for an ellipse run at "
        f"constant angular rate. Table 2 is one revolution in {fit2.period:.3g} s that starts at "
        f"rest (inertial 0 at t = 0) but does not end at rest (inertial {TABLE_2.rows[-1][1]:g} N "
        f"at t = 0.5 s); Table 1 shows the first 3 s of a revolution of about {fit1.period:.3g} "
        "s, which is why it does not return to its starting gravity force. The implied speed "
        f"ratio {fit1.period / fit2.period:.3g} is close to, but not, 17/0.7 = "
        f"{0.17 / 0.007:.3g}.",
        "",
    ]
    return lines


def _reading_note(reading: str) -> str:
    return {
        "speed": (
            "speed reading (rest-to-rest, duration from Vmax; rows at the paper's 7 or 6 equally "
            "spaced fractions of the path)"
        ),
        "duration": (
            "duration reading (rest-to-rest in the printed 3 s / 0.5 s; rows at the paper's times)"
        ),
        "uniform": (
            "uniform reading (constant rate, fitted revolution period; rows at the paper's times)"
        ),
    }[reading]


def _force_tables(study: Study) -> list[str]:
    lines = [
        "### Actuator 1 beside the published tables",
        "",
        "The paper does not say which actuator its tables show; we put actuator 1 beside them "
        "(the other five follow below). Columns: inertial D phiddot, velocity products h, gravity "
        "G, total, all as actuator forces [N]; link model `paper`.",
        "",
    ]
    for table in TABLES:
        lines += [f"#### {table.name}: Vmax = {100 * table.speed:g} cm/s", ""]
        for reading in READINGS:
            run = study.tables[(table.name, reading, "paper")]
            f = run.forces
            lines += [
                f"{_reading_note(reading)}; T = {run.duration:.4g} s, peak actuator speed "
                f"{100 * run.peak_speed:.4g} cm/s:",
                "",
            ]
            rows = []
            for k, pub in enumerate(table.rows):
                rows.append(
                    [
                        f"{pub[0]:g}",
                        *(num(v) for v in pub[1:]),
                        f"{run.times[k]:.4g}",
                        num(f.inertial[k, 0]),
                        num(f.velocity[k, 0]),
                        num(f.gravity[k, 0]),
                        num(f.total[k, 0]),
                    ]
                )
            lines += _table(
                [
                    "paper t [s]",
                    "inertial",
                    "vel. prod.",
                    "gravity",
                    "total",
                    "ours t [s]",
                    "inertial",
                    "vel. prod.",
                    "gravity",
                    "total",
                ],
                rows,
            )
            lines += [""]
    g_ours = study.tables[(TABLE_1.name, "speed", "paper")].forces.gravity[0, 0]
    valid = [(z, g) for z, ok, g in study.sensitivity if ok]
    closest = min(valid, key=lambda zg: abs(zg[1] - TABLE_1.rows[0][3]))
    g_path = study.dense[(TABLE_2.speed, "speed", "paper")].forces.gravity[:, 0]
    g_pub = np.concatenate([t.array[:, 3] for t in TABLES])
    lines += [
        "**Where we disagree, and why.** The paper's actuator 1 carries a gravity force of "
        f"{TABLE_1.rows[0][3]:g} N at t = 0 that averages to about zero over the revolution "
        f"(published range {num(g_pub.min())} .. {num(g_pub.max())} N); ours is {num(g_ours)} N "
        f"at t = 0 and stays within {num(g_path.min())} .. {num(g_path.max())} N along the "
        f"ellipse (mean {num(np.mean(g_path))} N): the payload and the links hang from the "
        "actuators, a static load that no time law removes. The variation around the ellipse is "
        f"of a similar size (half-range {num(np.ptp(g_path) / 2)} N ours, "
        f"{num(np.ptp(g_pub) / 2)} N published); the static part, the durations and the inertial "
        "magnitudes are not.",
        "",
        "**Sensitivity study (labelled; the defaults above are unchanged).** Which payload home "
        "height would make the t = 0 gravity force of actuator 1 equal the paper's 20.96 N? "
        "Gravity force of actuator 1 at (5 cm, 0, z_home):",
        "",
    ]
    lines += _table(
        ["z_home [m]", "whole ellipse in workspace", "tau_G1 at t = 0 [N]"],
        [[f"{z:g}", "yes" if ok else "no", num(g)] for z, ok, g in study.sensitivity],
    )
    lines += [
        "",
        f"No z_home does: inside the workspace the closest is z_home = {closest[0]:g} m with "
        f"{num(closest[1])} N; the magnitude never falls below "
        f"{num(min(abs(g) for _, _, g in study.sensitivity))} N (raising the payload above the "
        "base only flips the sign). The paper's small, zero-mean gravity column is not reachable "
        "by choosing z_home. The other unknown that enters gravity is l_s (through d0 = l_s/2); "
        "the same search for other values of l_s (z_home over the grid above, inside the "
        "workspace only):",
        "",
    ]
    ls_rows = []
    for l_s in sorted({r[0] for r in study.sensitivity_l_s}):
        inside = [(z, g) for ls, z, ok, g in study.sensitivity_l_s if ls == l_s and ok]
        if inside:
            z, g = min(inside, key=lambda zg: abs(zg[1] - TABLE_1.rows[0][3]))
            ls_rows.append([f"{l_s:g}", f"{z:g}", num(g), num(min(abs(v) for _, v in inside))])
        else:
            ls_rows.append([f"{l_s:g}", "-", "-", "-"])
    lines += _table(
        ["l_s [m]", "closest z_home [m]", "tau_G1 there [N]", "smallest abs(tau_G1) [N]"], ls_rows
    )
    lines += [""]
    lines += [
        "Which of our actuators looks most like the published gravity column? Uniform reading at "
        "the paper's times (link model `paper`): correlation of the shapes and rms difference of "
        "the values.",
        "",
    ]
    match_rows = []
    for table in TABLES:
        pub = table.array[:, 3]
        ours = study.tables[(table.name, "uniform", "paper")].forces.gravity
        corr = [float(np.corrcoef(ours[:, i], pub)[0, 1]) for i in range(6)]
        rms = [float(np.sqrt(np.mean((ours[:, i] - pub) ** 2))) for i in range(6)]
        match_rows += [
            [table.name, "correlation", *(f"{c:.3f}" for c in corr)],
            [table.name, "rms difference [N]", *(num(r) for r in rms)],
        ]
    lines += _table(["", "", *(f"act {i + 1}" for i in range(6))], match_rows)
    lines += [
        "",
        "A correlation near +1 with a large rms difference means the same shape on a different "
        "static level.",
        "",
    ]
    for lm in LINK_MODELS:
        lines += [
            "<details>",
            f"<summary>All six actuators, link model <code>{lm}</code>, speed reading</summary>",
            "",
        ]
        for table in TABLES:
            run = study.tables[(table.name, "speed", lm)]
            f = run.forces
            rows = [
                [
                    f"{run.times[k]:.4g}",
                    i + 1,
                    num(f.inertial[k, i]),
                    num(f.velocity[k, i]),
                    num(f.gravity[k, i]),
                    num(f.total[k, i]),
                ]
                for i in range(6)
                for k in range(run.times.size)
            ]
            lines += [
                f"{table.name} (Vmax = {100 * table.speed:g} cm/s, T = {run.duration:.4g} s):",
                "",
            ]
            lines += _table(
                ["t [s]", "actuator", "inertial", "vel. prod.", "gravity", "total"], rows
            ) + [""]
        lines += ["</details>", ""]
    return lines


def _simplification(study: Study) -> list[str]:
    slow, fast = SPEEDS
    lines = [
        "## 2. The simplification claim (eq 57 vs eq 45)",
        "",
        f"Definitions, per actuator i over the whole path sampled at {study.samples} instants: "
        "peak share = max_t |term_i| / max_t |total_i|, RMS share = rms_t(term_i) / "
        "rms_t(total_i); eq (57) error = max_t |tau_i(45) - tau_i(57)| / max_t |tau_i(45)|. "
        "Tables give the largest value over the six actuators. The paper's figures are computed "
        "the same way (peak ratio) from its own printed rows.",
        "",
    ]
    header = [
        "Vmax",
        "reading",
        "link model",
        "velocity share (peak)",
        "velocity share (RMS)",
        "inertial share (peak)",
        "inertial share (RMS)",
        "eq (57) error",
    ]
    rows = []
    for table in TABLES:
        ps = published_shares(table)
        rows.append(
            [
                f"{100 * table.speed:g} cm/s",
                "paper's table",
                "-",
                pct(ps.velocity),
                "-",
                pct(ps.inertial),
                "-",
                pct(ps.velocity),
            ]
        )
        for reading in READINGS:
            for lm in LINK_MODELS:
                s = study.share[(table.speed, reading, lm)]
                rows.append(
                    [
                        f"{100 * table.speed:g} cm/s",
                        reading,
                        lm,
                        pct(np.max(s.peak_velocity)),
                        pct(np.max(s.rms_velocity)),
                        pct(np.max(s.peak_inertial)),
                        pct(np.max(s.rms_inertial)),
                        pct(np.max(s.simplified_error)),
                    ]
                )
    lines += _table(header, rows) + [""]
    lines += [
        "### The velocity-product share, three ways",
        "",
        "One share, three metrics on the same data (speed reading): **actuator 1** (peak |h_1| / "
        "peak |tau_1|, the paper's metric: it tabulates one actuator, presumably actuator 1); the "
        "**worst actuator** (the largest per-actuator peak share; a lightly loaded actuator has a "
        "small peak total, so a small h is a large share of it); the **common scale** (the "
        "largest |h| of any actuator over the largest |tau| of any actuator). The paper's \"about "
        f'1 %" is the first: its Table 2 gives {pct(published_shares(TABLE_2).velocity)} for its '
        "one actuator.",
        "",
    ]
    mrows = []
    for sp in SPEEDS:
        for lm in LINK_MODELS:
            sh = study.share[(sp, "speed", lm)]
            worst = int(np.argmax(sh.peak_velocity))
            mrows.append(
                [
                    f"{100 * sp:g} cm/s",
                    lm,
                    f"{pct(sh.peak_velocity[0])} (peak total {num(sh.peak_total[0])} N)",
                    f"{pct(sh.peak_velocity[worst])} (actuator {worst + 1}, "
                    f"peak total {num(sh.peak_total[worst])} N)",
                    pct(sh.common_velocity),
                ]
            )
    lines += _table(
        [
            "Vmax",
            "link model",
            "actuator 1 (the paper's metric)",
            "worst actuator",
            "common scale",
        ],
        mrows,
    ) + [""]
    lines += [
        "Verdicts (speed reading, both link models; the velocity share on actuator 1, the eq (57) "
        "error on the worst actuator):",
        "",
    ]
    vrows = []
    for lm in LINK_MODELS:
        v1 = [study.share[(sp, "speed", lm)].peak_velocity[0] for sp in SPEEDS]
        i = [_max_share(study, sp, lm, "peak_inertial") for sp in SPEEDS]
        e = [_max_share(study, sp, lm, "simplified_error") for sp in SPEEDS]
        holds, fails = velocity_by_actuator(study, lm)
        vrows += [
            [
                f"velocity products about {pct(CLAIMED_VELOCITY_SHARE)} at both speeds",
                lm,
                f"actuator 1: {pct(v1[0])} / {pct(v1[1])}",
                f"{velocity_verdict(*v1)} on actuator 1; "
                f"below 2 % on actuators {_list(holds)}, above on {_list(fails)}",
            ],
            [
                f"inertial share from about {pct(CLAIMED_INERTIAL_SHARES[0])} to about "
                f"{pct(CLAIMED_INERTIAL_SHARES[1])}",
                lm,
                f"{pct(i[0])} / {pct(i[1])}",
                inertial_verdict(*i),
            ],
            [
                "eq (57) error about 1 % at most",
                lm,
                f"{pct(e[0])} / {pct(e[1])}",
                error_verdict(*e),
            ],
        ]
    lines += _table(
        ["claim", "link model", f"ours at {100 * slow:g} / {100 * fast:g} cm/s", "verdict"], vrows
    )
    fast_share = study.share[(fast, "speed", "paper")]
    order = np.argsort(-fast_share.peak_total)
    heavy, light = sorted(int(i) + 1 for i in order[:3]), sorted(int(i) + 1 for i in order[3:])
    v_heavy = max(fast_share.peak_velocity[i - 1] for i in heavy)
    v_light = max(fast_share.peak_velocity[i - 1] for i in light)
    split = v_heavy <= 0.02 < v_light
    lines += [
        "",
        "At 17 cm/s (link model `paper`) the three actuators with the largest peak force "
        f"(actuators {_list(heavy)}) have velocity shares of at most {pct(v_heavy)}, the three "
        f"lightly loaded ones (actuators {_list(light)}) up to {pct(v_light)}: the same velocity "
        "products are a larger share of a smaller total. "
        + (
            "So the claim **holds for the heavily loaded actuators and fails for the lightly "
            "loaded ones**: about 1 % or less of the force an actuator must be sized for (its "
            "peak), but not as a relative error of every actuator's computed force."
            if split
            else "The loading does not split the verdict here."
        ),
    ]
    ratio = (fast / slow) ** 2
    vel_ratio = np.max(np.abs(study.dense[(fast, "speed", "paper")].forces.velocity)) / np.max(
        np.abs(study.dense[(fast, "speed", "point_mass")].forces.velocity)
    )
    lines += [
        "",
        "Why: the inertial and velocity-product forces at a given point of the path scale exactly "
        f"as 1/T^2, i.e. by (17/0.7)^2 = {ratio:.4g} between the two speeds, while gravity does "
        "not change. The shares therefore depend mostly on how much static (gravity) load the "
        "actuators carry, which is where our model and the paper's tables differ most (section "
        "1). The paper's own Table 1 has a velocity share of "
        f"{pct(published_shares(TABLE_1).velocity)}, not about 1 %. The paper's link model, which "
        f"drops the azimuthal rotation of the links, gives velocity products {vel_ratio:.3g} "
        "times those of the full point mass at 17 cm/s (peak over the actuators); in the "
        "point-mass model the d1 q part of a link's centre of mass moves rigidly with the payload "
        "under a pure translation and contributes no velocity products at all. The error of eq "
        "(57) equals the velocity-product term exactly (tested).",
        "",
    ]
    lines += ["<details>", "<summary>Per-actuator shares (speed reading)</summary>", ""]
    prow = []
    for sp in SPEEDS:
        for lm in LINK_MODELS:
            s = study.share[(sp, "speed", lm)]
            for i in range(6):
                prow.append(
                    [
                        f"{100 * sp:g} cm/s",
                        lm,
                        i + 1,
                        num(s.peak_total[i]),
                        pct(s.peak_velocity[i]),
                        pct(s.rms_velocity[i]),
                        pct(s.peak_inertial[i]),
                        pct(s.rms_inertial[i]),
                    ]
                )
    lines += _table(
        [
            "Vmax",
            "link model",
            "actuator",
            "peak total [N]",
            "velocity (peak)",
            "velocity (RMS)",
            "inertial (peak)",
            "inertial (RMS)",
        ],
        prow,
    )
    lines += ["", "</details>", ""]
    return lines


def _sweeps(study: Study) -> list[str]:
    fixed_T = study.sweeps[0].fixed_duration if study.sweeps else float("nan")
    e57 = max(
        float(np.nanmax(np.abs(r.peaks_57[t] / r.timed(t)["paper"] - 1.0)))
        for r in study.sweeps
        for t in ("fixed", "retimed")
    )
    ok = [r.judged for r in study.sweeps]
    same = all(
        np.array_equal(
            trend(r.values[j], r.peaks_57["fixed"][j]),
            trend(r.values[j], r.peaks_fixed["paper"][j]),
        )
        for r, j in zip(study.sweeps, ok, strict=True)
    )
    lines = [
        "## 3. The parameter studies (Figs 8-11)",
        "",
        "The ellipse of eq (55), every other parameter as in eq (58) and the defaults above, "
        "timed two ways: **fixed time** - the same motion for every parameter value, the quintic "
        f"law in {fixed_T:.4g} s (the duration of the design point at Vmax = "
        f"{100 * SWEEP_SPEED:g} cm/s); **re-timed** - the duration recomputed for every value so "
        f"that the peak actuator speed is {100 * SWEEP_SPEED:g} cm/s. A geometry that moves the "
        "actuators less along the ellipse gets a shorter re-timed path, and its inertial forces "
        "grow as 1/T^2: re-timing multiplies the peaks near a singular geometry. The paper does "
        'not say how it timed the studies; its wording (the end-effector "tracks the path '
        'specified in (55)" with only the one parameter changed) reads as the same motion, i.e. '
        "fixed time. The verdicts use fixed time; the re-timed verdict is shown beside it.",
        "",
        "Plotted: the peak over the path of |tau_i| for each link pair on one logarithmic scale "
        "per figure, solid = `paper` link model, dashed = `point_mass`, thick = fixed time, thin "
        "= re-timed. Values whose ellipse leaves the workspace are flagged, skipped and shaded "
        "grey. theta_A = theta_B is an architecture singularity (the joint hexagons are similar; "
        f"{_singular_cond_text(study)} at home): the theta_A sweep crosses it at the eq "
        "(58) theta_B, the theta_B sweep starts near it at the eq (58) theta_A. The span of "
        f"+-{math.degrees(SINGULAR_SPAN):g} deg around it is shaded red, and the trends are "
        "judged on the values on the design point's side of it, outside the span.",
        "",
        "Model: the paper says the studies use its simplified model, eq (57). This reproduction "
        "uses the full eq (45) (the velocity products kept) because the simplification is one of "
        "the claims under test (section 2), and the full model costs no more here (section 5); "
        f"with eq (57) instead, the peak forces of the studies change by at most {pct(e57)} (link "
        "model `paper`, both timings), and the per-actuator trends on the judged values (fixed "
        "time) " + ("are the same." if same else "are not all the same."),
        "",
        "Note on Fig 9: l_ci = d0 + d1 l_i with d1 = m1/(2m) (eq 40), so a larger m1 moves the "
        "centroid AWAY from the base; the paper's claim (\"closer to the base reduces the "
        'forces") means the forces should grow with m1. Note on Fig 8: at fixed m1 a larger m '
        "also lowers d1, i.e. it moves the centroid toward the base.",
        "",
    ]
    names = {1: "increasing", -1: "decreasing", 0: "not monotonic"}
    for result in study.sweeps:
        spec = result.spec
        verdict, trends, changes = guideline_verdict(result, "fixed")
        re_verdict = guideline_verdict(result, "retimed")[0]
        x = result.values * spec.scale
        lines += [
            f"### Fig {spec.figure}: {spec.field}",
            "",
            f"![Fig {spec.figure}](paper/fig{spec.figure}_{spec.field}.png)",
            "",
            f"Range: {spec.label} from {x[0]:g} to {x[-1]:g} ({x.size} values); paper's "
            f"guideline: {spec.claim}.",
            "",
        ]
        flagged = [
            f"{xv:g} ({why})"
            for xv, ok, why in zip(x, result.valid, result.reasons, strict=True)
            if not ok
        ]
        lines += [
            f"Outside the workspace (skipped): {'; '.join(flagged) if flagged else 'none'}.",
            "",
        ]
        if np.isfinite(result.singular):
            sx = result.singular * spec.scale
            span = math.degrees(SINGULAR_SPAN)
            lines += [
                f"Architecture singularity {spec.field} = {spec.singular_with} at {sx:.4g} "
                f"{spec.unit}: marked inside {sx - span:.4g} .. {sx + span:.4g} {spec.unit}; "
                f"judged: {_list(f'{v:g}' for v in x[result.judged])} {spec.unit}.",
                "",
            ]
        f_max = study.params.f_max
        over = [
            f"{xv:g}"
            for xv, ok, pk in zip(x, result.valid, result.peaks["point_mass"], strict=True)
            if ok and np.max(pk) > f_max
        ]
        ratio = np.nanmax(result.peaks["paper"], axis=1) / np.nanmax(
            result.peaks_fixed["paper"], axis=1
        )
        lines += [
            "Per value, the largest condition number of J along the ellipse, the re-timed "
            "duration and the ratio of the re-timed to the fixed-time largest peak force (link "
            "model `paper`): "
            + ", ".join(
                f"{xv:g}: {c:.3g} / {T:.3g} s / {q:.3g}"
                for xv, c, T, q in zip(x, result.cond, result.durations, ratio, strict=True)
            )
            + ". "
            f"Re-timed values whose peak force exceeds the actuator limit f_max = {f_max:g} N "
            f"(kept, not skipped): {', '.join(over) if over else 'none'}. Largest difference "
            "between the link models' peak forces: "
            f"{pct(np.nanmax(np.abs(result.peaks['point_mass'] / result.peaks['paper'] - 1)))}. "
            "At the eq (58) value both timings are the same motion.",
            "",
        ]
        ok = result.judged
        rows = []
        for lm in LINK_MODELS:
            for i in range(6):
                pf, pr = result.peaks_fixed[lm][ok], result.peaks[lm][ok]
                rows.append(
                    [
                        lm,
                        i + 1,
                        num(pf[0, i]),
                        num(pf[-1, i]),
                        pct(changes[lm][i]),
                        names[int(trends[lm][i])],
                        num(pr[0, i]),
                        num(pr[-1, i]),
                    ]
                )
        lo, hi = x[ok][0], x[ok][-1]
        lines += _table(
            [
                "link model",
                "actuator",
                f"fixed time: peak at {lo:g} [N]",
                f"at {hi:g} [N]",
                "change",
                "trend",
                f"re-timed: peak at {lo:g} [N]",
                f"at {hi:g} [N]",
            ],
            rows,
        )
        ranges = "; ".join(f"`{lm}`: {guideline_range(study, result, lm)}" for lm in LINK_MODELS)
        lines += [
            "",
            "Fixed time: all six actuators follow the paper's direction, around eq (58), on: "
            f"{ranges}. Verdict: **{verdict}** (re-timed: {re_verdict}).",
            "",
        ]
    return lines


def _singular_cond_text(study: Study) -> str:
    """Cond J at home for the architecture singularity theta_A = theta_B (eq 58's theta_B).

    Beyond 1e12 the figure is round-off (J is singular in exact arithmetic, and its size changes
    by orders of magnitude with the last bits of J), so only the bound is stated.
    """
    from ckcm_ros.model import CkcmModel

    p = study.params.replace(theta_A=study.params.theta_B)
    model = CkcmModel(p)
    cond = float(np.linalg.cond(model.jacobian(model.home_pose())))
    return "cond J > 1e12, singular to round-off," if cond > 1e12 else f"cond J = {cond:.2g}"


def _summary(study: Study) -> list[str]:
    rows = []
    t1 = study.tables[(TABLE_1.name, "speed", "paper")]
    t2 = study.tables[(TABLE_2.name, "speed", "paper")]
    dur_ok = abs(t1.duration / 3.0 - 1) <= 0.1 and abs(t2.duration / 0.5 - 1) <= 0.1
    rows.append(
        [
            "durations 3 s (0.7 cm/s) and 0.5 s (17 cm/s)",
            "3 s / 0.5 s",
            f"{t1.duration:.4g} s / {t2.duration:.4g} s",
            HOLDS if dur_ok else FAILS,
        ]
    )
    rows.append(
        [
            "actuator-1 gravity force at t = 0",
            f"{TABLE_1.rows[0][3]:g} N",
            f"{num(t1.forces.gravity[0, 0])} N",
            FAILS,
        ]
    )
    for lm in LINK_MODELS:
        v = [_max_share(study, sp, lm, "peak_velocity") for sp in SPEEDS]
        i = [_max_share(study, sp, lm, "peak_inertial") for sp in SPEEDS]
        e = [_max_share(study, sp, lm, "simplified_error") for sp in SPEEDS]
        v1 = [study.share[(sp, "speed", lm)].peak_velocity[0] for sp in SPEEDS]
        vc = [study.share[(sp, "speed", lm)].common_velocity for sp in SPEEDS]
        i1 = [study.share[(sp, "speed", lm)].peak_inertial[0] for sp in SPEEDS]
        holds, fails = velocity_by_actuator(study, lm)
        rows.append(
            [
                f"velocity-product share about 1 % at both speeds ({lm})",
                "about 1 %",
                f"actuator 1 {pct(v1[0])} / {pct(v1[1])}; common scale {pct(vc[0])} / "
                f"{pct(vc[1])}; worst actuator {pct(v[0])} / {pct(v[1])}",
                f"{velocity_verdict(*v1)} on actuator 1 (the paper's metric); at most 2 % on "
                f"actuators {_list(holds)}, above on {_list(fails)}",
            ]
        )
        rows.append(
            [
                f"inertial share 1 % -> 100 % ({lm})",
                "1 % -> 100 %",
                f"{pct(i[0])} -> {pct(i[1])} (actuator 1: {pct(i1[0])} -> {pct(i1[1])})",
                inertial_verdict(*i),
            ]
        )
        rows.append(
            [
                f"eq (57) error about 1 % at most ({lm})",
                "about 1 %",
                f"{pct(e[0])} / {pct(e[1])}",
                error_verdict(*e),
            ]
        )
    for result in study.sweeps:
        verdict, trends, changes = guideline_verdict(result, "fixed")
        want = result.spec.expected
        mono = {lm: int(np.sum(trends[lm] == want)) for lm in LINK_MODELS}
        rows.append(
            [
                f"Fig {result.spec.figure}: {result.spec.claim}",
                "-",
                "fixed time, judged range; "
                + "; ".join(
                    f"{lm}: {mono[lm]}/6 monotonic, all six in the paper's direction on "
                    f"{guideline_range(study, result, lm)}, change {pct(np.min(changes[lm]))} .. "
                    f"{pct(np.max(changes[lm]))}"
                    for lm in LINK_MODELS
                ),
                f"{verdict} (re-timed: {guideline_verdict(result, 'retimed')[0]})",
            ]
        )
    return (
        ["## Summary of verdicts", ""]
        + _table(["claim", "paper", "ours", "verdict"], rows)
        + [
            "",
            "Shares are the largest over the six actuators, speed reading, at 0.7 / 17 cm/s; "
            "verdict rules:",
            "",
        ]
        + [f"* {r}" for r in VERDICT_RULES]
        + [""]
    )


def load_model_bench(path: Path = MODEL_BENCH) -> dict:
    """The committed timing figures of the model (``{}`` if there are none)."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}


def _speed(bench: dict) -> list[str]:
    """Section 5: what eq (57) saves in computation (the paper's argument for it), as measured."""
    lines = [
        "## 5. The speed of eq (57) against the full model",
        "",
        "The paper's argument for eq (57) is computation. Measured with the compiled kernels of "
        f"`ckcm_ros.model` (`{MODEL_BENCH_COMMAND}`; the best of the repeats, the cost without "
        "interference from the other processes of a shared machine; single pose = one call, "
        "batched = one call for N poses):",
        "",
    ]
    inv = bench.get("inverse_dynamics", {})
    rows, single, batched = [], [], []
    for key in sorted(k for k in inv if not k.endswith(" eq 57")):
        full, simple = inv[key], inv.get(f"{key} eq 57")
        if simple is None:
            continue
        t45, t57 = full["single_us_best"], simple["single_us_best"]
        r45, r57 = full["batch_poses_per_s_best"], simple["batch_poses_per_s_best"]
        single.append(1.0 - t57 / t45)
        batched.append(1.0 - r45 / r57)
        rows.append(
            [
                f"`{key}`",
                f"{t45:.3g} us",
                f"{t57:.3g} us",
                f"{t45 / t57:.3g}",
                f"{r45:,.0f}",
                f"{r57:,.0f}",
                f"{r57 / r45:.3g}",
            ]
        )
    if not rows:
        return lines + [
            f"Not measured here: `{MODEL_BENCH}` is missing; run `{MODEL_BENCH_COMMAND}`.",
            "",
        ]
    lines += _table(
        [
            "link model / platform inertia",
            "eq (45) single pose",
            "eq (57) single pose",
            "speed-up",
            "eq (45) batched [poses/s]",
            "eq (57) batched [poses/s]",
            "speed-up",
        ],
        rows,
    )
    lines += [
        "",
        f"N = {bench.get('n_batch', '?')}, {bench.get('repeats', '?')} repeats, load average "
        f"{bench.get('load_average_1min_before', float('nan')):.2f} before and "
        f"{bench.get('load_average_1min_after', float('nan')):.2f} after the run on "
        f"{bench.get('cores', '?')} cores. Dropping the velocity products saves "
        f"{pct(min(single))} .. {pct(max(single))} of the time of a single pose (the call, the "
        f"kinematics and the Jacobian solve dominate it) and {pct(min(batched))} .. "
        f"{pct(max(batched))} batched. Either is far below a 1 ms control period, so this "
        "implementation has no need of the simplification.",
        "",
    ]
    return lines


def render(study: Study, bench: dict | None = None) -> str:
    """The whole report as markdown text.

    ``bench``: the timing figures, default `load_model_bench`.
    """
    mode = "quick (reduced sweeps, coarse sampling)" if study.quick else "full"
    lines = [
        "# Nguyen & Pooran (1989), section 4, reproduced with ckcm_ros.model",
        "",
        "Generated by `ckcm_paper --out DIR" + (" --quick" if study.quick else "") + "` "
        f"({mode}; {study.samples} samples per path); do not edit by hand: the committed copy "
        "docs/paper_reproduction.md is regenerated with `ckcm_paper --out docs` (a test checks it "
        "is current). The published numbers are copied from the paper's text; the paper's figures "
        "are not available, so Figs 8-11 are compared with the guidelines the paper draws from "
        "them.",
        "",
    ]
    lines += _summary(study)
    lines += _assumptions(study)
    lines += [
        "## 1. Tables 1 and 2",
        "",
        "![actuator 1 along the ellipse](paper/tables_actuator1.png)",
        "",
        "Actuator 1 along the path (speed reading): lines are ours (solid `paper`, dashed "
        "`point_mass` link model), circles the published rows; time is normalised by each path's "
        "own duration.",
        "",
    ]
    lines += _durations(study)
    lines += _force_tables(study)
    lines += _simplification(study)
    lines += _sweeps(study)
    lines += ["## 4. What the paper's link simplification costs", ""]
    lines += _link_model_cost(study)
    lines += _speed(bench if bench is not None else load_model_bench())
    return "\n".join(lines).rstrip() + "\n"


def _link_model_cost(study: Study) -> list[str]:
    rows = []
    for table in TABLES:
        a = study.share[(table.speed, "speed", "paper")].peak_total
        b = study.share[(table.speed, "speed", "point_mass")].peak_total
        da = study.dense[(table.speed, "speed", "paper")].forces
        db = study.dense[(table.speed, "speed", "point_mass")].forces
        rows.append(
            [
                f"{100 * table.speed:g} cm/s",
                num(np.max(np.abs(db.total - da.total))),
                pct(np.max(np.abs(b / a - 1))),
                num(np.max(np.abs(da.velocity))),
                num(np.max(np.abs(db.velocity))),
                num(np.max(np.abs(da.inertial))),
                num(np.max(np.abs(db.inertial))),
            ]
        )
    diffs = [
        (
            float(
                np.nanmax(
                    np.abs(
                        r.peaks["point_mass"] / r.peaks["paper"] - 1,
                        where=r.valid[:, None],
                        out=np.zeros((r.values.size, 6)),
                    ),
                    axis=1,
                )[k]
            ),
            r,
            k,
        )
        for r in study.sweeps
        for k in range(r.values.size)
    ]
    sweep_diff, where, at = max(diffs, key=lambda d: d[0])
    lines = _table(
        [
            "Vmax",
            "max |tau(point_mass) - tau(paper)| [N]",
            "largest change of a peak force",
            "max |velocity| paper [N]",
            "max |velocity| point_mass [N]",
            "max |inertial| paper [N]",
            "max |inertial| point_mass [N]",
        ],
        rows,
    )
    fast = (
        study.dense[(SPEEDS[1], "speed", "paper")].forces,
        study.dense[(SPEEDS[1], "speed", "point_mass")].forces,
    )
    inertial = np.max(np.abs(fast[1].inertial)) / np.max(np.abs(fast[0].inertial))
    velocity = np.max(np.abs(fast[1].velocity)) / np.max(np.abs(fast[0].velocity))
    gravity = np.max(np.abs(fast[1].gravity - fast[0].gravity))
    lines += [
        "",
        "Gravity is the same in both link models (same centres of mass; largest difference "
        f"{num(gravity)} N). At 17 cm/s the full point mass has {inertial:.3g} times the peak "
        f"inertial force and {velocity:.3g} times the peak velocity products of the paper's link "
        "model (which drops the azimuthal link rotation of eq 39). Over all the parameter studies "
        "the largest relative difference between the two link models' peak forces is "
        f"{pct(sweep_diff)} (Fig {where.spec.figure}, {where.spec.field} = "
        f"{where.values[at] * where.spec.scale:g}).",
        "",
    ]
    return lines
