"""Link pieces that need no vehicle: URL checks, message decoding, item comparison, .tlog writing,
the mission-item interpreter of the simulated vehicle."""

import math

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from uvrsab_gcs.errors import UserError
from uvrsab_gcs.geo import LocalFrame
from uvrsab_gcs.link import check_url, health_from_state, items_match
from uvrsab_gcs.link.relay import mavlink_message_id
from uvrsab_gcs.link.state import TlogWriter, VehicleState, flight_mode_name


def test_check_url_accepts_mavsdk_schemes_and_rejects_others():
    for url in ("udpin://0.0.0.0:14540", "udpout://127.0.0.1:14550", "tcpout://10.0.0.1:5760",
                "serial:///dev/ttyUSB0:57600"):
        assert check_url(url) == url
    for bad in ("127.0.0.1:14540", "http://x", "udp14540", "udpin://"):
        with pytest.raises(UserError):
            check_url(bad)


def test_flight_mode_names_px4_and_ardupilot():
    px4_mission = (4 << 16) | (4 << 24)
    assert flight_mode_name(12, 1, px4_mission) == "MISSION"
    assert flight_mode_name(12, 1, (4 << 16) | (5 << 24)) == "RETURN_TO_LAUNCH"
    assert flight_mode_name(12, 1, 3 << 16) == "POSCTL"
    assert flight_mode_name(3, 1, 3, vehicle_type=2) == "AUTO"  # ArduCopter mode 3
    assert flight_mode_name(3, 1, 6, vehicle_type=2) == "RTL"


def _pack(msg, sysid=1, compid=1):
    m = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return msg.pack(m)


def test_vehicle_state_decodes_messages_with_their_scales():
    st = VehicleState()
    msgs = [
        mav.MAVLink_heartbeat_message(2, 12, 129, (4 << 16) | (4 << 24), 4, 3),
        mav.MAVLink_global_position_int_message(1000, 265123456, 802329876, 141500, 15500, 120, -340, -50, 9000),
        mav.MAVLink_attitude_message(1000, math.radians(2.0), math.radians(-3.0), math.radians(45.0), 0, 0, 0),
        mav.MAVLink_extended_sys_state_message(0, 2),
        mav.MAVLink_mission_current_message(7, 20),
    ]
    for m in msgs:
        decoded = mav.MAVLink(None).parse_char(_pack(m))
        st.update(decoded.get_type(), decoded.to_dict(), 100.0)
    s = st.take(100.5, link_timeout_s=3.0)
    assert s.lat == pytest.approx(26.5123456, abs=1e-9) and s.lon == pytest.approx(80.2329876, abs=1e-9)
    assert s.alt_amsl_m == pytest.approx(141.5) and s.alt_rel_m == pytest.approx(15.5)
    assert s.vel_north_m_s == pytest.approx(1.2) and s.vel_east_m_s == pytest.approx(-3.4)
    assert s.ground_speed_m_s == pytest.approx(math.hypot(1.2, 3.4))
    assert s.yaw_deg == pytest.approx(45.0, abs=1e-4) and s.pitch_deg == pytest.approx(-3.0, abs=1e-4)
    assert s.armed and s.in_air and s.flight_mode == "MISSION"
    assert (s.mission_item, s.mission_count) == (7, 20)
    assert s.link_ok and st.take(104.0, link_timeout_s=3.0).link_ok is False


def test_health_requires_fix_and_home():
    st = VehicleState()
    st.update("HEARTBEAT", {"type": 2, "autopilot": 12, "base_mode": 1, "custom_mode": 0}, 10.0)
    st.update("GPS_RAW_INT", {"fix_type": 2, "satellites_visible": 5}, 10.0)
    h = health_from_state(st, 10.1, 3.0)
    assert not h.ok_to_fly and not h.gps_ok and not h.home_ok
    assert any("GPS" in p for p in h.problems()) and any("home" in p for p in h.problems())
    st.update("GPS_RAW_INT", {"fix_type": 3, "satellites_visible": 11}, 10.2)
    st.update("HOME_POSITION", {"latitude": 265000000, "longitude": 802000000, "altitude": 126000}, 10.2)
    st.update("SYS_STATUS", {"battery_remaining": 15, "voltage_battery": 14800}, 10.2)
    h = health_from_state(st, 10.3, 3.0)
    assert h.gps_ok and h.home_ok and not h.battery_ok and not h.ok_to_fly
    st.update("SYS_STATUS", {"battery_remaining": 80, "voltage_battery": 16000}, 10.4)
    assert health_from_state(st, 10.5, 3.0).ok_to_fly


