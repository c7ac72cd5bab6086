"""PX4 ULog (``.ulg``), read with pyulog (the PX4 project's own parser).

Channels: ``/ulog/<topic>/<instance>`` for every logged uORB topic instance (multi-instance
topics such as ``sensor_baro`` get one channel per instance), fields as pyulog flattens them
(``q[0]``, ``esc[1].esc_rpm``), padding left out; the JSON schema of each comes from the log's
own format definition (title = the uORB name, each field's C type in its description; ULog
carries no units). Logged text goes to ``/events``.

Signals for the pole check (PX4 v1.14+ topic names):

* ``/state``: ``vehicle_attitude.q`` (FRD body to NED, Hamilton ``[w, x, y, z]``) as
  roll/pitch/yaw, at the attitude's own sample times (``timestamp_sample``), with the body
  rates of ``vehicle_angular_velocity.xyz`` interpolated to those times (before v1.10 the
  attitude topic's own ``rollspeed/pitchspeed/yawspeed``, else ``sensor_combined``; before
  v1.6 the attitude may be logged as ``roll/pitch/yaw`` only). The state is never sampled
  faster than its slower source.
* controller output: ``vehicle_torque_setpoint.xyz`` instance 0, the rate controller's
  normalized torque (+-1 = the allocator's full authority on that axis).
* armed: ``actuator_armed.armed`` (else ``vehicle_status.arming_state == 2``); airborne:
  ``vehicle_land_detected.landed == false``.
"""

from __future__ import annotations

import contextlib
import io
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import orjson

from .detect import LogFormatError
from .source import LogSource, Row, Signals, intervals_from_flags

__all__ = ["open_ulog", "quat_to_euler", "ulog_vehicle_kind", "MAV_TYPE_KINDS"]

#: PX4 ``vehicle_status.vehicle_type`` (v1.14+).
_PX4_VEHICLE_TYPE = {1: "multirotor", 2: "fixed-wing", 3: "rover", 4: "other (airship)"}
#: MAVLink MAV_TYPE -> vehicle kind (MAVLink common.xml).
MAV_TYPE_KINDS = {1: "fixed-wing", 2: "multirotor", 3: "other (coaxial helicopter)",
                  4: "other (helicopter)", 10: "rover", 11: "other (boat)",
                  12: "other (submarine)", 13: "multirotor", 14: "multirotor",
                  15: "multirotor", 19: "vtol", 20: "vtol", 21: "vtol", 22: "vtol",
                  23: "vtol", 24: "vtol", 25: "vtol"}
#: PX4 ``arming_state`` value of ARMED.
_PX4_ARMED = 2
_INT_TYPES = {"int8_t", "uint8_t", "int16_t", "uint16_t", "int32_t", "uint32_t", "int64_t",
              "uint64_t"}


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad, ZYX) of Hamilton quaternions ``[w, x, y, z]``, shape (n, 4).

    >>> np.round(quat_to_euler(np.array([[np.cos(0.25), np.sin(0.25), 0, 0]])), 6).tolist()
    [[0.5, 0.0, 0.0]]
    """
    w, x, y, z = (q[:, i] for i in range(4))
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.column_stack([roll, pitch, yaw])


def _field_schema(type_str: str) -> dict[str, Any]:
    if type_str == "bool":
        kind = "boolean"
    elif type_str in _INT_TYPES or type_str == "char":
        kind = "integer"
    else:
        kind = "number"
    return {"type": kind, "description": f"ULog type {type_str}; no units in ULog"}


def _topic(name: str, multi_id: int) -> str:
    return f"/ulog/{name}/{multi_id}"


def _rate_hz(t_s: np.ndarray) -> float:
    if t_s.size < 2 or t_s[-1] <= t_s[0]:
        return 0.0
    return float((t_s.size - 1) / (t_s[-1] - t_s[0]))


def _dataset(ulog: Any, name: str, multi_id: int = 0) -> Any | None:
    for d in ulog.data_list:
        if d.name == name and d.multi_id == multi_id:
            return d
    return None


def _sample_times_s(d: Any) -> np.ndarray:
    key = "timestamp_sample" if "timestamp_sample" in d.data else "timestamp"
    return np.asarray(d.data[key], dtype=float) / 1e6


def ulog_vehicle_kind(ulog: Any, params: dict[str, float]) -> tuple[str, str]:
    """The vehicle kind of a ULog and what decided it."""
    st = _dataset(ulog, "vehicle_status")
    if st is not None and "vehicle_type" in st.data:
        if "is_vtol" in st.data and np.any(st.data["is_vtol"]):
            return "vtol", "vehicle_status.is_vtol"
        vals, counts = np.unique(st.data["vehicle_type"], return_counts=True)
        vt = int(vals[np.argmax(counts)])
        if vt in _PX4_VEHICLE_TYPE:
            return _PX4_VEHICLE_TYPE[vt], f"vehicle_status.vehicle_type {vt}"
    if st is not None and "is_rotary_wing" in st.data:  # PX4 before v1.13
        if "is_vtol" in st.data and np.any(st.data["is_vtol"]):
            return "vtol", "vehicle_status.is_vtol"
        rotary = bool(np.mean(st.data["is_rotary_wing"]) > 0.5)
        return ("multirotor" if rotary else "fixed-wing",
                f"vehicle_status.is_rotary_wing {int(rotary)}")
    if "MAV_TYPE" in params:
        mt = int(params["MAV_TYPE"])
        return MAV_TYPE_KINDS.get(mt, f"other (MAV_TYPE {mt})"), f"parameter MAV_TYPE {mt}"
    return "unknown", "no vehicle_status.vehicle_type and no MAV_TYPE parameter"


def _in_time_order(t_s: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Finite samples, sorted by time (np.interp needs increasing times)."""
    ok = np.isfinite(t_s) & np.isfinite(values).all(axis=1)
    t_s, values = t_s[ok], values[ok]
    order = np.argsort(t_s, kind="stable")
    return t_s[order], values[order]


