"""ckcm_analyze: offline report of a recorded run (markdown + PNG plots), one section per arm.

    ckcm_analyze BAG [BAG ...] [--out DIR] [--params config/ckcm_params.yaml] [--no-plots] [--json]
    python -m ckcm_ros.tools.analysis BAG ...

Several bags are read together as one run: the bags of composed arms that recorded themselves
(``ckcm_arm -o``) beside the recorder's bag of the rest of the graph.

The report covers the tracking error (setpoint vs measured pose), actuator lengths and speeds
against their limits, the force split per actuator (the paper's Tables 1-2 laid out for the
recorded run), mode changes and rejected inputs from the nodes' ``~/status`` events, and the loop
timing. The demo calls :func:`analyze_bag` directly.
"""

from __future__ import annotations

import argparse
import functools
import json
import multiprocessing
import os
import shutil
import signal
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ckcm_ros.bag.metadata import BagError
from ckcm_ros.model import CkcmParams
from ckcm_ros.model.names import FORCE_TERMS

from . import metrics
from .data import ArmData, arm_namespaces, load_bag, open_bags


def _plain(value):
    """Summary without the raw arrays (those are for plots only)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items() if not isinstance(v, np.ndarray)}
    if isinstance(value, list):
        return [_plain(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value


def _arm_label(ns: str) -> str:
    return ns.strip("/").replace("/", "_") or "arm"


def _t0(arm: ArmData) -> tuple[int, int]:
    """Time origins of an arm: first header stamp and first receive time of its series."""
    stamps = [s.stamp.min() for k, s in arm.series.items() if len(s) and k != "force_terms"]
    logs = [s.log_time.min() for s in arm.series.values() if len(s)] + [
        e["log_time"] for e in arm.events[:1]
    ]
    return (int(min(stamps)) if stamps else 0), (int(min(logs)) if logs else 0)


def analyze_arm(
    arm: ArmData, params: CkcmParams, out_dir: Path, plots: bool, recording_start: int = 0
) -> tuple[dict, dict, list]:
    """Metrics (with arrays), the JSON-able summary and the plot files of one arm.

    ``recording_start`` [ns]: the bag's first receive time (status events published before it are
    history).
    """
    from . import plots as figures

    t0, t0_log = _t0(arm)
    label = _arm_label(arm.namespace)
    res = {
        "topics": {k: len(s) for k, s in arm.series.items()},
        "tracking": metrics.tracking(arm, t0),
        "actuators": metrics.limits(arm, params),
        "forces": metrics.force_split(arm, t0, t0_log),
        "events": metrics.events(arm, t0, t0_log, recording_start),
        "timing": metrics.timing(arm),
        "undecodable": {
            k: {"count": c, "first_reason": r} for k, (c, r) in arm.undecodable.items()
        },
    }
    res["tracking_by_mode"] = metrics.tracking_by_mode(
        res["tracking"], res["events"]["mode_changes"], res["events"]["history"]["last_mode"]
    )
    files = []
    if plots:
        if res["tracking"] and res["tracking"].get("matched"):
            files.append(
                figures.plot_tracking(
                    res["tracking"],
                    res["events"]["mode_changes"],
                    arm.namespace,
                    out_dir / f"{label}_tracking.png",
                )
            )
        if arm.get("command") or arm.get("state"):
            files.append(
                figures.plot_actuators(
                    arm, params, t0, arm.namespace, out_dir / f"{label}_actuators.png"
                )
            )
        if res["forces"]:
            files.append(
                figures.plot_forces(
                    res["forces"], params, arm.namespace, out_dir / f"{label}_forces.png"
                )
            )
        if res["timing"]:
            files.append(
                figures.plot_timing(res["timing"], arm.namespace, out_dir / f"{label}_timing.png")
            )
    return res, _plain(res), files


def _fmt(x, scale: float = 1.0, digits: int = 4) -> str:
    try:
        return f"{float(x) * scale:.{digits}g}"
    except (TypeError, ValueError):
        return "-"


def _markdown(
    info: dict, params_src: str, arms: dict, files: dict, preamble: list[str] | None = None
) -> str:
    lines = [
        f"# Run analysis: `{info['bag']}`",
        "",
        f"{info['messages']} messages on {info['topics']} topics over {info['duration_s']:.2f} s; "
        f"{info['analysed_messages']} CKCM messages analysed. Limits from {params_src}.",
        "",
    ]
    lines += list(preamble or [])
    if not arms:
        lines += [
            "No CKCM topics (setpoint, platform/pose, actuator/*, */status) found in this bag.",
            "",
        ]
    for ns, s in arms.items():
        lines += [f"## Arm `{ns}`", ""]
        lines += ["Samples: " + ", ".join(f"{k} {v}" for k, v in sorted(s["topics"].items())), ""]
        tr = s["tracking"]
        lines += ["### Tracking error (setpoint vs platform/pose)", ""]
        pu, ps = metrics.UNITS["position"]
        ou, os_ = metrics.UNITS["orientation"]
        if tr and tr.get("matched"):
            lines += [
                f"{tr['matched']} pairs matched by {tr['method']}. Position error = distance "
                "between the setpoint and the measured payload position; orientation error = "
                "angle of the rotation between the two orientations.",
                "",
                "| segment | samples | position RMS [" + pu + "] | position peak [" + pu + "] | "
                "orientation RMS [" + ou + "] | orientation peak [" + ou + "] |",
                "|---|---|---|---|---|---|",
                f"| whole run (peak at {tr['position_peak_time_s']:.3f} s) | {tr['matched']} | "
                f"{_fmt(tr['position_m']['rms'], ps)} | {_fmt(tr['position_m']['peak'], ps)} | "
                f"{_fmt(tr['orientation_rad']['rms'], os_)} | "
                f"{_fmt(tr['orientation_rad']['peak'], os_)} |",
            ]
            for seg in s.get("tracking_by_mode", []):
                lines.append(
                    f"| mode {seg['mode']}, {seg['t_start_s']:.3f} .. {seg['t_end_s']:.3f} s | "
                    f"{seg['samples']} | {_fmt(seg['position_m']['rms'], ps)} | "
                    f"{_fmt(seg['position_m']['peak'], ps)} | "
                    f"{_fmt(seg['orientation_rad']['rms'], os_)} | "
                    f"{_fmt(seg['orientation_rad']['peak'], os_)} |"
                )
            lines.append("")
        else:
            lines += [
                "Not available (needs both setpoint and platform/pose with matching stamps).",
                "",
            ]
        act = s["actuators"]
        lim = act["limits"]
        lines += [
            "### Actuators against their limits",
            "",
            f"Stroke [{lim['l_min_m']}, {lim['l_max_m']}] m, speed limit {lim['v_max_mps']} m/s, "
            f"force limit {lim['f_max_N']} N.",
            "",
        ]
        rows = [k for k in ("command", "state") if k in act]
        if rows:
            lines += [
                "| topic | length min..max [m] | stroke margin [mm] | peak speed [m/s] (of limit) "
                "| peak length step (of v_max x interval) | peak force [N] "
                "| violations stroke/speed/force/jump |",
                "|---|---|---|---|---|---|---|",
            ]
            for k in rows:
                a = act[k]
                lines.append(
                    f"| actuator/{k} | {a['length_min_m']:.4f}..{a['length_max_m']:.4f} | "
                    f"{a['stroke_margin_m'] * 1e3:.1f} | {a['speed_peak_mps']:.4f} "
                    f"({a['speed_ratio']:.0%}) | {a['length_step_ratio']:.0%} | "
                    f"{a['force_peak_N']:.1f} | {a['stroke_violations']}/{a['speed_violations']}/"
                    f"{a['force_violations']}/{a['length_jumps']} |"
                )
            lines.append("")
        else:
            lines += ["No actuator/command or actuator/state recorded.", ""]
        fs = s["forces"]
        lines += ["### Force split per actuator [N] (feedforward, actuator/force_terms)", ""]
        if fs:
            lines += [
                f"Share of the gravity term in the summed |inertial| + |velocity| + |gravity| "
                f"force: {fs['gravity_share']:.0%}. Time t: {fs['time_base']}.",
                "",
            ]
            for row in fs["table"]:
                lines += [
                    f"t = {row['t_s']:.3f} s",
                    "",
                    "| term | " + " | ".join(f"act{i}" for i in range(1, 7)) + " |",
                    "|---|" + "---|" * 6,
                ]
                for term in FORCE_TERMS:
                    lines.append(f"| {term} | " + " | ".join(f"{v:.1f}" for v in row[term]) + " |")
                lines.append("")
        else:
            lines += ["No actuator/force_terms recorded.", ""]
        ev = s["events"]
        lines += ["### Mode changes and faults during the run", ""]
        hist = ev["history"]
        if hist["count"]:
            lines += [
                f"**Status history** (not events of this run): {hist['count']} events published "
                "before the recording began, handed to the recorder by the transient-local "
                "`~/status` history: "
                + ", ".join(f"{k or '?'} {v}" for k, v in sorted(hist["counts"].items()))
                + f". Last mode then: {hist['last_mode'] or 'not told'}; last fault then: "
                f"{hist['last_fault'] or 'none'}. They are not counted below.",
                "",
            ]
        if ev["counts"]:
            lines += [
                f"Events of the run: {sum(ev['counts'].values())} ("
                + ", ".join(f"{k or '?'} {v}" for k, v in sorted(ev["counts"].items()))
                + f"), of which {ev['faults']} faults (WARN/ERROR); times: {ev['time_base']}.",
                "",
            ]
        for m in ev["mode_changes"]:
            lines.append(f"- {m['t_s']:.3f} s `{m['node']}` -> **{m['mode']}**: {m['message']}")
        if ev["mode_changes"]:
            lines.append("")
        if ev["rejected"]:
            lines += ["| input | rejected | reasons |", "|---|---|---|"]
            for k, r in sorted(ev["rejected"].items()):
                lines.append(f"| {k} | {r['count']} | {'; '.join(r['reasons'])} |")
            lines.append("")
        for w in ev["warnings"][:20]:
            lines.append(f"- {w['t_s']:.3f} s `{w['node']}` {w['event']}: {w['message']}")
        if not ev["counts"]:
            lines += ["No status events during the run.", ""]
        tim = s["timing"]
        lines += ["", "### Loop timing", ""]
        if tim:
            lines += [
                f"Every figure below is on the {tim['time_base']}s of the messages (wall clock), "
                "not on the recorder's receive times, which a recorder working off a backlog "
                "delays by different amounts per topic.",
                "",
            ]
        if tim.get("command_period"):
            c = tim["command_period"]
            lines += [
                "- command period: time between consecutive actuator/command publications: mean "
                f"{c['receive_mean_s'] * 1e3:.3f} ms, jitter std {c['receive_jitter_std_ms']:.3f} "
                f"ms, p99 |deviation| {c['receive_jitter_p99_ms']:.3f} ms; the stamps step by "
                f"{c['nominal_s'] * 1e3:.3f} ms (the control period), {c['stamp_gaps']} stamp "
                "gaps. A lockstep simulation runs as fast as the loop allows, so the wall-clock "
                "period is a speed, not a deadline."
            ]
        for key, name in (
            (
                "setpoint_to_command",
                "setpoint -> command: publish time of the actuator/command "
                "stamped t minus that of the setpoint stamped t (the controller's compute and "
                "hand-over time)",
            ),
            (
                "master_to_command",
                "master/pose -> command: publish time of each actuator/command "
                "minus that of the newest master/pose published before it (the age of the "
                "operator's input when it acts)",
            ),
        ):
            if tim.get(key):
                t = tim[key]
                extra = (
                    f"; {t['before_setpoint']} commands were published before the setpoint of "
                    "their stamp (computed from an earlier setpoint, extrapolated or held)"
                    if t.get("before_setpoint")
                    else ""
                )
                lines.append(
                    f"- {name}: min {t['min_ms']:.3f} ms, median {t['p50_ms']:.3f} ms, p99 "
                    f"{t['p99_ms']:.3f} ms, max {t['max_ms']:.3f} ms ({t['matched']} pairs){extra}"
                )
        if not tim:
            lines.append("No actuator/command recorded.")
        if s["undecodable"]:
            lines += ["", "### Skipped messages", ""]
            for k, u in s["undecodable"].items():
                lines.append(f"- {k}: {u['count']} ({u['first_reason']})")
        if files.get(ns):
            lines += ["", "### Plots", ""] + [f"![{p.stem}]({p.name})" for p in files[ns]]
        lines.append("")
    return "\n".join(lines) + "\n"


def summary_lines(result: dict) -> list[str]:
    """A short console summary of :func:`analyze_bag`'s result, per arm, in report units."""
    pu, ps = metrics.UNITS["position"]
    ou, os_ = metrics.UNITS["orientation"]
    lines = []
    for ns, s in result.get("arms", {}).items():
        lines.append(f"{ns}:")
        tr = s.get("tracking") or {}
        if tr.get("matched"):
            lines.append(
                f"  tracking  position RMS {_fmt(tr['position_m']['rms'], ps)} {pu}, peak "
                f"{_fmt(tr['position_m']['peak'], ps)} {pu}; orientation RMS "
                f"{_fmt(tr['orientation_rad']['rms'], os_)} {ou}, peak "
                f"{_fmt(tr['orientation_rad']['peak'], os_)} {ou} ({tr['matched']} samples)"
            )
        forces = (s.get("forces") or {}).get("peak_N") or {}
        if forces:
            lines.append(
                "  peak |force| per term [N]: "
                + ", ".join(
                    f"{term} {max(abs(v) for v in vals):.1f}" for term, vals in forces.items()
                )
            )
        ev = s.get("events") or {}
        if ev:
            hist = ev.get("history", {}).get("count", 0)
            lines.append(
                f"  events    {sum(ev.get('counts', {}).values())} in the run, "
                f"{ev.get('faults', 0)} faults, {len(ev.get('mode_changes', []))} mode changes"
                + (
                    f" ({hist} history events from before the recording, not counted)"
                    if hist
                    else ""
                )
            )
        tim = s.get("timing") or {}
        c = tim.get("command_period")
        if c:
            lines.append(
                f"  loop      command every {_fmt(c['receive_mean_s'], 1e3)} ms (wall) for a "
                f"{_fmt(c['nominal_s'], 1e3)} ms step, {c['stamp_gaps']} stamp gaps"
            )
        for key in ("setpoint_to_command", "master_to_command"):
            t = tim.get(key)
            if t:
                lines.append(
                    f"  latency   {key.replace('_to_', ' -> ').replace('_', ' ')}: p50 "
                    f"{_fmt(t['p50_ms'])} ms, p99 {_fmt(t['p99_ms'])} ms"
                )
    return lines