def _item(seq, **kw):
    d = dict(seq=seq, frame=6, command=16, current=0, autocontinue=1, param1=0.0, param2=1.0, param3=0.0,
             param4=float("nan"), x=265123000 + seq, y=802329000, z=20.0, mission_type=0)
    d.update(kw)
    return d


def test_items_match_float32_and_nan_but_catches_changes():
    sent = [_item(i, param2=0.1) for i in range(5)]
    got = [dict(it, param2=float(np.float32(0.1)), current=1 if it["seq"] == 0 else 0) for it in sent]
    assert items_match(sent, got) == []
    bad = [dict(it) for it in got]
    bad[3]["x"] += 1
    assert items_match(sent, bad) and "item 3" in items_match(sent, bad)[0]
    assert items_match(sent, got[:4])


def test_tlog_writer_round_trip_through_pymavlink(tmp_path):
    path = tmp_path / "f.tlog"
    w = TlogWriter(path)
    fields = {"message_id": 33, "time_boot_ms": 1234, "lat": 265123456, "lon": 802329876, "alt": 141500,
              "relative_alt": 15500, "vx": 1, "vy": 2, "vz": 3, "hdg": 9000}
    for k in range(3):
        assert w.write_fields(1_700_000_000.0 + k * 0.25, 33, dict(fields, time_boot_ms=1234 + k), 7, 1)
    assert w.write_fields(1_700_000_001.0, 253, {"severity": 6, "text": "hello"}, 7, 1)
    assert not (tmp_path / "f.tlog").exists()  # only .part until closed
    assert w.close() == path
    conn = mavutil.mavlink_connection(str(path))
    got = []
    while (m := conn.recv_match()) is not None:
        got.append(m)
    assert [m.get_type() for m in got] == ["GLOBAL_POSITION_INT"] * 3 + ["STATUSTEXT"]
    assert got[1].lat == 265123456 and got[1].time_boot_ms == 1235 and got[0].get_srcSystem() == 7
    assert got[1]._timestamp == pytest.approx(1_700_000_000.25, abs=1e-5)
    assert got[3].text == "hello"


def test_message_id_from_raw_datagrams():
    m = mav.MAVLink_mission_item_int_message(1, 1, 5, 6, 16, 0, 1, 0, 0, 0, 0, 1, 2, 3.0)
    assert mavlink_message_id(_pack(m)) == 73
    assert mavlink_message_id(b"hello") is None


def test_vehicle_interprets_export_items():
    from simlogs.vehicle import steps_from_items

    f = LocalFrame(26.5123, 80.2329, 126.0)
    lat, lon, _ = f.to_wgs84(30.0, -40.0, 0.0)
    items = [
        _item(0, command=22, x=265123000, y=802329000, z=12.0),
        _item(1, x=int(round(float(lat) * 1e7)), y=int(round(float(lon) * 1e7)), z=15.0, param1=2.0, param2=1.5,
              param4=90.0),
        _item(2, frame=2, command=178, param1=1.0, param2=7.0, param3=-1.0, x=0, y=0, z=0.0),
        _item(3, frame=2, command=205, param1=-90.0, param2=0.0, param3=0.0, x=0, y=0, z=2.0),
        _item(4, frame=2, command=2000, param3=1.0, param4=1.0, x=0, y=0, z=0.0),
        _item(5, frame=2, command=206, param1=4.0, param3=1.0, x=0, y=0, z=0.0),
        _item(6, frame=2, command=20, x=0, y=0, z=0.0),
    ]
    steps, warnings = steps_from_items(items, f)
    assert [s.kind for s in steps] == ["takeoff", "goto", "speed", "gimbal", "photo", "trigger_distance", "rtl"]
    assert warnings == []
    e, n, u = steps[1].position_m
    assert e == pytest.approx(30.0, abs=0.02) and n == pytest.approx(-40.0, abs=0.02) and u == 15.0
    assert (steps[1].hold_s, steps[1].acceptance_radius_m, steps[1].yaw_deg) == (2.0, 1.5, 90.0)
    assert steps[0].position_m[2] == 12.0 and steps[2].value == 7.0 and steps[3].value == -90.0
    assert steps[5].value == 4.0
