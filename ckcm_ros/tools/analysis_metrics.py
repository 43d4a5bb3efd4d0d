"""Figures of merit of one recorded arm: tracking error, actuator limits, force split, events, timing.

All inputs come from :mod:`ckcm_ros.tools.analysis_data`; every function returns plain dicts of
floats (SI units; times in s, latencies in ms) so the summary can be compared, printed or dumped to JSON.
"""
from __future__ import annotations

import numpy as np

from ckcm_ros.model import CkcmParams
from ckcm_ros.model.geometry import rotation_zyx

from .analysis_data import ArmData, Series

FORCE_TERMS = ("inertial", "velocity", "gravity", "total")


def rotation_angle(eta_a: np.ndarray, eta_b: np.ndarray) -> np.ndarray:
    """Angle [rad] of the rotation between two Z-Y-X Euler orientations (eq 19): the geodesic
    distance arccos((tr(Ra^T Rb) - 1) / 2), batched over the leading axis."""
    ra, rb = rotation_zyx(eta_a), rotation_zyx(eta_b)
    tr = np.einsum("...ji,...ji->...", ra, rb)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def match_stamps(a: Series, b: Series) -> tuple[np.ndarray, np.ndarray, str]:
    """Index pairs of samples of ``a`` and ``b`` for the same instant: equal header stamps, or (when
    fewer than half match, e.g. the sim stamps poses differently) the nearest stamp within half a period."""
    common, ia, ib = np.intersect1d(a.stamp, b.stamp, return_indices=True)
    if len(common) >= 0.5 * min(len(a), len(b)):
        return ia, ib, "equal stamps"
    order = np.argsort(b.stamp)
    bs = b.stamp[order]
    period = float(np.median(np.diff(bs))) if len(bs) > 1 else 0.0
    j = np.clip(np.searchsorted(bs, a.stamp), 1, max(len(bs) - 1, 1))
    left = np.abs(a.stamp - bs[j - 1]) <= np.abs(a.stamp - bs[np.minimum(j, len(bs) - 1)])
    j = np.where(left, j - 1, j)
    j = np.minimum(j, len(bs) - 1)
    ok = np.abs(a.stamp - bs[j]) <= 0.5 * period if period > 0 else np.zeros(len(a), bool)
    return np.nonzero(ok)[0], order[j[ok]], "nearest stamp"


def _stats(x: np.ndarray) -> dict:
    if x.size == 0:
        return {"rms": float("nan"), "peak": float("nan")}
    return {"rms": float(np.sqrt(np.mean(x**2))), "peak": float(np.max(np.abs(x)))}


def tracking(arm: ArmData, t0: int) -> dict | None:
    """Setpoint vs measured platform pose at the same stamp: position error |p_sp - p| [m] and
    orientation error (rotation angle between the two orientations) [rad]."""
    sp, pose = arm.get("setpoint"), arm.get("pose")
    if sp is None or pose is None:
        return None
    ia, ib, how = match_stamps(sp, pose)
    if len(ia) == 0:
        return {"matched": 0, "method": how}
    a, b = sp.values["phi"][ia], pose.values["phi"][ib]
    pos = np.linalg.norm(a[:, :3] - b[:, :3], axis=1)
    ang = rotation_angle(a[:, 3:], b[:, 3:])
    t = (sp.stamp[ia] - t0) / 1e9
    return {"matched": int(len(ia)), "method": how, "t": t, "position_error": pos, "orientation_error": ang,
            "position_m": _stats(pos), "orientation_rad": _stats(ang),
            "position_peak_time_s": float(t[np.argmax(pos)]), "orientation_peak_time_s": float(t[np.argmax(ang)])}


def limits(arm: ArmData, params: CkcmParams) -> dict:
    """Actuator lengths, speeds and forces of ``actuator/command`` and ``actuator/state`` against
    the stroke [l_min, l_max], the speed limit v_max and the force limit f_max."""
    out = {}
    for key in ("command", "state"):
        s = arm.get(key)
        if s is None:
            continue
        pos, vel, eff = s.values["position"], s.values["velocity"], s.values["effort"]
        out[key] = {
            "samples": len(s),
            "length_min_m": float(pos.min()), "length_max_m": float(pos.max()),
            "stroke_margin_m": float(min(pos.min() - params.l_min, params.l_max - pos.max())),
            "stroke_violations": int(np.count_nonzero(((pos < params.l_min) | (pos > params.l_max)).any(axis=1))),
            "speed_peak_mps": float(np.abs(vel).max()),
            "speed_ratio": float(np.abs(vel).max() / params.v_max),
            "speed_violations": int(np.count_nonzero((np.abs(vel) > params.v_max * (1 + 1e-9)).any(axis=1))),
            "force_peak_N": float(np.abs(eff).max()),
            "force_violations": int(np.count_nonzero((np.abs(eff) > params.f_max * (1 + 1e-9)).any(axis=1))),
            "peak_speed_per_actuator_mps": [float(v) for v in np.abs(vel).max(axis=0)],
        }
    out["limits"] = {"l_min_m": params.l_min, "l_max_m": params.l_max, "v_max_mps": params.v_max,
                     "f_max_N": params.f_max}
    return out