def _attitude(ulog: Any) -> tuple[np.ndarray, np.ndarray, str] | None:
    """Attitude sample times (s) and roll/pitch/yaw (rad): ``vehicle_attitude.q``, or the
    Euler angles ``roll/pitch/yaw`` that PX4 logged beside it before v1.6."""
    att = _dataset(ulog, "vehicle_attitude")
    if att is None:
        return None
    t_att = _sample_times_s(att)
    if all(f"q[{i}]" in att.data for i in range(4)):
        q = np.column_stack([att.data[f"q[{i}]"] for i in range(4)]).astype(float)
        ok = np.isfinite(q).all(axis=1) & (np.linalg.norm(q, axis=1) > 0.5)
        t, eul = _in_time_order(t_att[ok], quat_to_euler(q[ok]))
        return t, eul, "vehicle_attitude.q (as roll/pitch/yaw)"
    if all(k in att.data for k in ("roll", "pitch", "yaw")):
        eul = np.column_stack([att.data[k] for k in ("roll", "pitch", "yaw")]).astype(float)
        t, eul = _in_time_order(t_att, eul)
        return t, eul, "vehicle_attitude.roll/pitch/yaw"
    return None


#: Where the body rates come from, newest PX4 first: (topic, fields, time key).
_RATE_SOURCES = (
    ("vehicle_angular_velocity", ("xyz[0]", "xyz[1]", "xyz[2]"), "vehicle_angular_velocity.xyz"),
    # PX4 before v1.10 logged the estimator's rates in the attitude topic itself
    ("vehicle_attitude", ("rollspeed", "pitchspeed", "yawspeed"),
     "vehicle_attitude.rollspeed/pitchspeed/yawspeed"),
    ("sensor_combined", ("gyro_rad[0]", "gyro_rad[1]", "gyro_rad[2]"), "sensor_combined.gyro_rad"),
    # PX4 before v1.5
    ("sensor_combined", ("gyro_rad_s[0]", "gyro_rad_s[1]", "gyro_rad_s[2]"),
     "sensor_combined.gyro_rad_s"),
)


def _body_rates(ulog: Any) -> tuple[np.ndarray, np.ndarray, str] | None:
    """Body-rate sample times (s), rates (rad/s) and their source."""
    for topic, fields, src in _RATE_SOURCES:
        d = _dataset(ulog, topic)
        if d is not None and all(f in d.data for f in fields):
            t = (_sample_times_s(d) if topic != "sensor_combined" else
                 np.asarray(d.data["timestamp"], dtype=float) / 1e6)
            w = np.column_stack([d.data[f] for f in fields]).astype(float)
            t, w = _in_time_order(t, w)
            if t.size >= 2:
                return t, w, src
    return None