def _load_params(path: Path | None) -> tuple[CkcmParams, str]:
    if path is None:
        return CkcmParams.paper(), "the CkcmParams defaults"
    try:
        return CkcmParams.from_yaml(path), str(path)
    except (OSError, ValueError) as exc:
        raise BagError(f"{path}: cannot load machine parameters ({exc})") from None


def analyze_bag(
    bags: Path | Sequence[Path],
    out_dir: Path,
    plots: bool = True,
    params: Path | None = None,
    progress: bool = True,
    preamble: list[str] | None = None,
    workers: int | None = None,
) -> dict:
    """Analyse a bag (or several of one run); write ``out_dir/report.md`` (+ PNG plots).

    Returns the summary: ``{"bag": {...}, "arms": {namespace: {...}}, "report": path}``.
    ``preamble``: markdown lines put after the report's first paragraph (the demo's description
    of the plant). ``workers``: processes that analyse the arms side by side (default: one per
    arm, at most two per core; 1: all in this process); the plots go to ``out_dir`` once every
    arm is done. Raises :class:`~ckcm_ros.bag.metadata.BagError` for an unreadable bag (nothing is
    written then).
    """
    out_dir = Path(out_dir)
    p, src = _load_params(params)
    readers = open_bags(bags)
    namespaces = sorted(arm_namespaces(readers))
    if workers is None:
        workers = min(len(namespaces), 2 * (os.cpu_count() or 1))
    stage = Path(tempfile.mkdtemp(prefix="ckcm_analyze_"))  # the plots, until every arm is done
    try:
        job = functools.partial(_analyze_arms, bags, p, stage, plots)
        if workers <= 1:
            done = [job(None, progress)]
        else:  # forked: the children have every module already and send back the summaries only
            if plots:  # matplotlib too: imported once here, not once per worker (0.5 s of CPU)
                from . import plots as _  # noqa: F401
            pool = multiprocessing.get_context("fork").Pool(workers, _worker_signals)
            try:
                done = pool.starmap(job, [([ns], False) for ns in namespaces], chunksize=1)
                pool.close()  # the workers end on their own once the tasks are done
            except BaseException:
                pool.terminate()
                raise
            finally:
                pool.join()
        out_dir.mkdir(parents=True, exist_ok=True)
        files = {
            ns: [Path(shutil.move(f, out_dir / f.name)) for f in fs]
            for d in done
            for ns, fs in d[2].items()
        }
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    info = dict(done[0][0], analysed_messages=sum(d[0]["analysed_messages"] for d in done))
    info["first_log_ns"] = min(d[0]["first_log_ns"] for d in done)
    summary = {ns: s for d in done for ns, s in d[1].items()}
    report = out_dir / "report.md"
    report.write_text(_markdown(info, src, summary, files, preamble))
    return {
        "bag": info,
        "arms": summary,
        "report": str(report),
        "plots": [str(f) for ns in sorted(files) for f in files[ns]],
    }


