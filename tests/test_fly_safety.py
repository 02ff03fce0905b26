"""Flight safety and the MAVLink/MAVSDK seam: a vehicle far from the mission is refused, Ctrl-C
during ``uvrsab fly`` holds the vehicle and closes the recording, library noise stays off the
terminal, and the adapter's tables, retries and version range hold."""

from __future__ import annotations

import dataclasses
import logging
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from missions.export import mavlink_items
from missions.model import save_mission
from missions.plan import plan_mission
from simlogs.demo_site import demo_site_geojson
from simlogs.kinematics import Trajectory
from simlogs.vehicle import SET_MODES, start_sim_vehicle_process
from uvrsab_gcs.link import mavlink_adapter as ad
from uvrsab_gcs.cli import main
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.link import (LinkError, fly_mission, mission_progress, refuse_far_vehicle,
                             tell_vehicle_on_interrupt)
from uvrsab_gcs.link.relay import free_udp_port
from uvrsab_gcs.link.state import TelemetrySnapshot
from uvrsab_gcs.rotations import euler_deg_to_quat, quat_to_euler_deg
from uvrsab_gcs.site import site_from_geojson
from uvrsab_gcs.tui.flying import hud_lines

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def roof():
    site = site_from_geojson(demo_site_geojson())
    mission = plan_mission(site, "roof", ["A", "B"], "mavic_mini")
    assert not mission.violations
    return mission


def _home(mission) -> tuple[float, float, float]:
    return mission.home.lat, mission.home.lon, mission.home.alt_amsl_m


def _snap(lat, lon, home_lat=None, home_lon=None) -> TelemetrySnapshot:
    return TelemetrySnapshot(lat=lat, lon=lon, home_lat=lat if home_lat is None else home_lat,
                             home_lon=lon if home_lon is None else home_lon)


# --- the far-away vehicle ----------------------------------------------------------------------

def test_a_vehicle_at_a_swapped_home_is_refused_with_the_distance(roof):
    lat, lon, _ = _home(roof)
    refuse_far_vehicle(_snap(lat, lon), roof)  # at home: fine
    with pytest.raises(UserError) as err:
        refuse_far_vehicle(_snap(lon, lat), roof)  # latitude and longitude swapped
    msg = str(err.value)
    assert "\n" not in msg and "first waypoint" in msg and "--force" in msg
    d_km = float(msg.split(" is ")[1].split(" km")[0].replace(",", ""))
    assert 6000 < d_km < 7000  # 26.5 N 80.2 E to 80.2 N 26.5 E
    # the vehicle near the mission, its home elsewhere: refused as well
    with pytest.raises(UserError, match="home"):
        refuse_far_vehicle(_snap(lat, lon, home_lat=lat + 0.01), roof)  # home 1.1 km north
    # a few hundred metres is the limit, and it can be set
    north_400m = lat + 400 / 111_195
    with pytest.raises(UserError, match="limit is 300 m"):
        refuse_far_vehicle(_snap(north_400m, lon), roof)
    refuse_far_vehicle(_snap(north_400m, lon), roof, max_distance_m=600)
    # the TUI has no --force to offer
    with pytest.raises(UserError) as err:
        refuse_far_vehicle(_snap(lon, lat), roof, override=None)
    assert "--force" not in str(err.value)


def test_the_sites_distance_counts_even_when_the_first_waypoint_is_near(roof):
    lat, lon, _ = _home(roof)
    site = dict(roof.site)
    moved = [dict(f, geometry={"type": f["geometry"]["type"],
                               "coordinates": _shift(f["geometry"]["coordinates"], 0.05)})
             for f in site["features"]]  # the site 5.5 km north of its mission
    far_site = dataclasses.replace(roof, site=dict(site, features=moved))
    with pytest.raises(UserError, match=r"the mission.s site is 5,\d{3} m from the vehicle"):
        refuse_far_vehicle(_snap(lat, lon), far_site)


def _shift(coords, dlat):
    if coords and isinstance(coords[0], (int, float)):
        return [coords[0], coords[1] + dlat, *coords[2:]]
    return [_shift(c, dlat) for c in coords]