def _signals(ulog: Any, end_s: float) -> Signals:
    sig = Signals()
    attitude = _attitude(ulog)
    if attitude is not None:
        t_att, eul, att_src = attitude
        eul[:, 2] = np.unwrap(eul[:, 2])
        sig.rates_hz["vehicle_attitude"] = _rate_hz(t_att)
        rates = _body_rates(ulog)
        if rates is not None and rates[0].size >= 2:
            t_r, w, src = rates
            sig.rates_hz[src.split(".")[0]] = _rate_hz(t_r)
            inside = (t_att >= t_r[0]) & (t_att <= t_r[-1])
            t_att, eul = t_att[inside], eul[inside]
            w_at = np.column_stack([np.interp(t_att, t_r, w[:, i].astype(float))
                                    for i in range(3)])
            sig.t_state_s = t_att
            sig.states = np.column_stack([eul[:, 0], w_at[:, 0], eul[:, 1], w_at[:, 1],
                                          eul[:, 2], w_at[:, 2]]).reshape(-1, 6)
            sig.state_source = (f"{att_src} with {src} interpolated to its sample times")
    tq = _dataset(ulog, "vehicle_torque_setpoint")
    old = _dataset(ulog, "actuator_controls_0")
    if tq is not None and "xyz[0]" in tq.data:
        sig.t_torque_s = _sample_times_s(tq)
        sig.torque_norm = np.column_stack([tq.data[f"xyz[{i}]"] for i in range(3)]
                                          ).astype(float)
        sig.torque_source = ("PX4 vehicle_torque_setpoint.xyz (rate controller output, "
                             "normalized: +-1 = the control allocator's full authority)")
        sig.rates_hz["vehicle_torque_setpoint"] = _rate_hz(sig.t_torque_s)
    elif old is not None and "control[0]" in old.data:  # PX4 before the control allocator
        sig.t_torque_s = _sample_times_s(old)
        sig.torque_norm = np.column_stack([old.data[f"control[{i}]"] for i in range(3)]
                                          ).astype(float)
        sig.torque_source = ("PX4 actuator_controls_0.control[0..2] (rate controller output "
                             "into the mixer, normalized: +-1 = full roll/pitch/yaw authority)")
        sig.rates_hz["actuator_controls_0"] = _rate_hz(sig.t_torque_s)
    sp = _dataset(ulog, "vehicle_attitude_setpoint")
    if sp is not None and "q_d[0]" in sp.data:
        qd = np.column_stack([sp.data[f"q_d[{i}]"] for i in range(4)]).astype(float)
        ok = np.isfinite(qd).all(axis=1) & (np.linalg.norm(qd, axis=1) > 0.5)
        sig.t_setpoint_s = np.asarray(sp.data["timestamp"], dtype=float)[ok] / 1e6
        sig.setpoint_rad = quat_to_euler(qd[ok])
        sig.setpoint_source = "vehicle_attitude_setpoint.q_d"
    elif sp is not None and "roll_body" in sp.data:
        sig.t_setpoint_s = np.asarray(sp.data["timestamp"], dtype=float) / 1e6
        sig.setpoint_rad = np.column_stack([sp.data[k] for k in ("roll_body", "pitch_body",
                                                                  "yaw_body")]).astype(float)
        sig.setpoint_source = "vehicle_attitude_setpoint.roll_body/pitch_body/yaw_body"
    arm = _dataset(ulog, "actuator_armed")
    if arm is not None and "armed" in arm.data:
        sig.armed_s = intervals_from_flags(arm.data["timestamp"] / 1e6, arm.data["armed"], end_s)
    else:
        st = _dataset(ulog, "vehicle_status")
        if st is not None and "arming_state" in st.data:
            sig.armed_s = intervals_from_flags(st.data["timestamp"] / 1e6,
                                               st.data["arming_state"] == _PX4_ARMED, end_s)
    land = _dataset(ulog, "vehicle_land_detected")
    if land is not None and "landed" in land.data:
        sig.airborne_s = intervals_from_flags(land.data["timestamp"] / 1e6,
                                              ~land.data["landed"].astype(bool), end_s)
        sig.airborne_source = "vehicle_land_detected.landed"
    else:
        sig.airborne_s = list(sig.armed_s)
        sig.airborne_source = "assumed airborne while armed (no vehicle_land_detected)"
    sig.messages = [(m.timestamp / 1e6, m.message) for m in ulog.logged_messages]
    return sig


