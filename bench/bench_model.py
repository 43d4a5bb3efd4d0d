#!/usr/bin/env python3
"""Benchmark of the model library, with a 6x6 numpy.linalg.solve as the yardstick.

Measures, on this machine and in the same run:

* single-pose full inverse dynamics: ``model.actuator_forces(phi, phid, phidd)``
  (IK + J + D + h + G + tau), for every (link_model, platform_inertia) option
                                                              -- target <= 3 x one 6x6 solve
* the simplified model of eq (57) (``simplified=True``, velocity products dropped) beside it,
  single and batched
* batched inverse dynamics at N = 10,000 poses: poses/s       -- target >= 1,000,000 /s
  (`kernels.apply` splits a batch across the cores, ``kernels.THREADS``; the same batch in one
  thread is reported beside it)
* forward kinematics from a neighbouring pose to 1e-12 m: Newton iterations -- target <= 5
* single-pose forward kinematics from a neighbouring pose     -- target <= 6 x one 6x6 solve
* batched forward kinematics at N = 10,000: solves/s          -- target >= 50,000 /s
* single-pose and batched forward dynamics ``model.forward_dynamics(phi, phid, tau)``
* single-pose and batched ``model.measured_state(lengths, rates, guess)`` (FK from a neighbouring
  pose, phidot, the singularity measure and the workspace verdict) and
  ``model.check_workspace(phi)``
* a node's start up to its constructor: a fresh interpreter that imports the inverse-dynamics and
  the kinematics nodes (rclpy, the model and everything numba compiles), timed from outside, cold
  (``NUMBA_CACHE_DIR`` a new empty directory: everything compiles, with the compile partner of
  `ckcm_ros.model.compiling` and, for comparison, in one process) and with that cache warm
* the same figures for a 6x6 ``numpy.linalg.solve`` (single call and batched), and the ratios.

Every time is the median over repeats (after a warm-up) of the mean of several calls, timed with
``time.perf_counter``; the best repeat is reported beside it, because the machine is shared and the
minimum shows the cost without interference from other processes. Targets are judged on the median.

    python bench/bench_model.py [--quick] [--json OUT] [--markdown OUT]
    python bench/bench_model.py --imports N [--json OUT]   # only the starts, N alternated rounds
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from ckcm_ros.model import CkcmModel, CkcmParams, kernels

N_BATCH = 10_000
OPTIONS = [("paper", "paper"), ("paper", "body"), ("point_mass", "paper"), ("point_mass", "body")]
#: a neighbouring pose: up to 1 cm and 0.02 rad away (one 100 Hz cycle at 17 cm/s moves 1.7 mm)
NEIGHBOUR = np.array([0.01] * 3 + [0.02] * 3)


class Timing(NamedTuple):
    """Wall time of one call [s]: median and best over the repeats."""

    median: float
    best: float


def timing(fn: Callable[[], object], calls: int, repeats: int) -> Timing:
    """Time ``fn``: ``repeats`` times the mean over ``calls`` calls, after a warm-up."""
    for _ in range(3):
        fn()
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        samples.append((time.perf_counter() - t0) / calls)
    return Timing(statistics.median(samples), min(samples))


def valid_states(model: CkcmModel, n: int, rng: np.random.Generator):
    """N random valid poses around home, with rates and accelerations."""
    home = model.home_pose()
    phi = np.empty((0, 6))
    while len(phi) < n:
        cand = home + rng.uniform(-1, 1, (2 * n, 6)) * np.array([0.15] * 3 + [0.25] * 3)
        phi = np.vstack([phi, cand[model.check_workspace(cand).ok]])
    phi = phi[:n]
    phid = rng.normal(size=(n, 6)) * np.array([0.1] * 3 + [0.3] * 3)
    phidd = rng.normal(size=(n, 6)) * np.array([1.0] * 3 + [3.0] * 3)
    return phi, phid, phidd


#: the nodes whose modules import every compiled function between them: the kernels, the wire
#: kernels and the payload estimator (inverse dynamics), the master's line fit (kinematics); one
#: import of both is a node's start at its worst
NODE_MODULE = "ckcm_ros.nodes.inverse_dynamics, ckcm_ros.nodes.kinematics"


def _timed_imports(env: dict, n: int = 1) -> tuple[float, float]:
    """Wall seconds until ``n`` imports started at once are all done, and their CPU seconds.

    The CPU is the children's, with the compile partner each one reaped. The nodes of a launch
    start together: on a cold cache they share it through the locks of `ckcm_ros.model.compiling`.
    """
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    cmd = [sys.executable, "-c", f"import {NODE_MODULE}"]
    processes = [subprocess.Popen(cmd, env=env) for _ in range(n)]
    if any([p.wait() for p in processes]):
        raise RuntimeError(f"an import of {NODE_MODULE} failed")
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime


#: imports started at once in `import_times`: the three nodes of one arm
TOGETHER = 3


def import_times(rounds: int = 1, together: bool = False) -> dict:
    """Seconds of a fresh interpreter that imports NODE_MODULE, timed from outside.

    Per round: cold (a new empty numba cache) as a user gets it, with the compile partner of
    `ckcm_ros.model.compiling`; cold with ``CKCM_COMPILE_JOBS=1`` (one process compiles all);
    then warm (the cache of the first); with ``together``, also `TOGETHER` cold imports started at
    once on one new cache (wall until the last is done). Rounds alternate the cold imports, so a
    comparison sees the same minutes of this shared machine. The figures are the medians over the
    rounds, and every round's wall and CPU seconds are kept. The import is a node's start up to its
    constructor: rclpy, the model and everything numba compiles.
    """
    runs: dict[str, list] = {"cold": [], "cold_alone": [], "warm": [], "cold_together": []}
    for _ in range(rounds):
        with tempfile.TemporaryDirectory(prefix="ckcm_numba_cache_") as cache:
            env = dict(os.environ, NUMBA_CACHE_DIR=cache)
            runs["cold"].append(_timed_imports(env))
            runs["warm"].append(_timed_imports(env))
        with tempfile.TemporaryDirectory(prefix="ckcm_numba_cache_") as cache:
            env = dict(os.environ, NUMBA_CACHE_DIR=cache, CKCM_COMPILE_JOBS="1")
            runs["cold_alone"].append(_timed_imports(env))
        if together:
            with tempfile.TemporaryDirectory(prefix="ckcm_numba_cache_") as cache:
                env = dict(os.environ, NUMBA_CACHE_DIR=cache)
                runs["cold_together"].append(_timed_imports(env, TOGETHER))
    if not together:
        del runs["cold_together"]
    out: dict = {}
    for name, values in runs.items():
        out[f"import_{name}_s"] = statistics.median(wall for wall, _ in values)
        out[f"import_{name}_cpu_s"] = statistics.median(cpu for _, cpu in values)
        out[f"import_{name}_runs"] = [[round(v, 2) for v in run] for run in values]
    return out


def _figures(single: Timing, batch: Timing, solve1: Timing, solve_n: Timing, unit: str) -> dict:
    return {
        "single_us": single.median * 1e6,
        "single_us_best": single.best * 1e6,
        "single_ratio_to_solve6": single.median / solve1.median,
        f"batch_{unit}_per_s": N_BATCH / batch.median,
        f"batch_{unit}_per_s_best": N_BATCH / batch.best,
        "batch_ratio_to_solve6": solve_n.median / batch.median,
    }


def run(quick: bool) -> dict:
    """Time every figure of the module docstring; returns them and the targets met."""
    repeats = 5 if quick else 21
    calls = 100 if quick else 300
    rng = np.random.default_rng(1989)
    params = CkcmParams.paper()
    results: dict = {
        "machine": platform.platform(),
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "quick": quick,
        "repeats": repeats,
        "n_batch": N_BATCH,
        "load_average_1min_before": os.getloadavg()[0],
        "cores": os.cpu_count(),
    }

    # yardstick: 6x6 numpy.linalg.solve, single and batched
    A = rng.normal(size=(N_BATCH, 6, 6)) + 6 * np.eye(6)
    rhs = rng.normal(size=(N_BATCH, 6, 1))
    solve1 = timing(lambda: np.linalg.solve(A[0], rhs[0]), calls, repeats)
    solve_n = timing(lambda: np.linalg.solve(A, rhs), 1, repeats)
    results["solve6"] = {
        "single_us": solve1.median * 1e6,
        "single_us_best": solve1.best * 1e6,
        "batch_solves_per_s": N_BATCH / solve_n.median,
        "batch_solves_per_s_best": N_BATCH / solve_n.best,
    }

    # inverse dynamics
    inv = {}
    for lm, pi in OPTIONS:
        model = CkcmModel(params, link_model=lm, platform_inertia=pi)
        phi, phid, phidd = valid_states(model, N_BATCH, rng)
        one = (phi[0], phid[0], phidd[0])
        # the loop's values bound as defaults (timing() calls fn within the iteration anyway)
        single = timing(lambda model=model, one=one: model.actuator_forces(*one), calls, repeats)
        batch = timing(
            lambda model=model, phi=phi, phid=phid, phidd=phidd: model.actuator_forces(
                phi, phid, phidd
            ),
            1,
            repeats,
        )
        inv[f"{lm}/{pi}"] = _figures(single, batch, solve1, solve_n, "poses")
        threads, kernels.THREADS = kernels.THREADS, 1  # the same batch in the calling thread
        serial = timing(
            lambda model=model, phi=phi, phid=phid, phidd=phidd: model.actuator_forces(
                phi, phid, phidd
            ),
            1,
            repeats,
        )
        kernels.THREADS = threads
        inv[f"{lm}/{pi}"]["batch_poses_per_s_one_thread"] = N_BATCH / serial.median
        single = timing(
            lambda model=model, one=one: model.actuator_forces(*one, simplified=True),
            calls,
            repeats,
        )
        batch = timing(
            lambda model=model, phi=phi, phid=phid, phidd=phidd: model.actuator_forces(
                phi, phid, phidd, simplified=True
            ),
            1,
            repeats,
        )
        inv[f"{lm}/{pi} eq 57"] = _figures(single, batch, solve1, solve_n, "poses")
    results["inverse_dynamics"] = inv

    # forward dynamics
    model = CkcmModel(params)
    phi, phid, _ = valid_states(model, N_BATCH, rng)
    tau = rng.normal(size=(N_BATCH, 6)) * 100.0
    single = timing(lambda: model.forward_dynamics(phi[0], phid[0], tau[0]), calls, repeats)
    batch = timing(lambda: model.forward_dynamics(phi, phid, tau), 1, repeats)
    results["forward_dynamics"] = _figures(single, batch, solve1, solve_n, "poses")

    # forward kinematics from a neighbouring pose
    model = CkcmModel(params)
    phi, _, _ = valid_states(model, N_BATCH, rng)
    lengths = model.inverse_kinematics(phi)
    guess = phi + rng.uniform(-1, 1, phi.shape) * NEIGHBOUR
    res = model.forward_kinematics(lengths, guess=guess, full_output=True)
    true_err = np.max(np.abs(model.inverse_kinematics(res.pose) - lengths), axis=-1)
    single = timing(
        lambda: model.forward_kinematics(lengths[0], guess=guess[0]), max(1, calls // 3), repeats
    )
    batch = timing(lambda: model.forward_kinematics(lengths, guess=guess), 1, repeats)
    results["fk"] = {
        "neighbour_offset": NEIGHBOUR.tolist(),
        "converged_fraction": float(np.mean(res.converged)),
        "iterations_max": int(np.max(res.iterations)),
        "iterations_median": float(np.median(res.iterations)),
        "residual_max_m": float(np.max(true_err)),
        **_figures(single, batch, solve1, solve_n, "solves"),
    }
    # the measured state (inverse_dynamics_node's per actuator/state) and the workspace check
    rates = rng.normal(size=(N_BATCH, 6)) * 0.05
    single = timing(lambda: model.measured_state(lengths[0], rates[0], guess[0]), calls, repeats)
    batch = timing(lambda: model.measured_state(lengths, rates, guess), 1, repeats)
    results["measured_state"] = _figures(single, batch, solve1, solve_n, "poses")
    single = timing(lambda: model.check_workspace(phi[0]), calls, repeats)
    batch = timing(lambda: model.check_workspace(phi), 1, repeats)
    results["check_workspace"] = _figures(single, batch, solve1, solve_n, "poses")
    results["kernels"] = import_times()
    results["load_average_1min_after"] = os.getloadavg()[0]
    f, full = results["fk"], {k: v for k, v in inv.items() if not k.endswith("eq 57")}
    results["targets_met"] = {
        "inverse_dynamics_single<=3xsolve": all(
            v["single_ratio_to_solve6"] <= 3 for v in full.values()
        ),
        "inverse_dynamics_batch>=1M/s": all(
            v["batch_poses_per_s"] >= 1_000_000 for v in full.values()
        ),
        "fk_iterations<=5": f["iterations_max"] <= 5
        and f["residual_max_m"] <= 1e-12
        and f["converged_fraction"] == 1,
        "fk_single<=6xsolve": f["single_ratio_to_solve6"] <= 6,
        "fk_batch>=50k/s": f["batch_solves_per_s"] >= 50_000,
        "import_cold<=20s": results["kernels"]["import_cold_s"] <= 20,
        "import_warm<=2s": results["kernels"]["import_warm_s"] <= 2,
    }
    return results


def report(r: dict) -> str:
    """The figures of ``run`` as plain text for the terminal."""
    s = r["solve6"]
    lines = [
        f"load average {r['load_average_1min_before']:.1f} -> {r['load_average_1min_after']:.1f} "
        f"on {r['cores']} cores",
        f"numpy.linalg.solve 6x6: {s['single_us']:.2f} us/call (best {s['single_us_best']:.2f}), "
        f"{s['batch_solves_per_s']:,.0f} solves/s batched (N = {r['n_batch']:,})",
        "inverse dynamics (IK + J + D + h + G + tau), model.actuator_forces, median (best):",
    ]
    for name, v in r["inverse_dynamics"].items():
        lines.append(
            f"  {name:18s} single {v['single_us']:6.1f} us ({v['single_us_best']:6.1f}) = "
            f"{v['single_ratio_to_solve6']:5.1f} x solve;  batched "
            f"{v['batch_poses_per_s']:>9,.0f} poses/s ({v['batch_poses_per_s_best']:,.0f}) = "
            f"{v['batch_ratio_to_solve6']:.3f} x solve"
            + (
                f"; one thread {v['batch_poses_per_s_one_thread']:,.0f}"
                if "batch_poses_per_s_one_thread" in v
                else ""
            )
        )
    v = r["forward_dynamics"]
    lines.append(
        f"forward dynamics: single {v['single_us']:.1f} us ({v['single_us_best']:.1f}) = "
        f"{v['single_ratio_to_solve6']:.1f} x solve;  batched {v['batch_poses_per_s']:,.0f} "
        "poses/s"
    )
    for name in ("measured_state", "check_workspace"):
        v = r[name]
        lines.append(
            f"{name}: single {v['single_us']:.1f} us ({v['single_us_best']:.1f}) "
            f"= {v['single_ratio_to_solve6']:.1f} x solve;  batched "
            f"{v['batch_poses_per_s']:,.0f} poses/s ({v['batch_poses_per_s_best']:,.0f})"
        )
    f, k = r["fk"], r["kernels"]
    lines += [
        f"import of {NODE_MODULE}: cold {k['import_cold_s']:.1f} s "
        f"({k['import_cold_cpu_s']:.1f} s CPU), compiled in one process "
        f"{k['import_cold_alone_s']:.1f} s ({k['import_cold_alone_cpu_s']:.1f} s CPU), "
        f"warm cache {k['import_warm_s']:.2f} s",
        f"forward kinematics from a neighbouring pose (+-{f['neighbour_offset'][0]} m, "
        f"+-{f['neighbour_offset'][3]} rad):",
        f"  iterations max {f['iterations_max']}, median {f['iterations_median']:.0f}; residual "
        f"max {f['residual_max_m']:.1e} m; converged {100 * f['converged_fraction']:.1f} %",
        f"  single {f['single_us']:.1f} us ({f['single_us_best']:.1f}) = "
        f"{f['single_ratio_to_solve6']:.1f} x solve;  batched {f['batch_solves_per_s']:,.0f} "
        f"solves/s ({f['batch_solves_per_s_best']:,.0f}) = {f['batch_ratio_to_solve6']:.3f} x "
        "solve",
        "targets: "
        + ", ".join(f"{k} {'OK' if ok else 'MISSED'}" for k, ok in r["targets_met"].items()),
    ]
    return "\n".join(lines)


def _call_rows(name: str, v: dict, n: int) -> str:
    """The single-pose and batched rows of one model call in the markdown table."""
    return (
        f"| `{name}`, single pose | {v['single_us']:.1f} us ({v['single_us_best']:.1f}) | "
        f"{v['single_ratio_to_solve6']:.1f} x the solve time | - |\n"
        f"| `{name}`, batched N = {n:,} | {v['batch_poses_per_s']:,.0f} poses/s "
        f"({v['batch_poses_per_s_best']:,.0f}) | {v['batch_ratio_to_solve6']:.3f} x the solve "
        "rate | - |"
    )


def markdown(r: dict, command: str) -> str:
    """The figures as the markdown table of docs/model_bench.md."""
    mark = lambda met: "met" if met else "**missed**"  # noqa: E731
    ok = lambda key: mark(r["targets_met"][key])  # noqa: E731
    s, f = r["solve6"], r["fk"]
    rows = [
        "| figure | median (best) | ratio to 6x6 `numpy.linalg.solve` | target |",
        "|---|---|---|---|",
    ]
    for name, v in r["inverse_dynamics"].items():
        rows.append(
            f"| inverse dynamics, single pose, `{name}` | {v['single_us']:.1f} us "
            f"({v['single_us_best']:.1f}) | {v['single_ratio_to_solve6']:.1f} x the solve time | "
            + (
                "-"
                if name.endswith("eq 57")
                else f"<= 3 x: {mark(v['single_ratio_to_solve6'] <= 3)}"
            )
            + " |"
        )
    for name, v in r["inverse_dynamics"].items():
        rows.append(
            f"| inverse dynamics, batched N = {r['n_batch']:,}, `{name}` | "
            f"{v['batch_poses_per_s']:,.0f} poses/s ({v['batch_poses_per_s_best']:,.0f})"
            + (
                f"; one thread {v['batch_poses_per_s_one_thread']:,.0f}"
                if "batch_poses_per_s_one_thread" in v
                else ""
            )
            + f" | {v['batch_ratio_to_solve6']:.3f} x the solve rate | "
            + (
                "-"
                if name.endswith("eq 57")
                else f">= 1,000,000/s: {mark(v['batch_poses_per_s'] >= 1_000_000)}"
            )
            + " |"
        )
    v, k = r["forward_dynamics"], r["kernels"]
    rows += [
        f"| forward dynamics, single pose | {v['single_us']:.1f} us ({v['single_us_best']:.1f}) | "
        f"{v['single_ratio_to_solve6']:.1f} x the solve time | - |",
        f"| forward dynamics, batched N = {r['n_batch']:,} | {v['batch_poses_per_s']:,.0f} "
        f"poses/s ({v['batch_poses_per_s_best']:,.0f}) | {v['batch_ratio_to_solve6']:.3f} x the "
        "solve rate | - |",
        *(
            _call_rows(name, r[name], r["n_batch"])
            for name in ("measured_state", "check_workspace")
        ),
        f"| a node's imports (`{NODE_MODULE}`), cold cache | {k['import_cold_s']:.1f} s "
        f"({k['import_cold_cpu_s']:.1f} s CPU with the compile partner) | - | "
        f"<= 20 s: {ok('import_cold<=20s')} |",
        f"| the same, compiled in one process (`CKCM_COMPILE_JOBS=1`) | "
        f"{k['import_cold_alone_s']:.1f} s ({k['import_cold_alone_cpu_s']:.1f} s CPU) | - | - |",
        f"| a node's imports, warm cache | {k['import_warm_s']:.2f} s | - | "
        f"<= 2 s: {ok('import_warm<=2s')} |",
    ]
    rows += [
        f"| FK Newton iterations from a neighbouring pose (max / median) | {f['iterations_max']} "
        f"/ {f['iterations_median']:.0f}, max residual {f['residual_max_m']:.1e} m, "
        f"{100 * f['converged_fraction']:.0f} % converged | - | <= 5 to 1e-12 m: "
        f"{ok('fk_iterations<=5')} |",
        f"| FK, single solve | {f['single_us']:.1f} us ({f['single_us_best']:.1f}) | "
        f"{f['single_ratio_to_solve6']:.1f} x the solve time | <= 6 x: "
        f"{ok('fk_single<=6xsolve')} |",
        f"| FK, batched N = {r['n_batch']:,} | {f['batch_solves_per_s']:,.0f} solves/s "
        f"({f['batch_solves_per_s_best']:,.0f}) | {f['batch_ratio_to_solve6']:.3f} x the solve "
        f"rate | >= 50,000/s: {ok('fk_batch>=50k/s')} |",
        f"| yardstick: 6x6 `numpy.linalg.solve` | {s['single_us']:.2f} us "
        f"({s['single_us_best']:.2f}); {s['batch_solves_per_s']:,.0f} solves/s batched "
        f"({s['batch_solves_per_s_best']:,.0f}) | 1 | - |",
    ]
    return (
        f"Command: `{command}`\n\n"
        f"Machine: {r['machine']}, {r['cores']} cores, 1-minute load average "
        f"{r['load_average_1min_before']:.1f} before and "
        f"{r['load_average_1min_after']:.1f} after the run (other processes sharing the cores); "
        f"Python {r['python']}, numpy {r['numpy']}; {r['repeats']} repeats after a "
        f'warm-up; "neighbouring pose" = guess within +-{f["neighbour_offset"][0]} m and '
        f"+-{f['neighbour_offset'][3]} rad of the solution.\n\n" + "\n".join(rows) + "\n"
    )


def main(argv=None) -> int:
    """Run the benchmark, print the report, optionally write JSON and markdown."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats (a few seconds)")
    ap.add_argument("--json", metavar="OUT", help="also write the figures as JSON to OUT")
    ap.add_argument(
        "--markdown", metavar="OUT", help="also write the figures as a markdown table to OUT"
    )
    ap.add_argument(
        "--imports",
        type=int,
        metavar="N",
        help="only a node's start: N rounds of the cold, one-process cold, warm and "
        f"{TOGETHER}-at-once cold imports",
    )
    args = ap.parse_args(argv)
    if args.imports is not None:
        if args.imports < 1:
            ap.error("--imports needs at least 1 round")
        load = os.getloadavg()[0]
        k = import_times(args.imports, together=True)
        k["load_average_1min_before"], k["load_average_1min_after"] = load, os.getloadavg()[0]
        print(json.dumps(k, indent=2))
        if args.json:
            with open(args.json, "w", encoding="utf-8") as fh:
                json.dump(k, fh, indent=2)
        return 0
    r = run(args.quick)
    print(report(r))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(r, fh, indent=2)
    if args.markdown:
        command = " ".join(
            ["python bench/bench_model.py"] + (sys.argv[1:] if argv is None else list(argv))
        )
        with open(args.markdown, "w", encoding="utf-8") as fh:
            fh.write(markdown(r, command))
    return 0


if __name__ == "__main__":
    sys.exit(main())
