"""Online payload identification in the closed loop: the figures of docs/benchmarks.md.

The loop is the product's model code without transport, stepped at 1 kHz in lockstep: the plant
(`model.plant.Plant`, RK4, carrying the part), the computed-torque law (`model.controller`), and
the identification the inverse-dynamics node runs (`model.payload_estimator.OnlineIdentification`),
fed with the measured state (forward kinematics of the measured lengths) and the applied forces.
The motion is the node's autonomous plan: the paper's ellipse at 17 cm/s, a jerk-limited move to
home, then the excitation of ``~/run_excitation`` (model.excitation, 5 s).

The part: 10 kg at c = (0.05, 0.02, -0.03) m in the payload frame, with the inertia about its
centre of mass of a 0.2 x 0.15 x 0.1 m block, tilted (non-diagonal). The controller starts from no
payload.

    python bench/bench_payload.py            # every case, a table; --json FILE for the figures
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from ckcm_ros.model import CkcmModel, CkcmParams
from ckcm_ros.model import controller as law
from ckcm_ros.model import payload as pl
from ckcm_ros.model.excitation import excitation
from ckcm_ros.model.motion import Chain, JerkLimitedMove, Limits, Planner
from ckcm_ros.model.payload_estimator import (
    EstimatorConfig,
    OnlineIdentification,
    PayloadEstimator,
)
from ckcm_ros.model.plant import Plant, PlantState
from ckcm_ros.model.trajectory import EllipseTrajectory
from ckcm_ros.ros.vocabulary import PayloadAdapt

DT = 1e-3
#: the issue's part (inertia about its centre: a 10 kg block 0.2 x 0.15 x 0.1 m, tilted)
PART = pl.RigidPayload(
    10.0, (0.05, 0.02, -0.03), (0.0271, 0.0030, -0.0020, 0.0417, 0.0025, 0.0521)
)
GAINS = law.Gains.of(3600.0, 120.0, 3600.0, 120.0)


@dataclass
class Case:
    """One closed-loop case: identification mode, measurement noise, an optional release."""

    name: str
    adapt: PayloadAdapt = PayloadAdapt.ESTIMATE
    noise_length: float = 0.0  # m
    noise_rate: float = 0.0  # m/s
    noise_force: float = 0.0  # N
    release_at: float | None = None  # s: the plant lets the part go
    seed: int = 1


@dataclass
class Run:
    """A case's result: per-step estimate, truth and tracking error, detected changes, CPU."""

    t: np.ndarray
    estimates: np.ndarray  # (N, 10) pi after each step
    truth: np.ndarray  # (N, 10) the plant's pi
    tracking: np.ndarray  # (N,) position error [m]
    changes: list = field(default_factory=list)  # times of detected payload changes [s]
    cpu_per_step: float = 0.0  # s of CPU in the identification per control step


def motion(model: CkcmModel):
    """The autonomous plan: the ellipse, a jerk-limited move home, the excitation."""
    p = model.params
    ellipse = EllipseTrajectory(model, 0.17)
    exc = excitation(model, period=5.0)
    limits = Limits(0.9 * p.v_max, 0.9 * p.a_max, 0.9 * p.j_max)
    move = JerkLimitedMove(model, ellipse.end, exc.sample(0.0)[0], limits, Planner())
    return Chain([ellipse, move, exc]), ellipse.sample(np.array(0.0))[0]