def force_split(arm: ArmData, t0_log: int, points: int = 5) -> dict | None:
    """The force split per actuator (rows inertial, velocity, gravity, total) at ``points`` instants
    evenly spread over the run, like the paper's Tables 1-2, plus per-actuator peaks."""
    ft = arm.get("force_terms")
    if ft is None:
        return None
    terms = ft.values["terms"]                      # (N, 4, 6)
    idx = np.unique(np.linspace(0, len(ft) - 1, points).round().astype(int))
    t = (ft.log_time - t0_log) / 1e9
    table = [{"t_s": float(t[i]), **{name: [float(v) for v in terms[i, k]] for k, name in enumerate(FORCE_TERMS)}}
             for i in idx]
    peak = np.abs(terms).max(axis=0)
    return {"samples": len(ft), "t": t, "terms": terms, "table": table,
            "peak_N": {name: [float(v) for v in peak[k]] for k, name in enumerate(FORCE_TERMS)},
            "gravity_share": float(np.abs(terms[:, 2]).sum() / max(np.abs(terms[:, :3]).sum(), 1e-12))}


def events(arm: ArmData, t0_log: int) -> dict:
    """Mode changes, rejected inputs (per input topic) and counts per event kind from ``*/status``."""
    modes, rejected, counts, warnings = [], {}, {}, []
    for e in arm.events:
        kind = e["values"].get("event", "")
        counts[kind] = counts.get(kind, 0) + 1
        t = (e["log_time"] - t0_log) / 1e9
        if kind == "mode":
            modes.append({"t_s": t, "node": e["node"], "mode": e["values"].get("mode", ""), "message": e["message"]})
        elif kind == "rejected":
            key = e["values"].get("input", "?")
            r = rejected.setdefault(key, {"count": 0, "reasons": []})
            r["count"] += 1
            reason = e["values"].get("reason", e["message"])
            if reason not in r["reasons"] and len(r["reasons"]) < 5:
                r["reasons"].append(reason)
        elif e["level"] >= 1:
            warnings.append({"t_s": t, "node": e["node"], "event": kind, "message": e["message"]})
    return {"counts": counts, "mode_changes": modes, "rejected": rejected, "warnings": warnings}


def _ms(x: np.ndarray) -> dict:
    if x.size == 0:
        return {}
    return {"mean_ms": float(x.mean() * 1e3), "p50_ms": float(np.percentile(x, 50) * 1e3),
            "p99_ms": float(np.percentile(x, 99) * 1e3), "max_ms": float(x.max() * 1e3)}


def timing(arm: ArmData) -> dict:
    """Loop timing: ``actuator/command`` period (stamps and receive times) and its jitter; latency
    setpoint -> command (same stamp) and master/pose -> command (newest pose received before each command)."""
    out: dict = {}
    cmd = arm.get("command")
    if cmd is None:
        return out
    if len(cmd) > 2:
        rx = np.diff(np.sort(cmd.log_time)) / 1e9
        st = np.diff(np.sort(cmd.stamp)) / 1e9
        nominal = float(np.median(st))
        out["command_period"] = {"nominal_s": nominal, "receive_mean_s": float(rx.mean()),
                                 "receive_jitter_std_ms": float(rx.std() * 1e3),
                                 "receive_jitter_p99_ms": float(np.percentile(np.abs(rx - rx.mean()), 99) * 1e3),
                                 "stamp_gaps": int(np.count_nonzero(st > 1.5 * nominal)) if nominal > 0 else 0,
                                 "periods": rx}
    sp = arm.get("setpoint")
    if sp is not None:
        common, ia, ib = np.intersect1d(sp.stamp, cmd.stamp, return_indices=True)
        lat = (cmd.log_time[ib] - sp.log_time[ia]) / 1e9
        if lat.size:
            out["setpoint_to_command"] = {"matched": int(lat.size), **_ms(lat), "samples": lat}
    master = arm.get("master")
    if master is not None:
        ml = np.sort(master.log_time)
        j = np.searchsorted(ml, cmd.log_time, side="right") - 1
        ok = j >= 0
        lat = (cmd.log_time[ok] - ml[j[ok]]) / 1e9
        if lat.size:
            out["master_to_command"] = {"matched": int(lat.size), **_ms(lat), "samples": lat}
    return out