def _rows(ulog: Any) -> Iterator[Row]:
    """Every logged sample, merged in time order (ties keep the log's topic order); a sample
    whose timestamp is 0 (published without one) is placed at the log's start."""
    start_us = int(ulog.start_timestamp)
    cols: list[tuple[str, list[str], list[list[Any]]]] = []
    stamps = []
    which = []
    for k, d in enumerate(ulog.data_list):
        keys = [f.field_name for f in d.field_data if not f.field_name.startswith("_padding")]
        cols.append((_topic(d.name, d.multi_id), keys, [d.data[f].tolist() for f in keys]))
        ts = np.asarray(d.data["timestamp"], dtype=np.int64)
        stamps.append(ts)
        which.append(np.column_stack([np.full(ts.size, k), np.arange(ts.size)]))
    msgs = [(int(m.timestamp), m.log_level_str(), m.message) for m in ulog.logged_messages]
    if not stamps:
        for t, level, text in msgs:
            yield "/events", t, {"level": level, "message": text}
        return
    t_all = np.concatenate(stamps)
    idx = np.concatenate(which)
    order = np.argsort(t_all, kind="stable")
    mi = 0
    for j in order.tolist():
        k, r = idx[j]
        t = int(t_all[j]) or start_us
        while mi < len(msgs) and msgs[mi][0] <= t:
            yield "/events", msgs[mi][0], {"level": msgs[mi][1], "message": msgs[mi][2]}
            mi += 1
        topic, keys, values = cols[k]
        yield topic, t, {key: v[r] for key, v in zip(keys, values, strict=True)}
    for t, level, text in msgs[mi:]:
        yield "/events", t, {"level": level, "message": text}


def _json_tokens(values: np.ndarray) -> list[bytes]:
    """Each element of a column as JSON text, by one C-level ``orjson`` encoding of the
    column: integers as integers, a double as its shortest round-trip text, a float32 as the
    double it is (0.10000000149011612, not 0.1: every value reads back unchanged), NaN and
    infinities as null (as the recorder writes them)."""
    if values.dtype.kind == "f" and values.dtype.itemsize < 8:
        values = values.astype(np.float64)
    try:
        text = orjson.dumps(np.ascontiguousarray(values), option=orjson.OPT_SERIALIZE_NUMPY)
    except orjson.JSONEncodeError:  # a dtype orjson does not take as an array
        text = orjson.dumps(values.tolist())
    return text[1:-1].split(b",") if values.size else []


def _constant(values: np.ndarray) -> bool:
    """True when a column of two or more has one value, bit for bit (-0.0 is not 0.0)."""
    if values.size < 2 or values.dtype.kind not in "biuf":
        return False
    bits = values.view(f"u{values.dtype.itemsize}")
    return bool((bits == bits[0]).all())


def _topic_messages(d: Any) -> list[bytes]:
    """Every message of one topic instance as its JSON bytes: one ``{"key":%s,...}``
    template per topic, holding the keys and the value of every column that never changes
    (about half the values of a PX4 log), filled by bytes ``%`` with the other columns'
    tokens, row by row."""
    parts, cols = [], []
    for f in d.field_data:
        if f.field_name.startswith("_padding"):
            continue
        values = d.data[f.field_name]
        key = orjson.dumps(f.field_name).replace(b"%", b"%%") + b":"
        if _constant(values):
            parts.append(key + _json_tokens(values[:1])[0])
        else:
            parts.append(key + b"%s")
            cols.append(_json_tokens(values))
    template = b"{" + b",".join(parts) + b"}"
    if not cols:
        return [template % ()] * int(d.data["timestamp"].size)
    return list(map(template.__mod__, zip(*cols, strict=True)))


def _event_json(level: str, text: str) -> bytes:
    return json.dumps({"level": level, "message": text}).encode()


def _event_slots(t_sorted: np.ndarray, n_zero: int, start_us: int, t_events: list[int]
                 ) -> list[int]:
    """Where each logged text goes among the rows in time order: before the first row (after
    the previous text's place) whose time is not earlier. ``t_sorted`` is sorted but for its
    first ``n_zero`` rows (stamped 0, placed at ``start_us``)."""
    rest = t_sorted[n_zero:]
    slots = []
    pos = 0
    for te in t_events:
        if pos < n_zero and start_us >= te:
            slot = pos
        else:
            slot = max(pos, n_zero + int(np.searchsorted(rest, te, side="left")))
        slots.append(slot)
        pos = slot
    return slots


