"""A corpus of log layouts: each read for its first and last position and its sample count.

Layouts without a real sample in ../shared/data are written here from short synthetic files in
the layout that public parsers (DJI_SRT_Parser and others) document; PX4 and ArduPilot variants
are the shared real logs with topics or messages taken out, written to a temporary folder.
"""

from __future__ import annotations

import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uvrsab_gcs.errors import UserError
from uvrsab_gcs.telemetry import read_telemetry

REPO = Path(__file__).resolve().parents[1]
TEL = REPO.parent / "shared" / "data" / "telemetry"


def srt(blocks: list[str]) -> str:
    return "\n\n".join(blocks) + "\n"


def timecode(k: int, step_s: float = 1.0) -> str:
    def fmt(t):
        return f"{int(t // 3600):02d}:{int(t // 60 % 60):02d}:{int(t % 60):02d},{int(round(t % 1 * 1000)):03d}"
    return f"{fmt(k * step_s)} --> {fmt((k + 1) * step_s)}"


LAT, LON = 26.512345, 80.232123  # somewhere in Kanpur


def _pos(k):  # a track going north-east, 1e-5 degrees a record
    return LAT + k * 1e-5, LON + k * 1e-5


SYNTHETIC_SRT = {
    # Mavic Pro / Phantom 4 (2017 firmware): HOME and GPS(lon,lat,satellites), BAROMETER height
    "mavic_pro": lambda k: f"{k + 1}\n{timecode(k)}\nHOME({LON:.4f},{LAT:.4f}) 2017.08.05 14:11:{51 + k:02d}\n"
                           f"GPS({_pos(k)[1]:.6f},{_pos(k)[0]:.6f},19) BAROMETER:{20.1 + k:.1f}\n"
                           "ISO:100 Shutter:60 EV:0 Fnum:2.2",
    # Mavic Air: frame counter, date with milliseconds, [latitude : ] [longtitude : ] (DJI's spelling)
    "mavic_air": lambda k: f"{k + 1}\n{timecode(k, 1 / 30)}\n<font size=\"36\">FrameCnt : {k + 1}, DiffTime : 33ms\n"
                           f"2018-05-20 13:14:06,{521 + 33 * k:03d},456\n[iso : 100] [shutter : 1/500.0] [fnum : 280] "
                           f"[ev : 0] [latitude : {_pos(k)[0]:.6f}] [longtitude : {_pos(k)[1]:.6f}] "
                           f"[altitude: {130.5 + k:.6f}] </font>",
    # Mini 3 / Mini 3 Pro: rel_alt and abs_alt in one bracket
    "mini_3": lambda k: f"{k + 1}\n{timecode(k, 1 / 30)}\n<font size=\"28\">FrameCnt: {k + 1}, DiffTime: 33ms\n"
                        f"2023-04-01 10:00:00.{33 * k:03d}\n[iso: 100] [shutter: 1/1000.0] [fnum: 1.7] [ev: 0] "
                        f"[color_md: default] [focal_len: 24.00] [latitude: {_pos(k)[0]:.6f}] "
                        f"[longitude: {_pos(k)[1]:.6f}] [rel_alt: {30.0 + k:.3f} abs_alt: {160.0 + k:.3f}] </font>",
    # Mavic 3: as Mini 3, plus the gimbal angles
    "mavic_3": lambda k: f"{k + 1}\n{timecode(k, 1 / 30)}\n<font size=\"28\">FrameCnt: {k + 1}, DiffTime: 33ms\n"
                         f"2023-04-01 10:00:00.{33 * k:03d}\n[iso: 100] [shutter: 1/1000.0] [fnum: 2.8] [ev: 0] "
                         f"[latitude: {_pos(k)[0]:.6f}] [longitude: {_pos(k)[1]:.6f}] "
                         f"[rel_alt: {30.0 + k:.3f} abs_alt: {160.0 + k:.3f}] "
                         f"[gb_yaw: {-93.4 + k:.1f} gb_pitch: -89.9 gb_roll: 0.0] </font>",
    # Matrice 300: latitude first, altitude in metres with an M, BAROMETER height, no milliseconds
    "matrice_300": lambda k: f"{k + 1}\n{timecode(k)}\n2022.06.21 16:06:{21 + k:02d}\n"
                             f"GPS({_pos(k)[0]:.4f},{_pos(k)[1]:.4f},0.0M) BAROMETER:{4.1 + k:.1f}M",
}
N_RECORDS = 7