def _worker_signals() -> None:
    """A worker's signals: SIGTERM ends it (the pool's terminate), Ctrl-C is the parent's.

    A fork inherits the parent's handlers: a node's SIGTERM handler (`ckcm_ros.ros.signals`) only
    asks its spin loop to stop, and a pool waiting for its workers to end would wait for ever.
    """
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _analyze_arms(
    bags, params: CkcmParams, out_dir: Path, plots: bool, namespaces, progress: bool
) -> tuple[dict, dict, dict]:
    """Load and analyse the arms ``namespaces`` (None: all); ``(bag info, summaries, plots)``."""
    arms, info = load_bag(bags, progress=progress, namespaces=namespaces)
    summary, files = {}, {}
    for ns in sorted(arms):
        _, summary[ns], files[ns] = analyze_arm(arms[ns], params, out_dir, plots, info["start_ns"])
    return info, summary, files


def main(argv: list[str] | None = None) -> int:
    """The ``ckcm_analyze`` command: analyse a bag, write its report; returns the exit code."""
    ap = argparse.ArgumentParser(prog="ckcm_analyze", description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "bag",
        type=Path,
        nargs="+",
        help="bag directory (metadata.yaml + .mcap) or one .mcap file; several: read together",
    )
    ap.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output directory (default: BAG_analysis, of the first BAG)",
    )
    ap.add_argument(
        "--params", type=Path, default=None, help="machine parameters (config/ckcm_params.yaml)"
    )
    ap.add_argument("--no-plots", action="store_true", help="write the markdown report only")
    ap.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    args = ap.parse_args(argv)
    bag = args.bag[0].resolve()
    out = args.out or bag.with_name(bag.name + "_analysis")
    try:
        summary = analyze_bag(args.bag, out, plots=not args.no_plots, params=args.params)
    except BagError as exc:
        print(f"ckcm_analyze: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    else:
        print("\n".join(summary_lines(summary)))
        print(f"report: {summary['report']}")
    return 0