def _encoded_rows(ulog: Any) -> Iterator[tuple[str, int, bytes]]:
    """:func:`_rows` already encoded as the JSON each MCAP message carries (the same
    document, built per column rather than per message: an import's hot loop). Every
    topic's messages are formatted in one pass, then taken in time order."""
    start_us = int(ulog.start_timestamp)
    texts: list[bytes] = []
    topics: list[str] = []
    stamps = []
    for d in ulog.data_list:
        texts.extend(_topic_messages(d))
        ts = np.asarray(d.data["timestamp"], dtype=np.int64)
        topics.extend([_topic(d.name, d.multi_id)] * ts.size)
        stamps.append(ts)
    t_all = np.concatenate(stamps) if stamps else np.zeros(0, dtype=np.int64)
    order = np.argsort(t_all, kind="stable")
    t_sorted = t_all[order]
    n_zero = int(np.count_nonzero(t_all == 0))
    t_sorted[:n_zero] = start_us
    ordered = order.tolist()
    row_topics = [topics[j] for j in ordered]
    row_t = t_sorted.tolist()
    row_texts = [texts[j] for j in ordered]
    msgs = [(int(m.timestamp), m.log_level_str(), m.message) for m in ulog.logged_messages]
    if not msgs:
        return zip(row_topics, row_t, row_texts, strict=True)
    out_topics: list[str] = []
    out_t: list[int] = []
    out_texts: list[bytes] = []
    pos = 0
    for slot, (t, level, text) in zip(_event_slots(t_sorted, n_zero, start_us,
                                                   [m[0] for m in msgs]), msgs, strict=True):
        out_topics += row_topics[pos:slot]
        out_t += row_t[pos:slot]
        out_texts += row_texts[pos:slot]
        out_topics.append("/events")
        out_t.append(t)
        out_texts.append(_event_json(level, text))
        pos = slot
    out_topics += row_topics[pos:]
    out_t += row_t[pos:]
    out_texts += row_texts[pos:]
    return zip(out_topics, out_t, out_texts, strict=True)


def _flown_parameters(ulog: Any) -> dict[str, float]:
    """The parameters in force when the vehicle first armed: the log's initial values with
    every change logged before that applied (an upload after boot, as a vehicle that is not
    restarted has it), or with every change when the log never shows arming."""
    params = {k: float(v) for k, v in ulog.initial_parameters.items()}
    armed_us = None
    for d in ulog.data_list:
        if d.name == "actuator_armed" and "armed" in d.data:
            on = np.flatnonzero(np.asarray(d.data["armed"]) > 0)
            if on.size:
                armed_us = int(d.data["timestamp"][on[0]])
            break
    for t_us, name, value in ulog.changed_parameters:
        if armed_us is None or t_us <= armed_us:
            params[str(name)] = float(value)
    return params


def open_ulog(path: str | Path) -> LogSource:
    """Open a ULog with pyulog.

    Raises
    ------
    LogFormatError
        pyulog cannot parse it (the message names the file and what failed).
    """
    from pyulog import ULog

    p = Path(path)
    said = io.StringIO()
    try:
        with contextlib.redirect_stdout(said):  # pyulog prints its warnings
            ulog = ULog(str(p), disable_str_exceptions=True)
    except Exception as exc:  # noqa: BLE001 - pyulog raises bare Exception, struct.error, ...
        raise LogFormatError(f"{p}: not a readable PX4 ULog: {type(exc).__name__}: "
                             f"{str(exc).splitlines()[0] if str(exc) else 'no detail'}"
                             ) from None
    params = _flown_parameters(ulog)
    info = {k: str(v) for k, v in ulog.msg_info_dict.items()}
    schemas: dict[str, tuple[str, dict[str, Any]]] = {}
    for d in ulog.data_list:
        props = {f.field_name: _field_schema(f.type_str) for f in d.field_data
                 if not f.field_name.startswith("_padding")}
        props["timestamp"]["description"] = "ULog type uint64_t; us since boot"
        schemas[_topic(d.name, d.multi_id)] = (d.name, {
            "title": d.name, "type": "object", "properties": props,
            "description": f"PX4 uORB topic {d.name}, instance {d.multi_id}, from the ULog's "
                           "format definition"})
    notes = []
    warnings = [line for line in said.getvalue().splitlines() if line.strip()]
    if warnings:
        notes.append(f"pyulog: {warnings[0]}" + (f" (and {len(warnings) - 1} more warnings)"
                                                 if len(warnings) > 1 else ""))
    if ulog.has_data_appended:
        notes.append("the ULog has appended data sections (read through pyulog)")
    if ulog.file_corruption:
        notes.append("the ULog is corrupt or cut short: read as far as pyulog could")
    if ulog.dropouts:
        lost_ms = sum(d.duration for d in ulog.dropouts)
        notes.append(f"{len(ulog.dropouts)} logger dropouts, {lost_ms} ms lost")
    end_s = ulog.last_timestamp / 1e6
    kind, why = ulog_vehicle_kind(ulog, params)
    info["changed_parameters"] = str(len(ulog.changed_parameters))
    info["parameters_read"] = ("the initial values with every change logged before the "
                               "first arming applied")
    return LogSource(p, "ulog", schemas, lambda: _rows(ulog), params, info, kind, why,
                     lambda: _signals(ulog, end_s), notes, p.stat().st_size,
                     encoded_rows=lambda: _encoded_rows(ulog))
