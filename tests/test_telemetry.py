"""Telemetry readers on the real samples in ../shared/data, checked against the libraries' own
values, the reference dump, and coordinates read by hand from the files."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uvrsab_gcs.errors import UserError
from uvrsab_gcs.telemetry import TelemetryTable, detect_format, read_telemetry

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
TEL = DATA / "telemetry"
pytestmark = pytest.mark.realdata


def need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"real sample {path} is absent (../shared/data not mounted)")
    return path


# ---------------------------------------------------------------------------------------------
# PX4 ULog


def test_ulog_global_position_equals_pyulog():
    from pyulog import ULog

    path = need(TEL / "px4" / "sample_px4_events.ulg")
    table = read_telemetry(path)
    assert table.format == "ulog" and table.sources["lat"] == "vehicle_global_position"
    u = ULog(str(path))
    g = u.get_dataset("vehicle_global_position").data
    t = (g["timestamp"].astype(float) - u.start_timestamp) / 1e6
    got = table.at(t)
    np.testing.assert_allclose(got["lat"], g["lat"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got["lon"], g["lon"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got["alt_amsl_m"], g["alt"], rtol=0, atol=1e-4)
    # UTC from the GPS receiver: 2024-03-18 14:49 in this SITL log
    assert table.utc_start_s == pytest.approx(1710773350.346, abs=1.0)


def test_ulog_gps_only_log_uses_vehicle_gps_position():
    from pyulog import ULog

    path = need(TEL / "px4" / "sample_log_small.ulg")
    table = read_telemetry(path)
    assert table.sources["lat"] == "vehicle_gps_position"
    u = ULog(str(path))
    g = u.get_dataset("vehicle_gps_position").data
    t = (g["timestamp"].astype(float) - u.start_timestamp) / 1e6
    got = table.at(t)
    np.testing.assert_allclose(got["lat"], g["lat"] / 1e7, atol=1e-12)
    np.testing.assert_allclose(got["lon"], g["lon"] / 1e7, atol=1e-12)
    np.testing.assert_allclose(got["alt_amsl_m"], g["alt"] / 1e3, atol=1e-9)
    np.testing.assert_array_equal(got["satellites"], g["satellites_used"])
    np.testing.assert_allclose(got["hdop"], g["hdop"], atol=1e-6)
    # attitude from the quaternion: yaw in [0, 360) and the table's roll matches q at one sample
    a = u.get_dataset("vehicle_attitude").data
    ta = (a["timestamp"].astype(float) - u.start_timestamp) / 1e6
    q0, q1, q2, q3 = (a[f"q[{i}]"][100] for i in range(4))
    roll = np.degrees(np.arctan2(2 * (q0 * q1 + q2 * q3), 1 - 2 * (q1 * q1 + q2 * q2)))
    assert table.at([ta[100]])["roll_deg"][0] == pytest.approx(roll, abs=1e-6)
    assert 0 <= np.nanmin(table["yaw_deg"]) and np.nanmax(table["yaw_deg"]) < 360


def test_ulog_without_gps_is_a_clear_error(tmp_path):
    from pyulog import ULog

    src = need(TEL / "px4" / "sample_log_small.ulg")
    u = ULog(str(src))
    u._data_list = [d for d in u.data_list if d.name not in
                    ("vehicle_gps_position", "sensor_gps", "vehicle_global_position")]
    out = tmp_path / "nogps.ulg"
    u.write_ulog(str(out))
    assert detect_format(out) == "ulog"
    with pytest.raises(UserError, match="no position"):
        read_telemetry(out)


# ---------------------------------------------------------------------------------------------
# ArduPilot DataFlash and tlog


def _dump_records(path: Path, kind: str) -> list[dict]:
    out = []
    rx = re.compile(r": " + kind + r" \{(.*)\}$")
    for line in path.read_text().splitlines():
        m = rx.search(line)
        if m:
            out.append({k.strip(): float(v) for k, v in (kv.split(" : ") for kv in m.group(1).split(", "))})
    return out


def test_dataflash_values_equal_reference_dump():
    path = need(TEL / "ardupilot" / "test.BIN")
    dump = need(TEL / "ardupilot" / "test.BIN.py3.dumped")
    table = read_telemetry(path)
    assert table.format == "dataflash"
    recs = {k: _dump_records(dump, k) for k in ("POS", "GPS", "ATT", "BARO")}
    assert [len(recs[k]) for k in ("POS", "GPS", "ATT", "BARO")] == [23, 5, 24, 8]
    t0 = min(r["TimeUS"] for v in recs.values() for r in v)
    pos_t = np.array([(r["TimeUS"] - t0) / 1e6 for r in recs["POS"]])
    got = table.at(pos_t)
    np.testing.assert_allclose(got["lat"], [r["Lat"] for r in recs["POS"]], atol=1e-9)
    np.testing.assert_allclose(got["lon"], [r["Lng"] for r in recs["POS"]], atol=1e-9)
    np.testing.assert_allclose(got["alt_amsl_m"], [r["Alt"] for r in recs["POS"]], atol=1e-4)
    np.testing.assert_allclose(got["alt_rel_m"], [r["RelHomeAlt"] for r in recs["POS"]], atol=1e-4)
    att_t = np.array([(r["TimeUS"] - t0) / 1e6 for r in recs["ATT"]])
    ga = table.at(att_t)
    np.testing.assert_allclose(ga["roll_deg"], [r["Roll"] for r in recs["ATT"]], atol=1e-4)
    np.testing.assert_allclose(ga["pitch_deg"], [r["Pitch"] for r in recs["ATT"]], atol=1e-4)
    np.testing.assert_allclose(ga["yaw_deg"], [r["Yaw"] for r in recs["ATT"]], atol=1e-4)
    gps_t = np.array([(r["TimeUS"] - t0) / 1e6 for r in recs["GPS"]])
    gg = table.at(gps_t)
    np.testing.assert_array_equal(gg["satellites"], [r["NSats"] for r in recs["GPS"]])
    np.testing.assert_allclose(gg["hdop"], [r["HDop"] for r in recs["GPS"]], atol=1e-4)
    baro_t = np.array([(r["TimeUS"] - t0) / 1e6 for r in recs["BARO"]])
    np.testing.assert_allclose(table.at(baro_t)["alt_baro_m"], [r["Alt"] for r in recs["BARO"]], atol=1e-5)
    # the union of the four streams' distinct times is the table's axis
    assert len(table) == len(np.unique(np.concatenate([pos_t, att_t, gps_t, baro_t])))
    # UTC from GPS week 1973, 6448000 ms, less 18 leap seconds: 2017-10-29 01:47:10 UTC
    # (the median over fixes of GPS time minus TimeUS: the receiver's stamps jitter by a few ms)
    assert table.utc_start_s + gps_t[0] == pytest.approx(1509241630.0, abs=0.02)


def test_dataflash_text_log_reads_like_the_binary(tmp_path):
    from pymavlink import DFReader

    path = need(TEL / "ardupilot" / "test.BIN")
    reader = DFReader.DFReader_binary(str(path))
    lines = []
    while (m := reader.recv_msg()) is not None:
        if m.get_type() == "FMT":
            lines.append(f"FMT, {m.Type}, {m.Length}, {m.Name}, {m.Format}, {m.Columns}")
        else:
            vals = [v.decode(errors="replace") if isinstance(v, bytes) else str(v)
                    for v in (getattr(m, f) for f in m._fieldnames)]
            lines.append(", ".join([m.get_type()] + vals))
    text = tmp_path / "flight.log"
    text.write_text("\n".join(lines) + "\n")
    assert detect_format(text) == "dataflash-text"
    a, b = read_telemetry(text), read_telemetry(path)
    assert len(a) == len(b) == 60
    np.testing.assert_allclose(a["lat"], b["lat"], atol=1e-9)
    np.testing.assert_allclose(a["yaw_deg"], b["yaw_deg"], atol=1e-6)


def test_tlog_counts_and_altitude_match_pymavlink():
    from pymavlink import mavutil

    path = need(TEL / "ardupilot" / "vtol.tlog")
    conn = mavutil.mavlink_connection(str(path))
    gpi = []
    while True:
        m = conn.recv_match(type="GLOBAL_POSITION_INT")
        if m is None:
            break
        gpi.append((m._timestamp, m.lat / 1e7, m.lon / 1e7, m.relative_alt / 1e3))
    gpi = np.asarray(gpi)
    assert len(gpi) == 807
    table = read_telemetry(path)
    assert table.format == "tlog" and table.sources["lat"] == "GLOBAL_POSITION_INT"
    got = table.at(gpi[:, 0] - table.utc_start_s)
    np.testing.assert_allclose(got["lat"], gpi[:, 1], atol=1e-9)
    np.testing.assert_allclose(got["alt_rel_m"], gpi[:, 3], atol=1e-6)
    assert np.nanmax(table["alt_rel_m"]) == pytest.approx(gpi[:, 3].max(), abs=1e-6)
    assert 60.0 < gpi[:, 3].max() < 64.0
    assert table.has_attitude and not table.has_gimbal


# ---------------------------------------------------------------------------------------------
# DJI SRT: counts and first/last coordinates read by hand from the files

SRT_CASES = {
    # file: (records, (first lat, lon), (last lat, lon), first alt column and value, duration_s)
    "mavic_mini.SRT": (117, (48.0771, -121.7458), (48.0775, -121.7476), ("alt_rel_m", 200.70), 116.0),
    "p4_rtk.SRT": (55, (-34.237922, -58.851745), (-34.232349, -58.849196), ("alt_rel_m", 85.80), 54.0),
    "mavic_air2.srt": (25, (41.420684, 2.162162), (41.420686, 2.162162), ("alt_amsl_m", 27.3), 0.4),
    "air2s.srt": (17, (41.424724, 2.234156), (41.424730, 2.234102), ("alt_amsl_m", 117.0), 0.533),
    "mavic_2_style.SRT": (468, (-20.2533, 149.0251), (-20.2532, 149.0251), None, 467.0),
    "old_format.SRT": (468, (-20.2533, 149.0251), (-20.2532, 149.0251), ("alt_rel_m", 1.9), 467.0),
}


@pytest.mark.parametrize("name", sorted(SRT_CASES))
def test_srt_formats(name):
    count, first, last, alt, duration = SRT_CASES[name]
    table = read_telemetry(need(TEL / "dji" / name))
    assert table.format == "dji-srt" and table.time_base == "video"
    assert len(table) == count
    rows = table.position_rows()
    assert len(rows) == count
    assert (table["lat"][0], table["lon"][0]) == pytest.approx(first, abs=1e-9)
    assert (table["lat"][-1], table["lon"][-1]) == pytest.approx(last, abs=1e-9)
    assert table.duration_s == pytest.approx(duration, abs=1e-3)
    if alt:
        assert table[alt[0]][0] == pytest.approx(alt[1], abs=1e-9)


def test_srt_p4_rtk_flight_and_gimbal_angles():
    table = read_telemetry(need(TEL / "dji" / "p4_rtk.SRT"))
    # first record: F.PRY (2.7°, -7.0°, 110.1°), G.PRY (-24.4°, 0.0°, 110.4°), V.S 0.00m/s
    assert (table["pitch_deg"][0], table["roll_deg"][0], table["yaw_deg"][0]) == pytest.approx((2.7, -7.0, 110.1))
    assert (table["gimbal_pitch_deg"][0], table["gimbal_roll_deg"][0], table["gimbal_yaw_deg"][0]) == \
        pytest.approx((-24.4, 0.0, 110.4))
    # last record: F.PRY (8.4°, -20.1°, 109.2°), G.PRY (-24.4°, 0.0°, 111.9°)
    assert (table["pitch_deg"][-1], table["yaw_deg"][-1], table["gimbal_yaw_deg"][-1]) == pytest.approx((8.4, 109.2, 111.9))
    assert table["satellites"][0] == 15 and table["vel_d_m_s"][4] == pytest.approx(0.10)


def test_srt_mavic2_style_uses_record_clock():
    table = read_telemetry(need(TEL / "dji" / "mavic_2_style.SRT"))
    assert table.clock_start_local == "2017-08-05T14:11:51.393525"
    # one record a second by subtitle number (the clock itself repeats 14:16:31 and skips 14:16:30)
    assert np.allclose(np.diff(table.t_s), 1.0)
    assert any("time codes" in w for w in table.warnings)


def test_srt_broken_files():
    with pytest.raises(UserError, match="empty"):
        read_telemetry(need(TEL / "dji" / "broken_empty.SRT"))
    t1 = read_telemetry(need(TEL / "dji" / "broken_incomplete.SRT"))
    # 20 subtitles, the last one cut off before its GPS line
    assert len(t1) == 19 and any("1 of 20" in w for w in t1.warnings)
    assert t1["alt_rel_m"][0] == pytest.approx(20.1) and t1["alt_rel_m"][-1] == pytest.approx(7.7)
    t2 = read_telemetry(need(TEL / "dji" / "broken_incomplete2.SRT"))
    # 6 subtitles: the 3rd is cut inside "[latit", the 6th inside "[lo"
    assert len(t2) == 4 and any("2 of 6" in w for w in t2.warnings)
    assert t2.t_s.tolist() == pytest.approx([0.0, 0.04, 0.12, 0.16])


def test_srt_other_layouts():
    from uvrsab_gcs.telemetry.srt import parse_srt_text

    mini3 = ("1\n00:00:00,000 --> 00:00:00,033\n<font size=\"28\">FrameCnt: 1, DiffTime: 33ms\n"
             "2023-03-04 10:11:12.123\n[iso: 100] [shutter: 1/1000.0] [fnum: 1.7] [ev: 0] [color_md: default] "
             "[focal_len: 24.00] [latitude: 35.123456] [longitude: 139.654321] [rel_alt: 12.300 abs_alt: 75.400] "
             "[ct: 5500] [gb_yaw: -93.4 gb_pitch: -89.9 gb_roll: 0.0] </font>\n\n"
             "2\n00:00:00,033 --> 00:00:00,066\n<font size=\"28\">FrameCnt: 2, DiffTime: 33ms\n"
             "2023-03-04 10:11:12.156\n[latitude: 35.123460] [longitude: 139.654330] [rel_alt: 12.400 abs_alt: 75.500] "
             "[gb_yaw: -93.0 gb_pitch: -89.8 gb_roll: 0.1] </font>\n")
    t = parse_srt_text(mini3)
    assert len(t) == 2 and t.t_s.tolist() == pytest.approx([0.0, 0.033])
    assert (t["lat"][1], t["lon"][1], t["alt_rel_m"][1], t["alt_amsl_m"][1]) == pytest.approx((35.12346, 139.65433, 12.4, 75.5))
    assert (t["gimbal_yaw_deg"][0], t["gimbal_pitch_deg"][0]) == pytest.approx((-93.4, -89.9))
    assert t.clock_start_local == "2023-03-04T10:11:12.123000"


# ---------------------------------------------------------------------------------------------
# CSV and photos


def test_brighton_photos_give_18_poses_at_40_m():
    folder = need(DATA / "brighton_beach")
    table = read_telemetry(folder)
    assert table.format == "photos" and len(table) == 18
    ref = np.genfromtxt(folder / "telemetry.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
    order = [table.names.index(n) for n in ref["image"]]
    np.testing.assert_allclose(table["lat"][order], ref["latitude"], atol=1e-7)
    np.testing.assert_allclose(table["lon"][order], ref["longitude"], atol=1e-7)
    np.testing.assert_allclose(table["alt_rel_m"][order], ref["relative_altitude_m"], atol=1e-6)
    np.testing.assert_allclose(table["gimbal_pitch_deg"][order], ref["gimbal_pitch_deg"], atol=1e-6)
    np.testing.assert_allclose(table["gimbal_yaw_deg"][order], ref["gimbal_yaw_deg"], atol=1e-6)
    np.testing.assert_allclose(table["yaw_deg"][order], np.mod(ref["flight_yaw_deg"], 360), atol=1e-6)
    assert np.all(np.abs(table["alt_rel_m"] - 40.0) < 0.5)


def test_single_photo():
    photo = need(DATA / "brighton_beach" / "DJI_0035.JPG")
    assert detect_format(photo) == "photos"
    t = read_telemetry(photo)
    # telemetry.csv: DJI_0035.JPG,46.84271656,-91.99345531,40.0,198.51,-89.9,45.3,45.6
    assert len(t) == 1 and t.names == ["DJI_0035.JPG"]
    assert (t["lat"][0], t["lon"][0], t["alt_rel_m"][0], t["gimbal_yaw_deg"][0]) == pytest.approx(
        (46.84271656, -91.99345531, 40.0, 45.3), abs=1e-7)


def test_plain_csv_brighton():
    path = need(DATA / "brighton_beach" / "telemetry.csv")
    assert detect_format(path) == "csv"
    t = read_telemetry(path)
    assert len(t) == 18 and t.names[0] == "DJI_0018.JPG"
    assert (t["lat"][0], t["lon"][0], t["alt_rel_m"][0], t["alt_amsl_m"][0]) == pytest.approx(
        (46.84260708, -91.99455989, 39.8, 198.31))
    assert t["gimbal_pitch_deg"][-1] == pytest.approx(-89.9)


def test_airdata_csv_units(tmp_path):
    header = ("time(millisecond),datetime(utc),latitude,longitude,height_above_takeoff(feet),"
              "altitude_above_seaLevel(feet),speed(mph), xSpeed(mph), ySpeed(mph), zSpeed(mph),"
              " compass_heading(degrees), pitch(degrees), roll(degrees),isPhoto,isVideo,"
              "gimbal_heading(degrees),gimbal_pitch(degrees),satellites")
    rows = ["0,2021-06-01 10:00:00,26.5123,80.2329,0,413.4,0,0,0,0,90,0,0,0,0,90,0,12",
            "100,2021-06-01 10:00:00,26.5124,80.2330,32.8,446.2,10,10,0,2,91,-2,1,0,1,91,-45,13",
            "200,2021-06-01 10:00:00,26.5125,80.2331,65.6,479.0,10,10,0,2,92,-2,1,0,1,92,-90,13"]
    p = tmp_path / "flight.csv"
    p.write_text("\n".join([header] + rows) + "\n")
    t = read_telemetry(p)
    assert t.format == "airdata-csv" and len(t) == 3
    assert t.t_s.tolist() == pytest.approx([0.0, 0.1, 0.2])
    assert t["alt_rel_m"][1] == pytest.approx(32.8 * 0.3048)
    assert t["alt_amsl_m"][2] == pytest.approx(479.0 * 0.3048)
    assert t["vel_n_m_s"][1] == pytest.approx(10 * 0.44704)
    assert t["vel_d_m_s"][1] == pytest.approx(-2 * 0.44704)  # zSpeed is up
    assert t["gimbal_pitch_deg"][2] == -90 and t["recording"].tolist() == [0, 1, 1]
    assert t.utc_start_s == pytest.approx(1622541600.0)


# ---------------------------------------------------------------------------------------------
# detection and the command


def test_detection_is_by_content(tmp_path):
    cases = {TEL / "px4" / "sample_log_small.ulg": "ulog", TEL / "ardupilot" / "test.BIN": "dataflash",
             TEL / "ardupilot" / "vtol.tlog": "tlog", TEL / "dji" / "p4_rtk.SRT": "dji-srt",
             TEL / "dji" / "mavic_2_style.SRT": "dji-srt", DATA / "brighton_beach" / "telemetry.csv": "csv"}
    for src, fmt in cases.items():
        dst = tmp_path / f"renamed_{fmt}.dat"
        shutil.copyfile(need(src), dst)
        assert detect_format(dst) == fmt, src
    junk = tmp_path / "notes.txt"
    junk.write_text("hello\nworld\n")
    with pytest.raises(UserError, match="unrecognised"):
        detect_format(junk)


def test_interpolation_at_the_ends_and_across_gaps():
    t = TelemetryTable(np.array([0.0, 1.0, 2.0, 10.0]), {"lat": np.array([1.0, 2.0, 3.0, 11.0]),
                                                         "yaw_deg": np.array([350.0, 10.0, 30.0, 50.0]),
                                                         "satellites": np.array([5.0, 6.0, 7.0, 8.0])}, "csv")
    v = t.at([2.0 + 3e-15, 0.5, 1.5, -0.1, 6.0], max_gap_s=5.0)
    assert v["lat"][:3].tolist() == pytest.approx([3.0, 1.5, 2.5])
    assert np.isnan(v["lat"][3]) and np.isnan(v["lat"][4])  # before the log; inside an 8 s gap
    assert v["yaw_deg"][1] == pytest.approx(0.0)  # 350 -> 10 through north, not through 180
    assert v["satellites"][2] == 6.0  # discrete columns hold the previous value


def test_table_npz_round_trip():
    t = read_telemetry(need(TEL / "dji" / "p4_rtk.SRT"))
    back = TelemetryTable.from_arrays(t.to_arrays())
    assert back.format == t.format and back.time_base == "video" and len(back) == len(t)
    np.testing.assert_array_equal(back["lat"], t["lat"])


def test_cli_telemetry_json():
    path = need(TEL / "dji" / "mavic_mini.SRT")
    res = subprocess.run([sys.executable, "-m", "uvrsab_gcs.cli", "telemetry", str(path), "--json"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    assert s["format"] == "dji-srt" and s["samples"] == 117
    assert s["first"] == {"lat": 48.0771, "lon": -121.7458, "alt_rel_m": 200.7}
    assert s["last"] == {"lat": 48.0775, "lon": -121.7476, "alt_rel_m": 200.8}
    assert s["has_attitude"] is False and s["has_gimbal"] is False
    bad = subprocess.run([sys.executable, "-m", "uvrsab_gcs.cli", "telemetry", str(TEL / "dji" / "broken_empty.SRT")],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "empty" in bad.stderr and "Traceback" not in bad.stderr
