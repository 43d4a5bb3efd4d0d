"""ckcm_identify: the grasped payload of a recorded run, by batch least squares (docs/payload.md).

For every ``actuator/state`` sample of an arm (lengths, rates, applied forces), the measured pose
and rates come from the model's forward kinematics (`CkcmModel.measured_state`), the accelerations
from a central difference of the rates over ``--smooth`` samples on each side, and the payload's
share of the applied forces is

    y = tau - tau_model(phi, phidot, phiddot) = J^-T Y pi + v          (eqs 45, 56; `payload`)

with the model of the machine without a payload. Stacking every sample gives one linear least
squares problem in pi. The tool prints the estimate, 95 % confidence intervals (from the residual
variance, and for the centre of mass and the inertia about it by sampling the parameters'
distribution), whether the motion excited every parameter, and plots the estimate over the run
(the least-squares solution of the data up to each time).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ckcm_ros.bag.metadata import BagError
from ckcm_ros.model import CkcmModel, CkcmParams
from ckcm_ros.model import payload as pl
from ckcm_ros.tools.analysis.data import ArmData, load_bag

#: half-width of the 95 % interval of a normal distribution, in standard deviations
Z95 = 1.959964
#: largest 95 % half-width of a scaled parameter (kg) for it to count as excited
EXCITED_HALF_WIDTH = 0.05
_PLOT_POINTS = 200
_SAMPLES = 4000


@dataclass
class Identification:
    """The batch estimate of one arm."""

    pi: np.ndarray  # (10,) least-squares solution
    covariance: np.ndarray  # (10, 10)
    sigma: float  # N, residual standard deviation of one actuator force
    condition: float  # of the stacked regressor in scaled parameters
    excited: np.ndarray  # (10,) bool
    samples: int
    times: np.ndarray  # s, for the running estimate
    running: np.ndarray  # (len(times), 10)

    @property
    def payload(self) -> pl.RigidPayload:
        """The estimate, projected onto the physically consistent set."""
        return pl.RigidPayload.from_parameters(pl.project_physical(self.pi))


def regression_data(arm: ArmData, model: CkcmModel, smooth: int = 5):
    """(t [s], H (N, 6, 10), y (N, 6)) of an arm's ``actuator/state`` samples."""
    state = arm.get("state")
    if state is None or len(state) < 2 * smooth + 2:
        raise BagError(f"{arm.namespace}: too few actuator/state samples to identify a payload")
    t = (state.stamp - state.stamp[0]) * 1e-9
    lengths, rates, tau = (state.values[k] for k in ("position", "velocity", "effort"))
    phi, phid = np.empty_like(lengths), np.empty_like(rates)
    guess = model.home_pose()
    good = np.ones(len(t), dtype=bool)
    for k in range(len(t)):
        ms = model.measured_state(lengths[k], rates[k], guess)
        phi[k], phid[k] = ms.pose, ms.phid
        good[k] = bool(ms.converged)
        if good[k]:
            guess = ms.pose
    s = slice(smooth, len(t) - smooth)
    span = t[2 * smooth :] - t[: -2 * smooth]
    phidd = (phid[2 * smooth :] - phid[: -2 * smooth]) / np.where(span > 0, span, np.nan)[:, None]
    phi, phid, tau, t, good = phi[s], phid[s], tau[s], t[s], good[s]
    good &= np.all(np.isfinite(phidd), axis=-1)
    phi, phid, phidd, tau, t = phi[good], phid[good], phidd[good], tau[good], t[good]
    y = tau - model.actuator_forces(phi, phid, phidd).total
    Y = pl.regressor(phi, phid, phidd, np.asarray(model.params.g, dtype=float))
    H = np.linalg.solve(np.swapaxes(model.jacobian(phi), -1, -2), Y)
    return t, H, y


def identify(t, H, y, length_scale: float, force_noise: float = 1.0) -> Identification:
    """Batch least squares of y = H pi over every sample, with the running estimate over time.

    A parameter counts as excited when its 95 % half-width, scaled by `length_scale` (kg), is at
    most `EXCITED_HALF_WIDTH` for a force noise of the residual's or ``force_noise`` [N], whichever
    is larger: a noise-free run does not make a weak motion informative.
    """
    scale = np.array([1.0] + [length_scale] * 3 + [length_scale**2] * 6)
    Hs = H * scale
    rows, values = Hs.reshape(-1, 10), y.reshape(-1)
    sv = np.linalg.svd(rows, compute_uv=False)
    theta, *_ = np.linalg.lstsq(rows, values, rcond=None)
    dof = max(rows.shape[0] - 10, 1)
    sigma = float(np.sqrt(np.sum((values - rows @ theta) ** 2) / dof))
    cov_s = sigma**2 * np.linalg.pinv(rows.T @ rows)
    # excitation: the variance the motion leaves for a force noise of at least force_noise, with
    # the directions it does not reach at all (eigenvalues of H^T H at rounding level) infinite
    w, V = np.linalg.eigh(rows.T @ rows)
    reached = w > w[-1] * 1e-12
    var = (V[:, reached] ** 2) @ (1.0 / w[reached])
    var[np.any(V[:, ~reached] ** 2 > 1e-12, axis=1)] = np.inf
    excited = Z95 * max(sigma, force_noise) * np.sqrt(var) <= EXCITED_HALF_WIDTH
    # running solution: normal equations accumulated sample by sample
    A = np.cumsum(np.einsum("nki,nkj->nij", Hs, Hs), axis=0)
    b = np.cumsum(np.einsum("nki,nk->ni", Hs, y), axis=0)
    picks = np.unique(np.linspace(0, len(t) - 1, _PLOT_POINTS).astype(int))
    running = np.array([np.linalg.lstsq(A[k], b[k], rcond=None)[0] for k in picks]) * scale
    return Identification(
        theta * scale,
        cov_s * np.outer(scale, scale),
        sigma,
        float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf"),
        excited,
        len(t),
        t[picks],
        running,
    )