def run_case(case: Case, seconds: float | None = None) -> Run:
    """Run one case in the closed loop: the whole plan and 1 s more, or ``seconds``."""
    params = CkcmParams()
    controller = CkcmModel(params)  # exact model, no payload configured
    plan, start = motion(controller)
    duration = plan.duration + 1.0 if seconds is None else seconds
    plant = Plant(controller.with_payload(PART), np.inf)
    ident = OnlineIdentification(
        controller.with_payload(None),
        PayloadEstimator(
            EstimatorConfig(force_noise=max(case.noise_force, 0.1), length_scale=params.r_A)
        ),
        0.5,
    )
    rng = np.random.default_rng(case.seed)
    state, tau = PlantState(start.copy(), np.zeros(6)), np.zeros(6)
    guess = start.copy()
    n = int(round(duration / DT))
    est, truth, err, changes = np.zeros((n, 10)), np.zeros((n, 10)), np.zeros(n), []
    pi_true = PART.parameters()
    cpu = 0.0
    for k in range(n):
        t = k * DT
        if case.release_at is not None and abs(t - case.release_at) < DT / 2:
            plant = Plant(controller.with_payload(None), np.inf)
            pi_true = np.zeros(10)
        lengths = controller.inverse_kinematics(state.phi) + rng.normal(0.0, case.noise_length, 6)
        rates = controller.actuator_velocities(state.phi, state.phid) + rng.normal(
            0.0, case.noise_rate, 6
        )
        ms = controller.measured_state(lengths, rates, guess)
        guess = ms.pose
        measured = law.Measured(int(round(t * 1e9)), lengths, ms.pose, ms.phid)
        c0 = time.process_time()
        if case.adapt != PayloadAdapt.HOLD:
            upd = ident.step(
                measured.t_ns, ms.pose, ms.phid, tau + rng.normal(0.0, case.noise_force, 6)
            )
            if upd is not None and upd.changed:
                changes.append(t)
            if case.adapt == PayloadAdapt.USE:
                controller.carry(ident.used(DT))
        cpu += time.process_time() - c0
        sp = law.Setpoint(*plan.sample(t))
        cmd = law.computed_torque(controller, measured, sp, GAINS, 1.0, int(DT * 1e9))
        tau = np.clip(cmd.tau, -params.f_max, params.f_max)
        state, _ = plant.step(state, tau, DT)
        est[k], truth[k] = ident.estimator.estimate, pi_true
        err[k] = float(np.linalg.norm(state.phi[:3] - plan.sample(t + DT)[0][:3]))
    return Run(np.arange(n) * DT, est, truth, err, changes, cpu / n)


def errors(pi: np.ndarray, truth: pl.RigidPayload) -> dict:
    """Relative mass, absolute centre-of-mass and relative inertia errors of an estimate pi."""
    got = pl.RigidPayload.from_parameters(pi)
    I_true = pl.inertia_matrix(truth.inertia)
    return {
        "mass": abs(got.mass - truth.mass) / truth.mass,
        "com_m": float(np.linalg.norm(np.subtract(got.com, truth.com))),
        "inertia": float(
            np.linalg.norm(pl.inertia_matrix(got.inertia) - I_true) / np.linalg.norm(I_true)
        ),
    }


def consistent(run: Run) -> bool:
    """Whether every estimate of the run is physically consistent, to 1e-9."""
    return bool(np.all(pl.is_physical(run.estimates, tol=1e-9)))


def main(argv: list[str] | None = None) -> int:
    """Run the cases and print their figures as JSON."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", default=None, help="write the figures to this file")
    args = ap.parse_args(argv)
    out: dict = {"load_average": os.getloadavg()}
    at5 = int(round(5.0 / DT)) - 1
    clean = run_case(Case("clean"))
    out["clean"] = {
        "at_5s": errors(clean.estimates[at5], PART),
        "at_end": errors(clean.estimates[-1], PART),
        "consistent": consistent(clean),
        "identification_cpu_us_per_step": clean.cpu_per_step * 1e6,
    }
    noisy = run_case(Case("noisy", noise_length=1e-6, noise_rate=1e-4, noise_force=1.0))
    out["noisy"] = {
        "at_5s": errors(noisy.estimates[at5], PART),
        "at_end": errors(noisy.estimates[-1], PART),
        "consistent": consistent(noisy),
    }
    hold, use = (
        run_case(Case("hold", adapt=PayloadAdapt.HOLD)),
        run_case(Case("use", adapt=PayloadAdapt.USE)),
    )
    skip = int(round(1.0 / DT))
    rms = {
        name: float(np.sqrt(np.mean(r.tracking[skip:] ** 2)))
        for name, r in (("hold", hold), ("use", use))
    }
    out["tracking_rms_m"] = {**rms, "ratio": rms["hold"] / rms["use"]}
    release_at = 6.0
    rel = run_case(Case("release", release_at=release_at))
    after = rel.t >= release_at
    back = np.flatnonzero(after & (np.abs(rel.estimates[:, 0]) <= 0.01 * PART.mass))
    out["release"] = {
        "detected_at_s": [c for c in rel.changes if c >= release_at][:1],
        "within_1pct_after_s": float(rel.t[back[0]] - release_at) if back.size else None,
        "consistent": consistent(rel),
    }
    json.dump(out, sys.stdout, indent=1)
    print()
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