@pytest.mark.slow
@pytest.mark.flight
def test_fly_refuses_a_vehicle_6000_km_away_end_to_end(roof, tmp_path):
    path = tmp_path / "roof.json"
    save_mission(roof, path)
    lat, lon, alt = _home(roof)
    port = free_udp_port()
    vehicle = start_sim_vehicle_process(f"udpout://127.0.0.1:{port}", home=(lon, lat, alt), speedup=20.0,
                                        log_path=tmp_path / "vehicle.log")
    try:
        fly = [sys.executable, "-m", "uvrsab_gcs.cli", "fly", str(path), "--connect", f"udpin://127.0.0.1:{port}",
               "--record", str(tmp_path / "f.tlog")]
        proc = subprocess.run(fly, capture_output=True, text=True, timeout=90, cwd=ROOT)
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "refusing to upload" in lines[0] and " km from the mission" in lines[0], lines
        assert proc.stdout == "" and not list(tmp_path.glob("f.tlog*"))  # nothing recorded, nothing sent
        # --force overrides: it uploads and flies (here it cannot reach the mission in 3 s)
        proc = subprocess.run(fly + ["--force", "--timeout-s", "3"], capture_output=True, text=True, timeout=90,
                              cwd=ROOT)
        assert proc.returncode == 2 and "refusing" not in proc.stderr
        assert "did not complete within 3 s" in proc.stderr, proc.stderr
        assert (tmp_path / "f.tlog").exists() and not (tmp_path / "f.tlog.part").exists()
    finally:
        vehicle.terminate()
        vehicle.wait(20)
    sim_out = (tmp_path / "vehicle.log").read_text()
    assert f"home {lon:.6f}, {lat:.6f}" in sim_out and f"127.0.0.1:{port}" in sim_out  # sim vehicle says so