def _intervals(ident: Identification, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """95 % intervals of mass, com (3) and inertia about the com (6), by sampling pi."""
    draws = rng.multivariate_normal(ident.pi, ident.covariance, size=_SAMPLES, method="eigh")
    mass = draws[:, 0]
    com = draws[:, 1:4] / np.where(np.abs(mass) > 1e-9, mass, np.nan)[:, None]
    I_c = pl.inertia_entries(
        pl.inertia_matrix(draws[:, 4:10])
        - mass[:, None, None]
        * (np.sum(com * com, -1)[:, None, None] * np.eye(3) - com[:, :, None] * com[:, None, :])
    )
    return {
        k: np.nanpercentile(v, [2.5, 97.5], axis=0)
        for k, v in (("mass", mass), ("com", com), ("inertia", I_c))
    }


def report(namespace: str, ident: Identification, rng: np.random.Generator) -> str:
    """The console text of one arm."""
    est = ident.payload
    ci = _intervals(ident, rng)
    lines = [
        f"{namespace}: {ident.samples} samples, force residual {ident.sigma:.3g} N, "
        f"regressor condition {ident.condition:.3g}",
        f"  mass    {est.mass:10.4f} kg    95 % [{ci['mass'][0]:.4f}, {ci['mass'][1]:.4f}]",
    ]
    for k, axis in enumerate("xyz"):
        lines.append(
            f"  com {axis}   {est.com[k]:10.5f} m     95 % [{ci['com'][0][k]:.5f}, "
            f"{ci['com'][1][k]:.5f}]"
        )
    for k, name in enumerate(pl.INERTIA_ENTRIES):
        lines.append(
            f"  {name:<7} {est.inertia[k]:10.5f} kg m^2 95 % [{ci['inertia'][0][k]:.5f}, "
            f"{ci['inertia'][1][k]:.5f}]  (about the centre of mass, in the payload frame)"
        )
    missing = [n for n, ok in zip(pl.PARAMETER_NAMES, ident.excited, strict=True) if not ok]
    lines.append(
        "  excitation: every parameter excited"
        if not missing
        else "  excitation: NOT excited (95 % half-width above "
        f"{EXCITED_HALF_WIDTH} kg scaled at the force noise): {', '.join(missing)}"
    )
    return "\n".join(lines)


def plot(namespace: str, ident: Identification, path: Path) -> Path:
    """The running estimate: mass, centre of mass and the inertia entries about the origin."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = ident.running
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    axes[0].plot(ident.times, r[:, 0], label="mass")
    axes[0].set_ylabel("kg")
    mass = np.where(np.abs(r[:, 0]) > 1e-9, r[:, 0], np.nan)
    for k, axis in enumerate("xyz"):
        axes[1].plot(ident.times, r[:, 1 + k] / mass * 1e3, label=f"com {axis}")
    axes[1].set_ylabel("mm")
    for k, name in enumerate(pl.PARAMETER_NAMES[4:]):
        axes[2].plot(ident.times, r[:, 4 + k], label=name)
    axes[2].set_ylabel("kg m^2 (about the payload frame origin)")
    axes[2].set_xlabel("time since the first sample [s]")
    for ax in axes:
        ax.legend(loc="best", fontsize="small", ncol=3)
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"{namespace}: payload estimate from the data up to each time")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    """The ``ckcm_identify`` command: identify the payload from a bag; returns the exit code."""
    ap = argparse.ArgumentParser(prog="ckcm_identify", description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "bag", type=Path, help="bag directory (metadata.yaml + .mcap) or one .mcap file"
    )
    ap.add_argument(
        "--params",
        type=Path,
        default=None,
        help="machine parameters (a params file such as config/ckcm_params.yaml; "
        "default: the CkcmParams defaults)",
    )
    ap.add_argument("--link-model", default="point_mass", choices=("paper", "point_mass"))
    ap.add_argument("--platform-inertia", default="body", choices=("paper", "body"))
    ap.add_argument(
        "--smooth",
        type=int,
        default=5,
        help="samples on each side of the central difference for the accelerations",
    )
    ap.add_argument(
        "--force-noise",
        type=float,
        default=1.0,
        help="force noise [N] of the load cells, at least, for judging the excitation",
    )
    ap.add_argument(
        "--out", type=Path, default=None, help="directory of the plots (default: BAG_identify)"
    )
    args = ap.parse_args(argv)
    try:
        params = CkcmParams.from_yaml(args.params) if args.params else CkcmParams()
        model = CkcmModel(
            params, link_model=args.link_model, platform_inertia=args.platform_inertia
        )
        arms, _ = load_bag(args.bag, progress=False)
        if not arms:
            raise BagError(f"{args.bag}: no CKCM topics")
        out = args.out or args.bag.resolve().with_name(args.bag.resolve().name + "_identify")
        out.mkdir(parents=True, exist_ok=True)
        rng = np.random.default_rng(0)
        for ns in sorted(arms):
            ident = identify(
                *regression_data(arms[ns], model, args.smooth), params.r_A, args.force_noise
            )
            print(report(ns, ident, rng))
            name = ns.strip("/") or "root"
            print(f"  plot: {plot(ns, ident, out / f'payload_{name}.png')}")
    except (BagError, OSError, ValueError) as exc:
        print(f"ckcm_identify: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