@pytest.mark.parametrize("layout", sorted(SYNTHETIC_SRT))
def test_synthetic_srt_layouts_first_last_count(layout, tmp_path):
    path = tmp_path / f"{layout}.SRT"
    path.write_text(srt([SYNTHETIC_SRT[layout](k) for k in range(N_RECORDS)]))
    table = read_telemetry(path)
    assert table.format == "dji-srt"
    rows = table.fix_rows()
    assert len(rows) == len(table) == N_RECORDS
    digits = 4 if layout == "matrice_300" else 6
    for k, row in ((0, rows[0]), (N_RECORDS - 1, rows[-1])):
        lat, lon = _pos(k)
        assert table["lat"][row] == pytest.approx(round(lat, digits), abs=1e-9)
        assert table["lon"][row] == pytest.approx(round(lon, digits), abs=1e-9)
    if layout in ("mavic_pro", "matrice_300"):  # BAROMETER: height above take-off
        assert table["alt_rel_m"][[0, -1]] == pytest.approx([4.1 if layout == "matrice_300" else 20.1,
                                                              (4.1 if layout == "matrice_300" else 20.1) + 6])
    if layout in ("mini_3", "mavic_3"):
        assert table["alt_rel_m"][[0, -1]] == pytest.approx([30.0, 36.0])
        assert table["alt_amsl_m"][[0, -1]] == pytest.approx([160.0, 166.0])
    if layout == "mavic_3":
        assert table["gimbal_pitch_deg"][0] == pytest.approx(-89.9)
    if layout == "matrice_300":  # all altitudes 0.0M: the aircraft wrote none, so none is reported
        assert np.isnan(table["alt_amsl_m"]).all()
        assert table.clock_start_local == "2022-06-21T16:06:21"


def test_matrice_300_with_an_altitude_keeps_it(tmp_path):
    path = tmp_path / "m300.SRT"
    path.write_text(srt([f"{k + 1}\n{timecode(k)}\n2022.06.21 16:06:2{k}\nGPS(36.6146,-6.1120,{52.5 + k:.1f}M) "
                         f"BAROMETER:4.{k}M" for k in range(3)]))
    table = read_telemetry(path)
    assert (table["lat"][0], table["lon"][0]) == (36.6146, -6.1120)  # latitude first in this layout
    assert table["alt_amsl_m"].tolist() == pytest.approx([52.5, 53.5, 54.5])


SHARED_SRT = {  # name: (records, first (lat, lon), last (lat, lon)), checked by hand against the files
    "mavic_mini.SRT": (None, (48.0771, -121.7458), None),
    "p4_rtk.SRT": (None, (-34.237922, -58.851745), None),
    "mavic_air2.srt": (None, (41.420684, 2.162162), None),
    "air2s.srt": (None, (41.424724, 2.234156), None),
    "mavic_2_style.SRT": (None, (-20.2533, 149.0251), None),
    "old_format.SRT": (468, (-20.2533, 149.0251), (-20.2532, 149.0251)),
}


@pytest.mark.realdata
@pytest.mark.parametrize("name", sorted(SHARED_SRT))
def test_shared_srt_layouts(name):
    path = TEL / "dji" / name
    if not path.is_file():
        pytest.skip(f"{path} is absent (../shared/data not beside the project)")
    count, first, last = SHARED_SRT[name]
    table = read_telemetry(path)
    rows = table.fix_rows()
    assert len(rows) == len(table) and (count is None or len(rows) == count)
    assert (table["lat"][rows[0]], table["lon"][rows[0]]) == pytest.approx(first, abs=1e-9)
    if last:
        assert (table["lat"][rows[-1]], table["lon"][rows[-1]]) == pytest.approx(last, abs=1e-9)


def test_unknown_layout_is_one_clear_line(tmp_path):
    path = tmp_path / "weird.SRT"
    path.write_text(srt([f"{k + 1}\n{timecode(k)}\nPOSITION<{LAT},{LON}> ALT=30" for k in range(3)]))
    with pytest.raises(UserError):
        read_telemetry(path)
    res = subprocess.run([sys.executable, "-m", "uvrsab_gcs.cli", "telemetry", str(path), "--json"],
                         capture_output=True, text=True)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "weird.SRT" in res.stderr


# ---------------------------------------------------------------------------------------------
# PX4 ULog: only sensor_gps, only vehicle_gps_position, with vehicle_global_position

GPS_TOPICS = {"sensor_gps", "vehicle_gps_position", "vehicle_global_position"}