# --- Ctrl-C ---------------------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.flight
def test_ctrl_c_during_fly_holds_the_vehicle_and_closes_the_recording(roof, tmp_path):
    path = tmp_path / "roof.json"
    save_mission(roof, path)
    port = free_udp_port()
    truth = tmp_path / "truth.npz"
    tlog = tmp_path / "flight.tlog"
    vehicle = start_sim_vehicle_process(f"udpout://127.0.0.1:{port}", home=_home(roof), speedup=10.0,
                                        truth_path=truth, gps_noise_m=0.0, baro_noise_m=0.0)
    try:
        fly = subprocess.Popen([sys.executable, "-m", "uvrsab_gcs.cli", "fly", str(path), "--connect",
                                f"udpin://127.0.0.1:{port}", "--record", str(tlog)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        deadline = time.monotonic() + 60
        part = tlog.with_name(tlog.name + ".part")
        while not part.exists() and time.monotonic() < deadline and fly.poll() is None:
            time.sleep(0.1)
        assert part.exists(), "the flight did not start recording"
        time.sleep(4.0)  # 40 simulated seconds: climbed and on its way
        fly.send_signal(signal.SIGINT)
        out, err = fly.communicate(timeout=30)
        assert fly.returncode == 130, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "told to hold position and confirmed it" in lines[0], lines
        assert "waypoint" in lines[0] and str(tlog) in lines[0]
        assert tlog.exists() and not part.exists()
        assert tlog.with_name("flight.events.json").exists()
        time.sleep(1.5)  # 15 simulated seconds of holding
    finally:
        vehicle.terminate()
        vehicle.wait(20)
    tr = Trajectory.load(truth)
    last = tr.t_s > tr.t_s[-1] - 10.0
    assert tr.up_m[last].min() > 5.0  # still in the air, where it was told to stay
    moved = np.hypot(np.ptp(tr.east_m[last]), np.ptp(tr.north_m[last]))
    assert moved < 0.5 and np.ptp(tr.up_m[last]) < 0.5


# --- noise off the terminal --------------------------------------------------------------------

def test_mavsdk_internals_stay_off_the_terminal(caplog, capfd):
    from mavsdk.logging import LogLevel

    with caplog.at_level(logging.DEBUG, logger="uvrsab.mavsdk"):
        ad.on_mavsdk_log(LogLevel.ERROR, "Dropping subscription callbacks (12 so far): a subscriber is not "
                                         "keeping up.", "x.cpp", 1)
        ad.on_mavsdk_log(LogLevel.ERROR, "Connection refused", "x.cpp", 2)
    levels = {r.getMessage().split(" ")[0]: r.levelno for r in caplog.records}
    assert levels == {"Dropping": logging.DEBUG, "Connection": logging.WARNING}
    caplog.clear()
    ad.on_mavsdk_log(LogLevel.ERROR, "Dropping subscription callbacks (13 so far)", "x.cpp", 1)
    assert capfd.readouterr().err == ""  # not even Python's last-resort handler prints it


def _fmt_record() -> bytes:
    """The FMT record that starts every DataFlash log (the format of FMT itself)."""
    return (bytes((0xA3, 0x95, 0x80, 0x80, 89)) + b"FMT\0" + b"BBnNZ".ljust(16, b"\0")
            + b"Type,Length,Name,Format,Columns".ljust(64, b"\0"))


@pytest.mark.parametrize("head, needle", [(b"", "not an ArduPilot DataFlash log"),
                                          (_fmt_record(), "damaged records skipped")])
def test_replay_of_garbage_is_one_line(tmp_path, capfd, head, needle):
    garbage = tmp_path / "garbage.bin"
    garbage.write_bytes(head + np.random.default_rng(0).integers(0, 256, 20_000, dtype=np.uint8).tobytes())
    assert main(["sim", "replay", str(garbage), "--connect", "udpout://127.0.0.1:9"]) == 2
    captured = capfd.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "garbage.bin" in lines[0], lines[:3]
    assert "bad header" not in captured.out + captured.err


# --- the HUD counts waypoints ------------------------------------------------------------------

def test_progress_counts_waypoints_beside_items(roof):
    items = [i.as_dict() for i in mavlink_items(roof)]
    nav = [i["seq"] for i in items if i["command"] == ad.mav.MAV_CMD_NAV_WAYPOINT]
    assert len(nav) == len(roof.waypoints) < len(items)
    p = mission_progress(items, nav[11])  # flying to the 12th waypoint
    assert (p.item, p.items, p.waypoint, p.waypoints) == (nav[11] + 1, len(items), 12, len(roof.waypoints))
    assert mission_progress(items, 0).waypoint is None  # the take-off
    assert mission_progress(items, len(items)).waypoint == len(roof.waypoints)  # done
    # ArduPilot: the vehicle's item 0 is its home, not a waypoint of the plan
    ardu = [dict(items[0], command=ad.mav.MAV_CMD_NAV_WAYPOINT, seq=0)] + [dict(i, seq=i["seq"] + 1) for i in items]
    assert mission_progress(ardu, nav[11] + 1, seq_offset=1).waypoint == 12
    hud = hud_lines(_snap(26.5, 80.2), p)
    assert f"waypoint 12/{len(roof.waypoints)}" in hud[-1] and f"item {nav[11] + 1} of {len(items)}" in hud[-1]
    assert len(max(hud, key=len)) <= 35  # the side column at 80x24


# --- the adapter ---------------------------------------------------------------------------------

def test_mavsdk_version_range_is_the_one_declared_and_the_private_calls_exist():
    import tomllib
    from importlib.metadata import version

    from packaging.requirements import Requirement

    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    req = next(Requirement(d) for d in deps if Requirement(d).name == "mavsdk")
    assert str(req.specifier) == str(Requirement("mavsdk" + ad.MAVSDK_REQUIREMENT).specifier)
    assert req.specifier.contains(version("mavsdk"))
    lib = ad._lib()
    assert hasattr(lib, "mavsdk_set_timeout_s") and hasattr(lib, "mavsdk_configuration_set_mav_type")
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    ad.set_mav_type(config, ad.mav.MAV_TYPE_GCS)
    m = Mavsdk(config)
    try:
        ad.set_mavsdk_timeout(m, 0.2)
    finally:
        m.destroy()


def test_one_flight_mode_table_both_ways():
    for name in list(ad.PX4_AUTO_MODES.values()) + list(ad.PX4_MAIN_MODES.values()):
        assert ad.flight_mode_name(ad.mav.MAV_AUTOPILOT_PX4, 1, ad.px4_custom_mode(name)) == name
    assert ad.px4_custom_mode("MISSION") == (4 << 16) | (4 << 24)
    assert ad.flight_mode_name(ad.mav.MAV_AUTOPILOT_PX4, 1, ad.px4_nav_state_custom_mode(5)) == "RETURN_TO_LAUNCH"
    assert ad.flight_mode_name(ad.mav.MAV_AUTOPILOT_PX4, 1, ad.px4_nav_state_custom_mode(99)) == "HOLD"
    assert ad.flight_mode_name(ad.mav.MAV_AUTOPILOT_PX4, 0, 0) == "UNKNOWN"  # no custom mode
    known = set(ad.PX4_AUTO_MODES.values()) | set(ad.PX4_MAIN_MODES.values())
    assert set(SET_MODES) <= known and set(SET_MODES.values()) <= known  # the simulated vehicle's modes


def test_retries_are_decided_by_result_code():
    from mavsdk.plugins.mission_raw import MissionRawError, MissionRawResult

    timeout = MissionRawError(MissionRawResult.TIMEOUT, "upload_mission()")
    denied = MissionRawError(MissionRawResult.DENIED, "upload_mission()")
    assert ad.result_name(timeout) == "TIMEOUT" and ad.is_retryable(ad.result_name(timeout))
    assert not ad.is_retryable(ad.result_name(denied)) and not ad.is_retryable(None)
    assert ad.result_name(ValueError("TIMEOUT")) is None  # words in a message are not a result code


def test_urls_one_parser():
    assert ad.pymavlink_url("udpin://0.0.0.0:14540") == ("udpin:0.0.0.0:14540", None)
    assert ad.pymavlink_url("tcpout://host:5760") == ("tcp:host:5760", None)
    for bad in ("14540", "http://x:1", "udpout://"):
        with pytest.raises(UserError, match="not one of"):
            ad.pymavlink_url(bad)
    with pytest.raises(UserError, match="baud"):
        ad.pymavlink_url("serial:///dev/ttyUSB0")


def test_one_quaternion_conversion():
    w, x, y, z = euler_deg_to_quat(0.0, 0.0, 90.0)
    assert (w, x, y, z) == pytest.approx((math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)))
    rng = np.random.default_rng(3)
    for _ in range(50):
        rpy = (rng.uniform(-179, 179), rng.uniform(-89, 89), rng.uniform(-179, 179))
        assert quat_to_euler_deg(*euler_deg_to_quat(*rpy)) == pytest.approx(rpy, abs=1e-9)
    roll, pitch, yaw = quat_to_euler_deg(*euler_deg_to_quat(0.0, -90.0, 30.0))  # a nadir gimbal
    assert pitch == pytest.approx(-90.0) and roll == pytest.approx(0.0, abs=1e-9)
    arrays = quat_to_euler_deg(*np.array([euler_deg_to_quat(10.0, 20.0, 30.0)] * 3).T)
    assert np.allclose(np.array(arrays).T, [10.0, 20.0, 30.0])


# --- the flight policy's other endings ---------------------------------------------------------

class _StubLink:
    def __init__(self, fail: bool = False):
        self.told: list[str] = []
        self.fail = fail

    def progress(self):
        return mission_progress([{"seq": 0, "command": ad.mav.MAV_CMD_NAV_WAYPOINT},
                                 {"seq": 1, "command": ad.mav.MAV_CMD_NAV_WAYPOINT}], 1)

    async def pause(self):
        self._tell("hold")

    async def return_to_launch(self):
        self._tell("rtl")

    def _tell(self, what):
        if self.fail:
            raise LinkError("pause mission: no answer from the vehicle within 10 s")
        self.told.append(what)


async def test_an_interrupt_says_what_the_vehicle_was_told():
    for action, words in (("hold", "told to hold position and confirmed it (at waypoint 2 of 2)"),
                          ("rtl", "told to return to launch and confirmed it"),
                          ("continue", "told nothing and flies on with its mission")):
        link = _StubLink()
        assert words in await tell_vehicle_on_interrupt(link, action, started=True)
        assert link.told == ([] if action == "continue" else [action])
    link = _StubLink()
    assert "nothing was sent" in await tell_vehicle_on_interrupt(link, "hold", started=False) and not link.told
    said = await tell_vehicle_on_interrupt(_StubLink(fail=True), "hold", started=True)
    assert "did not confirm it" in said and "no answer" in said


@pytest.mark.slow
@pytest.mark.flight
async def test_a_landing_before_the_last_item_ends_the_flight_with_the_reason(tmp_path):
    import asyncio

    from simlogs.vehicle import NoiseModel, SimVehicle

    port = free_udp_port()
    home = (26.5123, 80.2329, 126.0)
    v = SimVehicle(f"udpout://127.0.0.1:{port}", home=home, speedup=20.0,
                   noise=NoiseModel(gps_noise_m=0.0, baro_noise_m=0.0))
    served = asyncio.create_task(v.run())
    frame = v.frame
    items = [dict(seq=0, frame=6, command=22, current=1, autocontinue=1, param1=0.0, param2=0.0, param3=0.0,
                  param4=math.nan, x=0, y=0, z=15.0, mission_type=0)]
    for k, (e, n) in enumerate([(200.0, 0.0), (200.0, 200.0)], start=1):
        lat, lon, _ = frame.to_wgs84(e, n, 0.0)
        items.append(dict(items[0], seq=k, command=16, current=0, param2=1.0, param4=math.nan,
                          x=int(round(float(lat) * 1e7)), y=int(round(float(lon) * 1e7))))
    items.append(dict(items[0], seq=3, command=20, current=0, z=0.0))
    try:
        flight = asyncio.create_task(fly_mission(f"udpin://127.0.0.1:{port}", items, record=tmp_path / "f.tlog",
                                                 timeout_s=120))
        t0 = time.monotonic()
        while v.copter.pos_m[0] < 30.0:  # on the first leg
            assert time.monotonic() - t0 < 40 and not flight.done(), "the flight did not get going"
            await asyncio.sleep(0.05)
        v.runner.land()  # a failsafe landing, as the vehicle decides it
        with pytest.raises(LinkError, match="landed before waypoint|landed at waypoint 1 of 2"):
            await asyncio.wait_for(flight, 30)
        assert (tmp_path / "f.tlog").exists() and not (tmp_path / "f.tlog.part").exists()
    finally:
        v.stop()
        await asyncio.wait_for(served, 15)
