"""Replay of recorded flights into the link: the telemetry stream reproduces the log's positions
and altitudes (real logs from ../shared/data)."""

import asyncio
import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from simlogs.replay import log_packets, pymavlink_url, replay_log
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.link import Link
from uvrsab_gcs.link.relay import free_udp_port, mavlink_message_id

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "telemetry"
VTOL = DATA / "ardupilot" / "vtol.tlog"
ULOG = DATA / "px4" / "sample_px4_events.ulg"
pytestmark = [pytest.mark.realdata, pytest.mark.timeout(120)]


def _need(path: Path) -> Path:
    if not path.is_file():
        pytest.skip(f"real log {path} not present (../shared/data is not part of the repository)")
    return path


async def _replay_into_link(path: Path, speed: float):
    """Replay ``path`` to a link and collect its 20 Hz telemetry snapshots."""
    port = free_udp_port()
    stop, connected = threading.Event(), threading.Event()
    result = {}
    packets = log_packets(path)
    heartbeat = next(p for p in packets if mavlink_message_id(p[1]) == 0)
    url = f"udpout://127.0.0.1:{port}"

    def play():
        # the vehicle's heartbeat until the link has found it, then the whole flight
        while not connected.is_set() and not stop.is_set():
            replay_log(path, url, packets=[heartbeat])
            time.sleep(0.1)
        result.update(replay_log(path, url, speed=speed, stop=stop.is_set, packets=packets))

    thread = threading.Thread(target=play, daemon=True)
    link = None
    snaps = []
    try:
        thread.start()
        link = await Link.connect(f"udpin://127.0.0.1:{port}", timeout_s=15)
        connected.set()
        async for s in link.telemetry(rate_hz=20):
            if not math.isnan(s.lat):
                snaps.append(s)
            if not thread.is_alive() or (result and s.last_message_age_s > 0.5):
                break
    finally:
        stop.set()
        thread.join(10)
        if link is not None:
            await link.close()
    return snaps, result


def _log_positions(path: Path):
    conn = mavutil.mavlink_connection(str(path))
    rows = []
    while (m := conn.recv_match(type="GLOBAL_POSITION_INT")) is not None:
        rows.append((m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, m.relative_alt * 1e-3))
    return np.array(rows)


@pytest.mark.slow
async def test_replay_tlog_reproduces_positions_and_altitudes():
    path = _need(VTOL)
    ref = _log_positions(path)
    snaps, result = await _replay_into_link(path, speed=50.0)
    assert result["messages_sent"] > 20000
    got = np.array([(s.lat, s.lon, s.alt_amsl_m, s.alt_rel_m) for s in snaps])
    assert len(got) > 40
    # every sample the link reported is one of the log's own, exactly (to the log's resolution)
    # ... and they come in the log's order (the first exact match at or after the previous one)
    idx = [0]
    for row in got:
        matches = np.flatnonzero(np.abs(ref - row).max(axis=1) < 1e-6)
        later = matches[matches >= idx[-1]]
        assert later.size, f"{row} is not in the log after sample {idx[-1]}"
        idx.append(int(later[0]))
    # spanning the flight: take-off to the 63 m climb
    assert idx[-1] - idx[1] > 0.8 * len(ref)
    assert got[:, 3].max() == pytest.approx(ref[:, 3].max(), abs=2.0) and got[:, 3].max() > 60.0
    assert snaps[-1].flight_mode != "UNKNOWN"


@pytest.mark.slow
async def test_replay_ulog_reproduces_global_position():
    from pyulog import ULog

    path = _need(ULOG)
    g = ULog(str(path), ["vehicle_global_position"]).get_dataset("vehicle_global_position").data
    ref = np.column_stack([g["lat"], g["lon"], g["alt"]]).astype(float)
    snaps, result = await _replay_into_link(path, speed=8.0)
    got = np.array([(s.lat, s.lon, s.alt_amsl_m) for s in snaps])
    assert len(got) > 30
    for row in got:
        d = np.abs(ref - row)
        same_place = (d[:, 0] < 2e-7) & (d[:, 1] < 2e-7)  # degE7 resolution of GLOBAL_POSITION_INT
        assert same_place.any() and d[same_place, 2].min() < 0.002  # and mm
    assert got[:, 2].min() == pytest.approx(ref[:, 2].min(), abs=0.5)
    assert got[:, 2].max() == pytest.approx(ref[:, 2].max(), abs=0.5)
    assert any(s.gps_fix_type >= 3 for s in snaps) and not math.isnan(snaps[-1].battery_pct)


def test_dataflash_log_becomes_position_messages():
    path = _need(DATA / "ardupilot" / "test.BIN")
    conn = mavutil.mavlink_connection(str(path))
    pos = []
    while (m := conn.recv_match(type="POS")) is not None:
        pos.append((m.Lat, m.Lng, m.Alt))
    from pymavlink.dialects.v20 import ardupilotmega as mav

    parser = mav.MAVLink(None)
    sent = []
    for _, buf in log_packets(path):
        for msg in parser.parse_buffer(buf) or []:
            if msg.get_type() == "GLOBAL_POSITION_INT":
                sent.append((msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3))
    assert len(sent) == len(pos) > 0
    assert np.abs(np.array(sent) - np.array(pos)).max() < 1e-3


def test_replay_rejects_bad_input(tmp_path):
    with pytest.raises(UserError, match="not found"):
        log_packets(tmp_path / "missing.tlog")
    bad = tmp_path / "x.csv"
    bad.write_text("a,b\n")
    with pytest.raises(UserError, match="not a flight log"):
        log_packets(bad)
    assert pymavlink_url("udpout://127.0.0.1:14540") == ("udpout:127.0.0.1:14540", None)
    assert pymavlink_url("serial:///dev/ttyUSB0:57600") == ("/dev/ttyUSB0", 57600)
    with pytest.raises(UserError):
        pymavlink_url("14540")
