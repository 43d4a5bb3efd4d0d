"""Figures of merit of one recorded arm.

Tracking error, actuator limits, force split, events and timing.

All inputs come from :mod:`ckcm_ros.tools.analysis.data`; every function returns plain dicts of
floats (SI units; times in s, latencies in ms) so the summary can be compared, printed or dumped to
JSON.
"""

from __future__ import annotations

import numpy as np

from ckcm_ros.model import CkcmParams
from ckcm_ros.model.geometry import rotation_zyx
from ckcm_ros.model.names import FORCE_TERMS
from ckcm_ros.ros.vocabulary import Event

from .data import ArmData, Series

#: One display unit per quantity, the same in the report, on the console and in the plots: (unit,
#: factor from SI). Lengths of actuators stay in m, speeds in m/s, forces in N, times in s.
UNITS = {"position": ("mm", 1e3), "orientation": ("mrad", 1e3), "latency": ("ms", 1e3)}


def rotation_angle(eta_a: np.ndarray, eta_b: np.ndarray) -> np.ndarray:
    """Angle [rad] of the rotation between two Z-Y-X Euler orientations (eq 19), batched.

    The geodesic distance theta of R = Ra^T Rb, with cos(theta) = (tr R - 1)/2 and sin(theta) =
    |axial vector of the skew part of R|, taken with atan2 so that micro-radian errors are
    resolved.
    """
    r = np.swapaxes(rotation_zyx(eta_a), -1, -2) @ rotation_zyx(eta_b)
    cos = (np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0
    axial = np.stack(
        [r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1
    )
    return np.arctan2(0.5 * np.linalg.norm(axial, axis=-1), cos)


def stamp_time(
    arm: ArmData, times: np.ndarray, t0: int, clock: str = "publish_time"
) -> np.ndarray | None:
    """Publish (or receive) times -> the arm's stamp time [s since t0] (sim time on /clock).

    Interpolated along the setpoint or command stream on the same ``clock`` (``"publish_time"`` or
    ``"log_time"``); None if the arm has neither. On publish times a recorder's backlog, which
    delays one topic's receive times more than another's, does not move the result.
    """
    for key in ("setpoint", "command", "pose"):
        s = arm.get(key)
        if s is not None and len(s) > 1:
            at = getattr(s, clock)
            order = np.argsort(at, kind="stable")
            return (np.interp(times, at[order], s.stamp[order]) - t0) / 1e9
    return None


def match_stamps(a: Series, b: Series) -> tuple[np.ndarray, np.ndarray, str]:
    """Index pairs of samples of ``a`` and ``b`` for the same instant.

    Equal header stamps, or (when fewer than half match, e.g. the sim stamps poses differently) the
    nearest stamp within half a period.
    """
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
    """Setpoint vs measured platform pose at the same stamp.

    Position error |p_sp - p| [m] and orientation error (rotation angle between the two
    orientations) [rad].
    """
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
    return {
        "matched": int(len(ia)),
        "method": how,
        "t": t,
        "position_error": pos,
        "orientation_error": ang,
        "position_m": _stats(pos),
        "orientation_rad": _stats(ang),
        "position_peak_time_s": float(t[np.argmax(pos)]),
        "orientation_peak_time_s": float(t[np.argmax(ang)]),
    }


def tracking_by_mode(track: dict | None, modes: list, first_mode: str | None) -> list[dict]:
    """The tracking error per segment between the kinematics node's mode changes.

    ``[{mode, t_start_s, t_end_s, samples, position_m, orientation_rad}]``; the segment before the
    first change is in ``first_mode`` (the mode told by the status history, else unknown).
    """
    if not track or not track.get("matched"):
        return []
    t = track["t"]
    # by time only, stable: changes at the same time keep the order they were published in (a
    # lockstep arm whose clock has not moved yet starts in hold and switches at the same stamp)
    changes = sorted(
        ((m["t_s"], m["mode"]) for m in modes if m["node"].endswith("kinematics_node")),
        key=lambda change: change[0],
    )
    edges = [(-np.inf, first_mode or "unknown")] + changes
    out = []
    for k, (start, mode) in enumerate(edges):
        end = edges[k + 1][0] if k + 1 < len(edges) else np.inf
        sel = (t >= start) & (t < end)
        if not np.any(sel):
            continue
        out.append(
            {
                "mode": mode,
                "t_start_s": float(t[sel][0]),
                "t_end_s": float(t[sel][-1]),
                "samples": int(np.count_nonzero(sel)),
                "position_m": _stats(track["position_error"][sel]),
                "orientation_rad": _stats(track["orientation_error"][sel]),
            }
        )
    return out


#: A length may step by at most this times v_max over the interval of two stamps: the plant's own
#: speed margin (``actuator_sim_node`` ``speed_margin``); beyond it the step is a jump.
JUMP_MARGIN = 1.05


def length_steps(stamp: np.ndarray, lengths: np.ndarray, v_max: float) -> tuple[float, int]:
    """The peak of |length step| / (v_max x stamp interval) and the number of jumps.

    Over consecutive samples whose stamps advance (a repeated stamp or a restarted clock gives no
    interval). A jump is a step beyond JUMP_MARGIN x v_max over its interval (+ 1 nm).
    """
    dt = np.diff(stamp) * 1e-9
    step = np.abs(np.diff(lengths, axis=0)).max(axis=1) if len(lengths) > 1 else np.zeros(0)
    forward = dt > 0.0
    if not np.any(forward):
        return 0.0, 0
    dt, step = dt[forward], step[forward]
    jumps = int(np.count_nonzero(step > JUMP_MARGIN * v_max * dt + 1e-9))
    return float(np.max(step / (v_max * dt))), jumps


def limits(arm: ArmData, params: CkcmParams) -> dict:
    """Actuator lengths, speeds and forces against their limits.

    Those of ``actuator/command`` and ``actuator/state`` against the stroke [l_min, l_max], the
    speed limit v_max and the force limit f_max; and their length steps from one stamp to the next
    against v_max (`length_steps`: a commanded jump).
    """
    out = {}
    for key in ("command", "state"):
        s = arm.get(key)
        if s is None:
            continue
        pos, vel, eff = s.values["position"], s.values["velocity"], s.values["effort"]
        step_ratio, jumps = length_steps(s.stamp, pos, params.v_max)
        out[key] = {
            "samples": len(s),
            "length_min_m": float(pos.min()),
            "length_max_m": float(pos.max()),
            "stroke_margin_m": float(min(pos.min() - params.l_min, params.l_max - pos.max())),
            "stroke_violations": int(
                np.count_nonzero(((pos < params.l_min) | (pos > params.l_max)).any(axis=1))
            ),
            "speed_peak_mps": float(np.abs(vel).max()),
            "speed_ratio": float(np.abs(vel).max() / params.v_max),
            "speed_violations": int(
                np.count_nonzero((np.abs(vel) > params.v_max * (1 + 1e-9)).any(axis=1))
            ),
            "length_step_ratio": step_ratio,
            "length_jumps": jumps,
            "force_peak_N": float(np.abs(eff).max()),
            "force_violations": int(
                np.count_nonzero((np.abs(eff) > params.f_max * (1 + 1e-9)).any(axis=1))
            ),
            "peak_speed_per_actuator_mps": [float(v) for v in np.abs(vel).max(axis=0)],
        }
    out["limits"] = {
        "l_min_m": params.l_min,
        "l_max_m": params.l_max,
        "v_max_mps": params.v_max,
        "f_max_N": params.f_max,
    }
    return out


def force_times(arm: ArmData, t0: int, t0_log: int) -> tuple[np.ndarray, str]:
    """Times of the ``actuator/force_terms`` samples (the message has no header).

    The stamp of the ``actuator/command`` published with it in the same step (paired in order when
    both topics have
    the same count, else the command received nearest in time, if 90 % are within half a command
    period), otherwise the receive time since the start of the recording.
    """
    ft, cmd = arm.get("force_terms"), arm.get("command")
    if cmd is not None and len(cmd) > 1:
        order = np.argsort(cmd.log_time, kind="stable")
        cl, cs = cmd.log_time[order], cmd.stamp[order]
        if len(cl) == len(ft):
            return (
                cs[np.argsort(np.argsort(ft.log_time, kind="stable"))] - t0
            ) / 1e9, "stamp of the actuator/command of the same step"
        j = np.clip(np.searchsorted(cl, ft.log_time), 1, len(cl) - 1)
        j = np.where(np.abs(ft.log_time - cl[j - 1]) < np.abs(ft.log_time - cl[j]), j - 1, j)
        tol = 0.5 * float(np.median(np.diff(cl)))
        if np.mean(np.abs(ft.log_time - cl[j]) <= tol) >= 0.9:
            return (cs[j] - t0) / 1e9, "stamp of the actuator/command received nearest in time"
    return (ft.log_time - t0_log) / 1e9, "receive time since the start of the recording"


def force_split(arm: ArmData, t0: int, t0_log: int, points: int = 5) -> dict | None:
    """The force split per actuator (rows inertial, velocity, gravity, total), plus peaks.

    At ``points`` instants evenly spread over the run, like the paper's Tables 1-2, plus the
    per-actuator peaks.
    """
    ft = arm.get("force_terms")
    if ft is None:
        return None
    terms = ft.values["terms"]  # (N, 4, 6)
    idx = np.unique(np.linspace(0, len(ft) - 1, points).round().astype(int))
    t, time_base = force_times(arm, t0, t0_log)
    table = [
        {
            "t_s": float(t[i]),
            **{name: [float(v) for v in terms[i, k]] for k, name in enumerate(FORCE_TERMS)},
        }
        for i in idx
    ]
    peak = np.abs(terms).max(axis=0)
    return {
        "samples": len(ft),
        "t": t,
        "time_base": time_base,
        "terms": terms,
        "table": table,
        "peak_N": {name: [float(v) for v in peak[k]] for k, name in enumerate(FORCE_TERMS)},
        "gravity_share": float(np.abs(terms[:, 2]).sum() / max(np.abs(terms[:, :3]).sum(), 1e-12)),
    }


def split_history(arm: ArmData, recording_start: int) -> tuple[list, list]:
    """(history, live) status events.

    ``~/status`` is transient-local (keep-last, ``qos.STATUS``): on subscribing, the recorder is
    handed the retained events first, published before the recording began, possibly long before.
    Those are *history*: published (DDS source timestamp) before the bag's first receive time
    ``recording_start`` [ns]. An event without a source timestamp counts as live.
    """
    history = [e for e in arm.events if 0 < e.get("publish_time", 0) < recording_start]
    live = [e for e in arm.events if not 0 < e.get("publish_time", 0) < recording_start]
    return history, live


def events(arm: ArmData, t0: int, t0_log: int, recording_start: int = 0) -> dict:
    """Mode changes, rejected inputs (per input topic) and counts per event kind from ``*/status``.

    For the events of the run only: the retained history (`split_history`) is summarised apart
    (counts, last mode, last fault) and never counted as events of the run.
    Event times are on the arm's stamp time axis (the status message has no stamp: its publish time
    is mapped through the setpoint/command stream), else receive times since the recording start.
    """
    modes, rejected, counts, warnings = [], {}, {}, []
    history, live = split_history(arm, recording_start)
    logs = np.array([e["log_time"] for e in live], dtype=np.int64)
    published = np.array([e["publish_time"] for e in live], dtype=np.int64)
    clock = "publish_time" if np.all(published > 0) else "log_time"  # a recorder without them
    at = published if clock == "publish_time" else logs
    mapped = stamp_time(arm, at, t0, clock) if len(logs) else None
    times = mapped if mapped is not None else (logs - t0_log) / 1e9
    for e, t in zip(live, times, strict=True):
        kind = e["values"].get("event", "")
        counts[kind] = counts.get(kind, 0) + 1
        t = float(t)
        if kind == Event.MODE:
            modes.append(
                {
                    "t_s": t,
                    "node": e["node"],
                    "mode": e["values"].get("mode", ""),
                    "message": e["message"],
                }
            )
        elif kind == Event.REJECTED:
            key = e["values"].get("input", "?")
            r = rejected.setdefault(key, {"count": 0, "reasons": []})
            r["count"] += 1
            reason = e["values"].get("reason", e["message"])
            if reason not in r["reasons"] and len(r["reasons"]) < 5:
                r["reasons"].append(reason)
        elif e["level"] >= 1:
            warnings.append({"t_s": t, "node": e["node"], "event": kind, "message": e["message"]})
    hist_counts: dict = {}
    for e in history:
        kind = e["values"].get("event", "")
        hist_counts[kind] = hist_counts.get(kind, 0) + 1
    last_mode = next(
        (e for e in reversed(history) if e["values"].get("event") == Event.MODE), None
    )
    last_fault = next((e for e in reversed(history) if e["level"] >= 1), None)
    return {
        "counts": counts,
        "mode_changes": modes,
        "rejected": rejected,
        "warnings": warnings,
        "faults": len(warnings) + sum(r["count"] for r in rejected.values()),
        "history": {
            "count": len(history),
            "counts": hist_counts,
            "last_mode": None if last_mode is None else last_mode["values"].get("mode", ""),
            "last_fault": None
            if last_fault is None
            else (
                f"{last_fault['node']} {last_fault['values'].get('event', '')}: "
                f"{last_fault['message']}"
            ),
        },
        "time_base": "stamp time"
        if mapped is not None
        else "receive time since the start of the recording",
    }


def _ms(x: np.ndarray) -> dict:
    if x.size == 0:
        return {}
    return {
        "min_ms": float(x.min() * 1e3),
        "mean_ms": float(x.mean() * 1e3),
        "p50_ms": float(np.percentile(x, 50) * 1e3),
        "p99_ms": float(np.percentile(x, 99) * 1e3),
        "max_ms": float(x.max() * 1e3),
    }


def sent_times(s: Series) -> tuple[np.ndarray, str]:
    """When each sample was *published*.

    The publisher's DDS source timestamps when the recorder stored them (every one non-zero), else
    the recorder's receive times. Receive times are not a measure of the loop: the recorder takes
    each topic from its own reader, and while it works off a backlog one topic can be received tens
    of milliseconds after another that was published later.
    """
    if len(s) and np.all(s.publish_time > 0):
        return s.publish_time, "publish time"
    return s.log_time, "receive time at the recorder"


def timing(arm: ArmData) -> dict:
    """Loop timing, each on the publish times of the messages (`sent_times`, wall clock).

    * ``command_period``: time between consecutive ``actuator/command`` publications (the
      controller's pace; its stamps step by the control period ``nominal_s``);
    * ``setpoint_to_command``: publish time of the command stamped t minus that of the setpoint
      stamped t (the controller's compute and hand-over time); a negative value is a command
      computed before the setpoint of its stamp was published (from an earlier setpoint,
      extrapolated or held), counted as ``before_setpoint``;
    * ``master_to_command``: publish time of each command minus that of the newest master/pose
      published before it (how old the operator's input is when it acts).
    """
    out: dict = {}
    cmd = arm.get("command")
    if cmd is None:
        return out
    cmd_t, base = sent_times(cmd)
    out["time_base"] = base
    if len(cmd) > 2:
        rx = np.diff(np.sort(cmd_t)) / 1e9
        st = np.diff(np.sort(cmd.stamp)) / 1e9
        nominal = float(np.median(st))
        out["command_period"] = {
            "nominal_s": nominal,
            "receive_mean_s": float(rx.mean()),
            "receive_jitter_std_ms": float(rx.std() * 1e3),
            "receive_jitter_p99_ms": float(np.percentile(np.abs(rx - rx.mean()), 99) * 1e3),
            "stamp_gaps": int(np.count_nonzero(st > 1.5 * nominal)) if nominal > 0 else 0,
            "periods": rx,
        }
    sp = arm.get("setpoint")
    if sp is not None:
        sp_t = sent_times(sp)[0]
        common, ia, ib = np.intersect1d(sp.stamp, cmd.stamp, return_indices=True)
        lat = (cmd_t[ib] - sp_t[ia]) / 1e9
        if lat.size:
            out["setpoint_to_command"] = {
                "matched": int(lat.size),
                **_ms(lat),
                "samples": lat,
                "before_setpoint": int(np.count_nonzero(lat < 0)),
            }
    master = arm.get("master")
    if master is not None:
        ml = np.sort(sent_times(master)[0])
        j = np.searchsorted(ml, cmd_t, side="right") - 1
        ok = (j >= 0) & (cmd_t <= ml[-1])  # only while the master streams
        lat = (cmd_t[ok] - ml[j[ok]]) / 1e9
        if lat.size:
            out["master_to_command"] = {"matched": int(lat.size), **_ms(lat), "samples": lat}
    return out
