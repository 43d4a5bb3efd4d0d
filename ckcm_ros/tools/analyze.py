"""ckcm_analyze: offline report of a recorded run (markdown + PNG plots), one section per arm.

    ckcm_analyze BAG [--out DIR] [--params config/ckcm_params.yaml] [--no-plots] [--json]

The report covers the tracking error (setpoint vs measured pose), actuator lengths and speeds against
their limits, the force split per actuator (the paper's Tables 1-2 laid out for the recorded run),
mode changes and rejected inputs from the nodes' ``~/status`` events, and the loop timing. The demo
calls :func:`analyze_bag` directly.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from ckcm_ros.bag.metadata import BagError
from ckcm_ros.model import CkcmParams

from . import analysis_metrics as metrics
from .analysis_data import ArmData, load_bag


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
    logs = [s.log_time.min() for s in arm.series.values() if len(s)] + [e["log_time"] for e in arm.events[:1]]
    return (int(min(stamps)) if stamps else 0), (int(min(logs)) if logs else 0)


def analyze_arm(arm: ArmData, params: CkcmParams, out_dir: Path, plots: bool) -> tuple[dict, dict, list]:
    """Metrics (with arrays), the JSON-able summary and the plot files of one arm."""
    from . import analysis_plots as P

    t0, t0_log = _t0(arm)
    label = _arm_label(arm.namespace)
    res = {
        "topics": {k: len(s) for k, s in arm.series.items()},
        "tracking": metrics.tracking(arm, t0),
        "actuators": metrics.limits(arm, params),
        "forces": metrics.force_split(arm, t0, t0_log),
        "events": metrics.events(arm, t0, t0_log),
        "timing": metrics.timing(arm),
        "undecodable": {k: {"count": c, "first_reason": r} for k, (c, r) in arm.undecodable.items()},
    }
    files = []
    if plots:
        if res["tracking"] and res["tracking"].get("matched"):
            files.append(P.plot_tracking(res["tracking"], res["events"]["mode_changes"], arm.namespace,
                                         out_dir / f"{label}_tracking.png"))
        if arm.get("command") or arm.get("state"):
            files.append(P.plot_actuators(arm, params, t0, arm.namespace, out_dir / f"{label}_actuators.png"))
        if res["forces"]:
            files.append(P.plot_forces(res["forces"], params, arm.namespace, out_dir / f"{label}_forces.png"))
        if res["timing"]:
            files.append(P.plot_timing(res["timing"], arm.namespace, out_dir / f"{label}_timing.png"))
    return res, _plain(res), files


def _fmt(x, scale: float = 1.0, digits: int = 4) -> str:
    try:
        return f"{float(x) * scale:.{digits}g}"
    except (TypeError, ValueError):
        return "-"


def _markdown(info: dict, params_src: str, arms: dict, files: dict) -> str:
    lines = [f"# Run analysis: `{info['bag']}`", "",
             f"{info['messages']} messages on {info['topics']} topics over {info['duration_s']:.2f} s; "
             f"{info['analysed_messages']} CKCM messages analysed. Limits from {params_src}.", ""]
    if not arms:
        lines += ["No CKCM topics (setpoint, platform/pose, actuator/*, */status) found in this bag.", ""]
    for ns, s in arms.items():
        lines += [f"## Arm `{ns}`", ""]
        lines += ["Samples: " + ", ".join(f"{k} {v}" for k, v in sorted(s["topics"].items())), ""]
        tr = s["tracking"]
        lines += ["### Tracking error (setpoint vs platform/pose)", ""]
        if tr and tr.get("matched"):
            lines += [f"{tr['matched']} pairs matched by {tr['method']}.", "",
                      "| | RMS | peak | peak at [s] |", "|---|---|---|---|",
                      f"| position [mm] | {_fmt(tr['position_m']['rms'], 1e3)} | {_fmt(tr['position_m']['peak'], 1e3)} "
                      f"| {tr['position_peak_time_s']:.3f} |",
                      f"| orientation [mrad] | {_fmt(tr['orientation_rad']['rms'], 1e3)} | "
                      f"{_fmt(tr['orientation_rad']['peak'], 1e3)} | {tr['orientation_peak_time_s']:.3f} |", ""]
        else:
            lines += ["Not available (needs both setpoint and platform/pose with matching stamps).", ""]
        act = s["actuators"]
        lim = act["limits"]
        lines += ["### Actuators against their limits", "",
                  f"Stroke [{lim['l_min_m']}, {lim['l_max_m']}] m, speed limit {lim['v_max_mps']} m/s, "
                  f"force limit {lim['f_max_N']} N.", ""]
        rows = [k for k in ("command", "state") if k in act]
        if rows:
            lines += ["| topic | length min..max [m] | stroke margin [mm] | peak speed [m/s] (of limit) | "
                      "peak force [N] | violations stroke/speed/force |", "|---|---|---|---|---|---|"]
            for k in rows:
                a = act[k]
                lines.append(f"| actuator/{k} | {a['length_min_m']:.4f}..{a['length_max_m']:.4f} | "
                             f"{a['stroke_margin_m'] * 1e3:.1f} | {a['speed_peak_mps']:.4f} ({a['speed_ratio']:.0%}) | "
                             f"{a['force_peak_N']:.1f} | {a['stroke_violations']}/{a['speed_violations']}/"
                             f"{a['force_violations']} |")
            lines.append("")
        else:
            lines += ["No actuator/command or actuator/state recorded.", ""]
        fs = s["forces"]
        lines += ["### Force split per actuator [N] (feedforward, actuator/force_terms)", ""]
        if fs:
            lines += [f"Share of the gravity term in the summed |inertial| + |velocity| + |gravity| "
                      f"force: {fs['gravity_share']:.0%}. Time t: {fs['time_base']}.", ""]
            for row in fs["table"]:
                lines += [f"t = {row['t_s']:.3f} s", "",
                          "| term | " + " | ".join(f"act{i}" for i in range(1, 7)) + " |",
                          "|---|" + "---|" * 6]
                for term in metrics.FORCE_TERMS:
                    lines.append(f"| {term} | " + " | ".join(f"{v:.1f}" for v in row[term]) + " |")
                lines.append("")
        else:
            lines += ["No actuator/force_terms recorded.", ""]
        ev = s["events"]
        lines += ["### Mode changes and rejected inputs", ""]
        if ev["counts"]:
            lines += ["Events: " + ", ".join(f"{k or '?'} {v}" for k, v in sorted(ev["counts"].items())) +
                      f" (times: {ev['time_base']})", ""]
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
            lines += ["No status events recorded.", ""]
        tim = s["timing"]
        lines += ["", "### Loop timing", ""]
        if tim.get("command_period"):
            c = tim["command_period"]
            lines += [f"actuator/command: nominal step {c['nominal_s'] * 1e3:.3f} ms (stamps), received every "
                      f"{c['receive_mean_s'] * 1e3:.3f} ms on average, jitter std {c['receive_jitter_std_ms']:.3f} ms, "
                      f"p99 |deviation| {c['receive_jitter_p99_ms']:.3f} ms, {c['stamp_gaps']} stamp gaps.", ""]
        for key, name in (("setpoint_to_command", "setpoint -> actuator/command (same stamp)"),
                          ("master_to_command", "master/pose -> actuator/command (newest pose before)")):
            if tim.get(key):
                t = tim[key]
                lines.append(f"- {name}: median {t['p50_ms']:.3f} ms, p99 {t['p99_ms']:.3f} ms, "
                             f"max {t['max_ms']:.3f} ms ({t['matched']} pairs)")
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


def _load_params(path: Path | None) -> tuple[CkcmParams, str]:
    if path is None:
        return CkcmParams.paper(), "the CkcmParams defaults"
    try:
        return CkcmParams.from_yaml(path), str(path)
    except (OSError, ValueError) as exc:
        raise BagError(f"{path}: cannot load machine parameters ({exc})") from None


def analyze_bag(bag_dir: Path, out_dir: Path, plots: bool = True, params: Path | None = None,
                progress: bool = True) -> dict:
    """Analyse a bag; write ``out_dir/report.md`` (+ PNG plots) and return the summary
    ``{"bag": {...}, "arms": {namespace: {...}}, "report": path}``. Raises
    :class:`~ckcm_ros.bag.metadata.BagError` for an unreadable bag (nothing is written then)."""
    bag_dir, out_dir = Path(bag_dir), Path(out_dir)
    p, src = _load_params(params)
    arms, info = load_bag(bag_dir, progress=progress)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary, files = {}, {}
    for ns in sorted(arms):
        _, summary[ns], files[ns] = analyze_arm(arms[ns], p, out_dir, plots)
    report = out_dir / "report.md"
    report.write_text(_markdown(info, src, summary, files))
    return {"bag": info, "arms": summary, "report": str(report),
            "plots": [str(f) for fs in files.values() for f in fs]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ckcm_analyze", description=__doc__.split("\n\n")[0])
    ap.add_argument("bag", type=Path, help="bag directory (metadata.yaml + .mcap) or one .mcap file")
    ap.add_argument("--out", type=Path, default=None, help="output directory (default: BAG_analysis)")
    ap.add_argument("--params", type=Path, default=None, help="machine parameters (config/ckcm_params.yaml)")
    ap.add_argument("--no-plots", action="store_true", help="write the markdown report only")
    ap.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    args = ap.parse_args(argv)
    bag = args.bag.resolve()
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
        print(f"report: {summary['report']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
