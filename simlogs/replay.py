"""Play a recorded flight back as a live MAVLink vehicle (as MAVProxy's mavplayback does).

* ``.tlog``: every message from the vehicle, byte for byte, with its recorded timing divided by
  ``speed`` (messages from ground stations in the log are left out).
* PX4 ``.ulg`` and ArduPilot DataFlash ``.bin``: the logged position, attitude, battery, GPS,
  home and flight mode are turned into the MAVLink messages an autopilot would send
  (HEARTBEAT, GLOBAL_POSITION_INT, ATTITUDE, SYS_STATUS, GPS_RAW_INT, HOME_POSITION,
  EXTENDED_SYS_STATE) at the log's own rate.

The ground station listens (``udpin://0.0.0.0:14540``) and the replay sends to it
(``--connect udpout://127.0.0.1:14540``), like a vehicle does.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable, Iterator

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from uvrsab_gcs.errors import UserError
from uvrsab_gcs.link.mavlink_adapter import pymavlink_url, px4_nav_state_custom_mode  # noqa: F401 (replay's name)
from uvrsab_gcs.rotations import quat_to_euler_deg

MAV_TYPE_GCS = mav.MAV_TYPE_GCS
DATAFLASH_HEAD = bytes((0xA3, 0x95))  # every DataFlash record starts with these two bytes


def tlog_packets(path: Path) -> Iterator[tuple[float, bytes]]:
    """(unix time, packet bytes) of every vehicle message in a ``.tlog``."""
    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega", robust_parsing=True)
    gcs_sources = set()
    try:
        while True:
            msg = conn.recv_match()
            if msg is None:
                return
            if msg.get_type() == "BAD_DATA":
                continue
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if msg.get_type() == "HEARTBEAT" and msg.type == MAV_TYPE_GCS:
                gcs_sources.add(src)
            if src in gcs_sources or src[0] == 255:
                continue
            yield float(msg._timestamp), bytes(msg.get_msgbuf())
    finally:
        conn.close()


class _Encoder:
    def __init__(self, system_id: int = 1, component_id: int = 1):
        self.mav = mav.MAVLink(None, srcSystem=system_id, srcComponent=component_id)

    def pack(self, msg) -> bytes:
        return bytes(msg.pack(self.mav))


def _deg(rad: float) -> float:
    return math.degrees(rad)


def _gps_as_global_position(gps: dict) -> dict:
    """vehicle_gps_position in the layout of vehicle_global_position (degrees, metres AMSL)."""
    import numpy as np

    if "latitude_deg" in gps:
        lat, lon, alt = gps["latitude_deg"], gps["longitude_deg"], gps["altitude_msl_m"]
    else:  # older PX4: degE7 and millimetres
        lat, lon, alt = gps["lat"] * 1e-7, gps["lon"] * 1e-7, gps["alt"] * 1e-3
    keep = np.asarray(gps["fix_type"]) >= 3
    return {"timestamp": np.asarray(gps["timestamp"])[keep], "lat": np.asarray(lat, float)[keep],
            "lon": np.asarray(lon, float)[keep], "alt": np.asarray(alt, float)[keep]}


def ulog_packets(path: Path) -> list[tuple[float, bytes]]:
    """MAVLink packets (log time in s, bytes) made from a PX4 ULog's topics."""
    from pyulog import ULog

    try:
        ulog = ULog(str(path), ["vehicle_global_position", "vehicle_attitude", "battery_status", "vehicle_status",
                                "home_position", "vehicle_gps_position", "sensor_gps", "vehicle_local_position",
                                "vehicle_land_detected"])
    except Exception as exc:  # pyulog raises plain exceptions on a broken file
        raise UserError(f"cannot read the ULog ({exc})", path) from None
    topics = {}
    for d in ulog.data_list:
        if d.multi_id == 0:
            topics[d.name] = d.data
    if "vehicle_global_position" not in topics:
        gps = topics.get("vehicle_gps_position") or topics.get("sensor_gps")
        if gps is None:
            raise UserError("the ULog has neither vehicle_global_position nor GPS: nothing to replay", path)
        topics["vehicle_global_position"] = _gps_as_global_position(gps)
    enc = _Encoder()
    out: list[tuple[float, bytes]] = []
    t0 = ulog.start_timestamp

    def t_of(us) -> float:
        return (float(us) - t0) / 1e6

    home = topics.get("home_position")
    g = topics["vehicle_global_position"]
    home_alt = float(home["alt"][0]) if home is not None and len(home["timestamp"]) else float(g["alt"][0])
    lp = topics.get("vehicle_local_position")

    def velocity_at(us):
        if lp is None or not len(lp["timestamp"]):
            return 0.0, 0.0, 0.0
        import numpy as np

        i = int(min(np.searchsorted(lp["timestamp"], us), len(lp["timestamp"]) - 1))
        return float(lp["vx"][i]), float(lp["vy"][i]), float(lp["vz"][i])

    for i, us in enumerate(g["timestamp"]):
        vx, vy, vz = velocity_at(us)
        alt = float(g["alt"][i])
        out.append((t_of(us), enc.pack(mav.MAVLink_global_position_int_message(
            int(us // 1000) & 0xFFFFFFFF, int(round(float(g["lat"][i]) * 1e7)), int(round(float(g["lon"][i]) * 1e7)),
            int(round(alt * 1000)), int(round((alt - home_alt) * 1000)), int(round(vx * 100)), int(round(vy * 100)),
            int(round(vz * 100)), 65535))))
    a = topics.get("vehicle_attitude")
    if a is not None:
        for i, us in enumerate(a["timestamp"]):
            r, p, y = (math.radians(v) for v in quat_to_euler_deg(*(float(a[f"q[{k}]"][i]) for k in range(4))))
            out.append((t_of(us), enc.pack(mav.MAVLink_attitude_message(int(us // 1000) & 0xFFFFFFFF, r, p, y,
                                                                          0.0, 0.0, 0.0))))
    b = topics.get("battery_status")
    if b is not None:
        for i, us in enumerate(b["timestamp"]):
            rem = float(b["remaining"][i])
            volts = float(b["voltage_v"][i]) if "voltage_v" in b else 0.0
            out.append((t_of(us), enc.pack(mav.MAVLink_sys_status_message(
                0, 0, 0, 0, int(round(volts * 1000)), -1, int(round(rem * 100)) if rem >= 0 else -1,
                0, 0, 0, 0, 0, 0))))
    gps = topics.get("vehicle_gps_position") or topics.get("sensor_gps")
    if gps is not None:
        new_layout = "latitude_deg" in gps  # PX4 >= 1.14 logs degrees and metres; older ones degE7 and mm
        for i, us in enumerate(gps["timestamp"]):
            if new_layout:
                lat_e7 = int(round(float(gps["latitude_deg"][i]) * 1e7))
                lon_e7 = int(round(float(gps["longitude_deg"][i]) * 1e7))
                alt_mm = int(round(float(gps["altitude_msl_m"][i]) * 1000))
            else:
                lat_e7, lon_e7, alt_mm = int(gps["lat"][i]), int(gps["lon"][i]), int(gps["alt"][i])
            out.append((t_of(us), enc.pack(mav.MAVLink_gps_raw_int_message(
                int(us), int(gps["fix_type"][i]), lat_e7, lon_e7, alt_mm, 100, 100, 0, 0,
                int(gps["satellites_used"][i])))))
    if home is not None:
        for i, us in enumerate(home["timestamp"]):
            out.append((t_of(us), enc.pack(mav.MAVLink_home_position_message(
                int(round(float(home["lat"][i]) * 1e7)), int(round(float(home["lon"][i]) * 1e7)),
                int(round(float(home["alt"][i]) * 1000)), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0))))
    land = topics.get("vehicle_land_detected")
    if land is not None:
        for i, us in enumerate(land["timestamp"]):
            out.append((t_of(us), enc.pack(mav.MAVLink_extended_sys_state_message(
                0, 1 if int(land["landed"][i]) else 2))))
    out += _ulog_heartbeats(topics.get("vehicle_status"), t_of, enc, g["timestamp"])
    out.sort(key=lambda x: x[0])
    return out


def _ulog_heartbeats(status, t_of, enc: _Encoder, position_us) -> list[tuple[float, bytes]]:
    """HEARTBEAT at 1 Hz over the log (and at each status change), flight mode from nav_state."""
    import numpy as np

    start, end = float(position_us[0]), float(position_us[-1])
    times = list(np.arange(start, end + 1, 1e6))
    if status is not None:
        times = sorted(set(times) | {float(x) for x in status["timestamp"] if start <= x <= end})
    out = []
    for us in times:
        nav, armed = 4, False
        if status is not None and len(status["timestamp"]):
            i = int(np.searchsorted(status["timestamp"], us, side="right")) - 1
            if i >= 0:
                nav = int(status["nav_state"][i])
                armed = int(status["arming_state"][i]) == 2
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        out.append((t_of(us), enc.pack(mav.MAVLink_heartbeat_message(
            mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, base, px4_nav_state_custom_mode(nav),
            mav.MAV_STATE_ACTIVE, 3))))
    return out


def dataflash_packets(path: Path) -> list[tuple[float, bytes]]:
    """MAVLink packets (log time in s, bytes) made from an ArduPilot DataFlash ``.bin``.

    pymavlink's reader prints a line for every byte it cannot place ("bad header"): a file that
    does not start as a DataFlash log is refused before it is read, and the reader's lines about
    a damaged one are kept off the terminal (counted in the error when nothing is left)."""
    with open(path, "rb") as f:
        head = f.read(3)
    if head[:2] != DATAFLASH_HEAD or len(head) < 3 or head[2] != 0x80:
        raise UserError("not an ArduPilot DataFlash log (it does not start with a FMT record)", path)
    with tempfile.TemporaryFile() as noise:
        try:
            with _stderr_kept(noise), contextlib.redirect_stdout(sys.stderr):
                out = _dataflash_packets(path)
        except Exception as exc:  # pymavlink raises plain exceptions on a broken format record
            raise UserError(f"cannot read the DataFlash log ({exc})", path) from None
        noise.seek(0)
        skipped = noise.read().count(b"\n")
    if not out:
        extra = f" ({skipped} damaged records skipped)" if skipped else ""
        raise UserError(f"the DataFlash log has no POS/ATT/GPS messages: nothing to replay{extra}", path)
    return out


@contextlib.contextmanager
def _stderr_kept(sink):
    """Send everything written to the process's stderr (Python's and C code's) to the file ``sink``."""
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        os.dup2(sink.fileno(), 2)
        yield
    finally:
        sys.stderr.flush()
        os.dup2(saved, 2)
        os.close(saved)


def _dataflash_packets(path: Path) -> list[tuple[float, bytes]]:
    conn = mavutil.mavlink_connection(str(path))
    enc = _Encoder()
    out: list[tuple[float, bytes]] = []
    mode_num, last_hb, home_alt, t_first = 0, -1.0, None, None
    try:
        while True:
            m = conn.recv_match(type=["POS", "ATT", "BAT", "MODE", "GPS", "ORGN"])
            if m is None:
                break
            t = float(m._timestamp)
            t_first = t if t_first is None else t_first
            ms = int((t - t_first) * 1000) & 0xFFFFFFFF
            kind = m.get_type()
            if kind == "POS":
                alt = float(m.Alt)
                if home_alt is None:
                    home_alt = alt - float(getattr(m, "RelHomeAlt", 0.0) or 0.0)
                rel = float(getattr(m, "RelHomeAlt", alt - home_alt))
                out.append((t, enc.pack(mav.MAVLink_global_position_int_message(
                    ms, int(round(m.Lat * 1e7)), int(round(m.Lng * 1e7)), int(round(alt * 1000)), int(round(rel * 1000)),
                    0, 0, 0, 65535))))
            elif kind == "ATT":
                out.append((t, enc.pack(mav.MAVLink_attitude_message(
                    ms, math.radians(m.Roll), math.radians(m.Pitch), math.radians(m.Yaw), 0.0, 0.0, 0.0))))
            elif kind == "BAT":
                rem = int(getattr(m, "RemPct", -1))
                out.append((t, enc.pack(mav.MAVLink_sys_status_message(
                    0, 0, 0, 0, int(round(float(m.Volt) * 1000)), -1, rem, 0, 0, 0, 0, 0, 0))))
            elif kind == "GPS":
                out.append((t, enc.pack(mav.MAVLink_gps_raw_int_message(
                    int((t - t_first) * 1e6), int(m.Status), int(round(m.Lat * 1e7)), int(round(m.Lng * 1e7)),
                    int(round(m.Alt * 1000)), 100, 100, 0, 0, int(m.NSats)))))
            elif kind == "MODE":
                mode_num = int(getattr(m, "ModeNum", getattr(m, "Mode", 0)))
            elif kind == "ORGN" and int(getattr(m, "Type", 0)) == 1:
                out.append((t, enc.pack(mav.MAVLink_home_position_message(
                    int(round(m.Lat * 1e7)), int(round(m.Lng * 1e7)), int(round(m.Alt * 1000)), 0.0, 0.0, 0.0,
                    [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0))))
            if t - last_hb >= 1.0 or kind == "MODE":
                out.append((t, enc.pack(mav.MAVLink_heartbeat_message(
                    mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                    mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED, mode_num,
                    mav.MAV_STATE_ACTIVE, 3))))
                last_hb = t
    finally:
        conn.close()
    return out


def log_packets(path: str | Path) -> list[tuple[float, bytes]]:
    """The packets a replay of ``path`` sends, with their log times (by file type)."""
    path = Path(path)
    if not path.is_file():
        raise UserError("flight log not found", path)
    suffix = path.suffix.lower()
    if suffix == ".tlog":
        packets = list(tlog_packets(path))
    elif suffix == ".ulg":
        packets = ulog_packets(path)
    elif suffix == ".bin":
        packets = dataflash_packets(path)
    else:
        raise UserError("not a flight log replay can play (.tlog, .ulg or .bin)", path)
    if not packets:
        raise UserError("the log holds no vehicle messages", path)
    return packets


def replay_log(path: str | Path, url: str, speed: float = 1.0, stop: Callable[[], bool] | None = None,
               packets: list | None = None) -> dict:
    """Send the log's packets to ``url`` with their recorded spacing divided by ``speed``.

    ``stop()`` is polled between packets (e.g. a threading.Event's ``is_set``). Returns
    ``{"log", "messages_sent", "log_duration_s", "duration_s"}``."""
    if speed <= 0:
        raise UserError(f"--speed must be positive, got {speed}")
    packets = packets if packets is not None else log_packets(path)
    device, baud = pymavlink_url(url)
    try:
        out = mavutil.mavlink_connection(device, baud=baud or 57600, source_system=255)
    except Exception as exc:
        raise UserError(f"cannot open {url}: {exc}") from None
    sent = 0
    t_log0 = packets[0][0]
    t_wall0 = time.monotonic()
    try:
        for t_log, buf in packets:
            if stop is not None and stop():
                break
            wait = t_wall0 + (t_log - t_log0) / speed - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            out.write(buf)
            sent += 1
    finally:
        out.close()
    return {"log": str(path), "messages_sent": sent, "log_duration_s": round(packets[-1][0] - t_log0, 3),
            "duration_s": round(time.monotonic() - t_wall0, 3)}