def ulog_with_only(src: Path, keep: set[str], out: Path) -> Path:
    from pyulog import ULog

    ulog = ULog(str(src))
    ulog._data_list = [d for d in ulog.data_list if d.name not in GPS_TOPICS - keep]
    ulog.write_ulog(str(out))
    return out


def own_fixes(src: Path, topic: str) -> tuple[int, tuple, tuple]:
    """The topic's own fixes straight from pyulog: count, first and last (lat, lon)."""
    from pyulog import ULog

    d = next(d for d in ULog(str(src), [topic]).data_list if d.name == topic)
    if topic == "vehicle_global_position":
        lat, lon = d.data["lat"], d.data["lon"]
        good = np.isfinite(lat)
    else:
        lat, lon = (d.data["latitude_deg"], d.data["longitude_deg"]) if "latitude_deg" in d.data else \
            (d.data["lat"] / 1e7, d.data["lon"] / 1e7)
        good = d.data["fix_type"] >= 2
    lat, lon = lat[good], lon[good]
    return int(good.sum()), (lat[0], lon[0]), (lat[-1], lon[-1])


@pytest.mark.realdata
@pytest.mark.parametrize("keep", [("sensor_gps",), ("vehicle_gps_position",),
                                  ("vehicle_global_position", "vehicle_gps_position")])
def test_ulog_position_count_is_the_fix_count(keep, tmp_path):
    src = TEL / "px4" / "sample_px4_events.ulg"
    if not src.is_file():
        pytest.skip(f"{src} is absent (../shared/data not beside the project)")
    path = ulog_with_only(src, set(keep), tmp_path / "variant.ulg")
    table = read_telemetry(path)
    summary = table.summary()
    count, first, last = own_fixes(src, keep[0])
    assert summary["position_source"] == keep[0]
    assert summary["position_samples"] == count
    assert len(table.position_rows()) >= count  # interpolated rows exist; they are not counted as fixes
    rows = table.fix_rows()
    assert (table["lat"][rows[0]], table["lon"][rows[0]]) == pytest.approx(first, abs=1e-7)
    assert (table["lat"][rows[-1]], table["lon"][rows[-1]]) == pytest.approx(last, abs=1e-7)


# ---------------------------------------------------------------------------------------------
# ArduPilot DataFlash with and without POS

def dataflash_without(src: Path, drop: str, out: Path) -> Path:
    """Copy a binary DataFlash log message by message, leaving out one message type."""
    data = src.read_bytes()
    lengths, drop_type, pos, kept = {128: 89}, None, 0, bytearray()
    while pos + 3 <= len(data):
        if data[pos] != 0xA3 or data[pos + 1] != 0x95:
            pos += 1
            continue
        kind = data[pos + 2]
        if kind == 128:
            ftype, flen, name = struct.unpack("<BB4s", data[pos + 3:pos + 9])
            lengths[ftype] = flen
            if name.rstrip(b"\0").decode() == drop:
                drop_type = ftype
        length = lengths.get(kind)
        if length is None:
            pos += 1
            continue
        if kind != drop_type:
            kept += data[pos:pos + length]
        pos += length
    out.write_bytes(bytes(kept))
    return out


@pytest.mark.realdata
@pytest.mark.parametrize("without_pos", [False, True])
def test_dataflash_with_and_without_pos(without_pos, tmp_path):
    src = TEL / "ardupilot" / "test.BIN"
    if not src.is_file():
        pytest.skip(f"{src} is absent (../shared/data not beside the project)")
    path = dataflash_without(src, "POS", tmp_path / "nopos.BIN") if without_pos else src
    dump = (TEL / "ardupilot" / "test.BIN.py3.dumped").read_text().splitlines()
    kind = "GPS" if without_pos else "POS"
    ref = [line for line in dump if f": {kind} {{" in line]
    if kind == "GPS":
        ref = [line for line in ref if int(line.split("Status : ")[1].split(",")[0]) >= 2]
    lat = [float(line.split("Lat : ")[1].split(",")[0]) for line in ref]
    lon = [float(line.split("Lng : ")[1].split(",")[0]) for line in ref]
    table = read_telemetry(path)
    summary = table.summary()
    assert summary["position_source"] == kind
    assert summary["position_samples"] == len(ref)
    rows = table.fix_rows()
    assert (table["lat"][rows[0]], table["lon"][rows[0]]) == pytest.approx((lat[0], lon[0]), abs=1e-7)
    assert (table["lat"][rows[-1]], table["lon"][rows[-1]]) == pytest.approx((lat[-1], lon[-1]), abs=1e-7)
