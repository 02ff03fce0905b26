"""The link against the simulated vehicle over loopback UDP: connect, upload and verify, fly,
record, pause/resume, return to launch, link loss and packet loss.

Every test picks its own free port on 127.0.0.1, so parallel runs do not collide. Noise is off
where a test compares positions with the acceptance radius."""

import asyncio
import contextlib
import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest
from pymavlink import mavutil

from missions.export import mavlink_items
from simlogs.kinematics import Trajectory
from simlogs.vehicle import NoiseModel, SimVehicle, start_sim_vehicle_process
from uvrsab_gcs.geo import LocalFrame, haversine_m
from uvrsab_gcs.link import Link, LinkError, events_path, fly_mission
from uvrsab_gcs.link.relay import LossyUdpRelay, free_udp_port
from uvrsab_gcs.link.state import read_tlog_positions

HOME = (26.5123, 80.2329, 126.0)
FRAME = LocalFrame(*HOME)
pytestmark = pytest.mark.timeout(120)


def item(seq, command, east_m=0.0, north_m=0.0, up_m=0.0, p1=0.0, p2=0.0, p3=0.0, p4=math.nan, position=True):
    """A MISSION_ITEM_INT built by hand, position in ENU metres around HOME."""
    x = y = 0
    if position:
        lat, lon, _ = FRAME.to_wgs84(east_m, north_m, 0.0)
        x, y = int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7))
    return dict(seq=seq, frame=6 if position else 2, command=command, current=int(seq == 0), autocontinue=1,
                param1=float(p1), param2=float(p2), param3=float(p3), param4=float(p4), x=x, y=y, z=float(up_m),
                mission_type=0)


def square_mission(side_m=40.0, up_m=15.0, hold_s=0.0):
    pts = [(side_m, 0.0), (side_m, side_m), (0.0, side_m)]
    items = [item(0, 22, up_m=up_m)]
    for e, n in pts:
        items.append(item(len(items), 16, e, n, up_m, p1=hold_s, p2=1.0))
    items.append(item(len(items), 20, position=False))
    return items, pts


@contextlib.asynccontextmanager
async def vehicle_in_process(port, speedup=20.0, truth=None, noise=None, transfer_timeout_s=None):
    v = SimVehicle(f"udpout://127.0.0.1:{port}", home=HOME, speedup=speedup, truth_path=truth,
                   noise=noise or NoiseModel(gps_noise_m=0.0, baro_noise_m=0.0), transfer_timeout_s=transfer_timeout_s)
    task = asyncio.create_task(v.run())
    try:
        yield v
    finally:
        v.stop()
        await asyncio.wait_for(task, 15)


@contextlib.asynccontextmanager
async def flying_square(side_m, speedup):
    """A vehicle in this process flying the square mission; yields (vehicle, link, items)."""
    port = free_udp_port()
    items, _ = square_mission(side_m=side_m)
    async with vehicle_in_process(port, speedup=speedup) as v:
        link = await Link.connect(f"udpin://127.0.0.1:{port}", timeout_s=10)
        try:
            await link.wait_healthy(5)
            await link.upload(items)
            await link.start()
            yield v, link, items
        finally:
            await link.close()


async def _wait(cond, timeout_s, what):
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.05)


async def _on_first_leg_then_landed(v, east_m: float, command):
    """Once the square's first leg is past ``east_m``, send ``command`` (a Link coroutine
    function, no arguments); then wait for the touch-down."""
    await _wait(lambda: v.copter.pos_m[0] > east_m, 20, f"{east_m} m along the first leg")
    await command()
    await _wait(lambda: v.runner.landed, 30, "touch-down")


async def test_connect_reports_health_and_home():
    port = free_udp_port()
    async with vehicle_in_process(port):
        link = await Link.connect(f"udpin://127.0.0.1:{port}", timeout_s=10)
        try:
            await _wait(lambda: link.state.home_ok, 5, "home position")
            h = await link.wait_healthy(5)
            assert h.ok_to_fly and h.gps_fix_type >= 3 and h.battery_pct == pytest.approx(100, abs=1)
            s = link.snapshot()
            assert haversine_m(s.home_lat, s.home_lon, HOME[0], HOME[1]) < 0.05
            assert s.home_alt_amsl_m == pytest.approx(HOME[2], abs=0.01)
            assert s.alt_rel_m == pytest.approx(0.0, abs=0.01) and not s.in_air and not s.armed
        finally:
            await link.close()


async def test_connect_times_out_with_a_clear_error():
    port = free_udp_port()
    t0 = time.monotonic()
    with pytest.raises(LinkError, match="no autopilot answered"):
        await Link.connect(f"udpin://127.0.0.1:{port}", timeout_s=1.0)
    assert time.monotonic() - t0 < 5


@pytest.mark.slow
async def test_upload_200_items_and_download_identical():
    port = free_udp_port()
    items = [item(0, 22, up_m=10.0)]
    for i in range(1, 199):
        items.append(item(i, 16, 2.0 * (i % 20), 3.0 * (i // 20), 10.0 + i % 7, p1=0.5 * (i % 3), p2=1.0 + 0.1 * (i % 5),
                          p4=float(i % 360)))
    items.append(item(199, 20, position=False))
    async with vehicle_in_process(port) as v:
        link = await Link.connect(f"udpin://127.0.0.1:{port}", timeout_s=10)
        try:
            seen = []
            n = await link.upload(items, progress=seen.append)
            assert n == 200 and seen[-1] == 1.0 and seen == sorted(seen)
            back = await link._mission_raw.download_mission()
            assert len(back) == 200
            for a, b in zip(items, back):
                assert (a["seq"], a["command"], a["frame"], a["x"], a["y"]) == (b.seq, b.command, b.frame, b.x, b.y)
                assert b.z == pytest.approx(a["z"], abs=1e-5) and b.param2 == pytest.approx(a["param2"], abs=1e-6)
                assert (math.isnan(a["param4"]) and math.isnan(b.param4)) or b.param4 == pytest.approx(a["param4"])
            await _wait(lambda: len(v.items) == 200, 2, "vehicle to hold the mission")
        finally:
            await link.close()


@pytest.mark.slow
@pytest.mark.flight
async def test_fly_roof_mission_recording_passes_every_waypoint(tmp_path):
    from missions.plan import plan_mission
    from simlogs.demo_site import demo_site_geojson
    from uvrsab_gcs.site import site_from_geojson

    mission = plan_mission(site_from_geojson(demo_site_geojson()), "roof", ["A", "B"])
    home = (mission.home["lat"], mission.home["lon"], mission.home["alt_amsl_m"])
    port = free_udp_port()
    record, truth = tmp_path / "roof.tlog", tmp_path / "truth.npz"
    proc = start_sim_vehicle_process(f"udpout://127.0.0.1:{port}", home, speedup=40, truth_path=truth,
                                     gps_noise_m=0.0, baro_noise_m=0.0)
    try:
        result = await fly_mission(f"udpin://127.0.0.1:{port}", mission, record=record, timeout_s=60,
                                   connect_timeout_s=20)
    finally:
        proc.terminate()
        proc.wait(15)
    n_items = len(mavlink_items(mission))
    assert result["items_uploaded"] == n_items
    assert result["items_reached"] >= n_items - 1  # every item but (at most) the closing RTL
    assert result["record"] == str(record)
    # the recording: GLOBAL_POSITION_INT passes within the acceptance radius of every waypoint
    pos = read_tlog_positions(record)
    frame = LocalFrame(*home)
    e, n, _ = frame.to_enu([p["lat"] for p in pos], [p["lon"] for p in pos], home[2])
    track = np.column_stack([e, n, [p["alt_rel_m"] for p in pos]])
    h = mission.home
    for w in mission.waypoints:
        target = np.array([w.east_m - h["east_m"], w.north_m - h["north_m"], w.alt_rel_m])
        assert np.linalg.norm(track - target, axis=1).min() <= w.acceptance_radius_m + 0.05
    # camera events: one CAMERA_IMAGE_CAPTURED per photo waypoint, also in the events file
    conn = mavutil.mavlink_connection(str(record))
    photos = 0
    while (m := conn.recv_match(type="CAMERA_IMAGE_CAPTURED")) is not None:
        photos += 1
    n_photos = sum(1 for w in mission.waypoints if w.photo)
    assert photos == n_photos
    events = json.loads(events_path(record).read_text())
    assert sum(1 for ev in events["camera_events"] if ev["kind"] == "photo") == n_photos
    # the vehicle's truth: back on the ground at home, every photo taken looking straight down
    tr = Trajectory.load(truth)
    assert abs(tr.up_m[-1]) < 0.05 and math.hypot(tr.east_m[-1], tr.north_m[-1]) < 1.5
    assert len(tr.events_of("photo")) == n_photos
    pitches = [tr.interpolate(t)["gimbal_pitch_deg"] for t, _, _ in tr.events_of("photo")]
    assert max(abs(p + 90.0) for p in pitches) < 0.5


@pytest.mark.slow
@pytest.mark.flight
async def test_pause_holds_position_and_resume_completes():
    async with flying_square(side_m=60.0, speedup=10.0) as (v, link, items):
        await _wait(lambda: v.copter.speed() > 3.0 and v.runner.index >= 1, 20, "cruise on the first leg")
        await link.pause()
        await _wait(lambda: v.copter.speed() < 0.05, 10, "the vehicle to stop")
        held = v.copter.pos_m.copy()
        await asyncio.sleep(1.0)  # 10 s of simulated time
        assert np.linalg.norm(v.copter.pos_m - held) < 0.05
        assert link.snapshot().flight_mode == "HOLD" or v.mode.name == "HOLD"
        index_paused = v.runner.index
        await link.resume()
        await _wait(lambda: v.runner.landed and v.runner.finished, 40, "mission end and landing")
        reached = [i for _, k, i in v.events if k == "reached"]
        assert reached.count(index_paused) == 1 and set(range(len(items))) <= set(reached)


@pytest.mark.slow
@pytest.mark.flight
async def test_return_to_launch_lands_at_home():
    async with flying_square(side_m=100.0, speedup=10.0) as (v, link, items):
        await _on_first_leg_then_landed(v, 20.0, link.return_to_launch)
        assert math.hypot(*v.copter.pos_m[:2]) < 1.5 and abs(v.copter.pos_m[2]) < 0.05
        reached = {i for _, k, i in v.events if k == "reached"}
        assert 1 not in reached  # it never got to the first corner
        # it climbed to the return altitude before coming home
        assert max(r[3] for r in v.truth.rows) >= v.dyn.rtl_alt_m - 0.5
        await _wait(lambda: not link.snapshot().armed, 5, "disarm after landing")


@pytest.mark.slow
@pytest.mark.flight
async def test_land_comes_down_where_it_is_and_battery_drains():
    async with flying_square(side_m=60.0, speedup=20.0) as (v, link, items):
        await _on_first_leg_then_landed(v, 30.0, link.land)
        e, n, u = v.copter.pos_m
        assert e > 30.0 and abs(u) < 0.05  # down where it was, not at home
        # battery model: drained by (1 + 0.03 speed) / endurance per second in the air
        rows = np.array(v.truth.rows)
        dt = np.diff(rows[:, 0], prepend=rows[0, 0])
        airborne = rows[:, 3] > 0.01
        expected = 1.0 - float(np.sum(dt[airborne] * (1 + 0.03 * rows[airborne, 9]))) / v.endurance_s
        assert v.battery_frac == pytest.approx(expected, abs=0.01) and v.battery_frac < 0.995
        await _wait(lambda: abs(link.snapshot().battery_pct - 100 * v.battery_frac) <= 1.0, 3, "battery telemetry")


@pytest.mark.slow
async def test_vehicle_gone_mid_upload_is_an_error_not_a_success():
    gcs_port = free_udp_port()
    items = [item(0, 22, up_m=10.0)] + [item(i, 16, i, 0.0, 10.0) for i in range(1, 120)]
    with LossyUdpRelay(gcs_port) as relay:
        relay.cut_after_messages = (73, 40)  # MISSION_ITEM_INT: the vehicle vanishes after 40 items
        async with vehicle_in_process(relay.vehicle_port) as v:
            link = await Link.connect(f"udpin://127.0.0.1:{gcs_port}", timeout_s=10)
            try:
                await link.wait_healthy(5)
                t0 = time.monotonic()
                with pytest.raises(LinkError) as err:
                    await link.upload(items)
                elapsed = time.monotonic() - t0
                assert "upload" in str(err.value)
                assert elapsed < 30
                assert link.uploaded_count == 0 and v.items == []
                await _wait(lambda: not link.snapshot().link_ok, 5, "link_ok to drop")
            finally:
                await link.close()


@pytest.mark.slow
async def test_upload_survives_ten_percent_packet_loss():
    gcs_port = free_udp_port()
    items = [item(0, 22, up_m=10.0)] + [item(i, 16, i, 0.0, 10.0) for i in range(1, 200)]
    with LossyUdpRelay(gcs_port, loss=0.10, seed=5) as relay:
        # MAVSDK's per-step timeout at 0.15 s on both sides (loopback), so lost packets cost little; at 0.1 s a
        # fresh-clone suite run (2026-12-24, the quick demo's sfm beside it) timed out packets that were only late
        async with vehicle_in_process(relay.vehicle_port, transfer_timeout_s=0.15) as v:
            link = await Link.connect(f"udpin://127.0.0.1:{gcs_port}", timeout_s=10, transfer_timeout_s=0.15)
            try:
                await link.wait_healthy(10)
                assert await link.upload(items) == 200  # verified by download
                assert len(v.items) == 200
                assert relay.dropped[0] > 0 and relay.dropped[1] > 0
            finally:
                await link.close()


@pytest.mark.slow
@pytest.mark.flight
async def test_link_lost_in_flight_closes_recording(tmp_path):
    gcs_port = free_udp_port()
    items, _ = square_mission(side_m=80.0)
    record = tmp_path / "lost.tlog"
    with LossyUdpRelay(gcs_port) as relay:
        async with vehicle_in_process(relay.vehicle_port, speedup=5.0) as v:
            async def cut_when_airborne():
                await _wait(lambda: v.copter.pos_m[2] > 8.0, 30, "take-off")
                relay.cut()

            cutter = asyncio.create_task(cut_when_airborne())
            t0 = time.monotonic()
            with pytest.raises(LinkError, match="link lost"):
                await fly_mission(f"udpin://127.0.0.1:{gcs_port}", items, record=record, link_lost_s=2.0,
                                  timeout_s=60)
            await cutter
            assert time.monotonic() - t0 < 40
    pos = read_tlog_positions(record)  # closed cleanly: complete and readable
    assert len(pos) >= 5 and 7.0 < max(p["alt_rel_m"] for p in pos) < 15.0  # recorded up to the cut
    assert not (tmp_path / "lost.tlog.part").exists()


@pytest.mark.slow
@pytest.mark.flight
def test_cli_fly_in_between_mission_json(tmp_path):
    from missions.model import save_mission
    from missions.plan import plan_mission
    from simlogs.demo_site import demo_site_geojson
    from uvrsab_gcs.site import site_from_geojson

    mission = plan_mission(site_from_geojson(demo_site_geojson()), "in-between", ["A", "B"])
    path = tmp_path / "m.json"
    save_mission(mission, path)
    home = (mission.home["lat"], mission.home["lon"], mission.home["alt_amsl_m"])
    port = free_udp_port()
    proc = start_sim_vehicle_process(f"udpout://127.0.0.1:{port}", home, speedup=40)
    try:
        out = subprocess.run([sys.executable, "-m", "uvrsab_gcs.cli", "fly", str(path), "--connect",
                              f"udpin://127.0.0.1:{port}", "--record", str(tmp_path / "f.tlog"), "--json"],
                             capture_output=True, text=True, timeout=90)
    finally:
        proc.terminate()
        proc.wait(15)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert set(result) == {"items_uploaded", "items_reached", "duration_s", "record"}
    assert result["items_uploaded"] == len(mavlink_items(mission))
    assert result["items_reached"] >= result["items_uploaded"] - 1
    assert len(read_tlog_positions(result["record"])) > 20
    # video mission: start and stop events were recorded
    kinds = [e["kind"] for e in json.loads(events_path(result["record"]).read_text())["camera_events"]]
    assert kinds.count("video_start") == 1 and kinds.count("video_stop") == 1


def test_cli_fly_without_vehicle_fails_in_one_line(tmp_path):
    from missions.model import Mission, Waypoint, save_mission

    path = tmp_path / "m.json"
    save_mission(Mission("roof", [Waypoint(26.5, 80.2, 10, 0, 0, 10)]), path)
    port = free_udp_port()
    out = subprocess.run([sys.executable, "-m", "uvrsab_gcs.cli", "fly", str(path), "--connect",
                          f"udpin://127.0.0.1:{port}", "--connect-timeout-s", "1", "--record",
                          str(tmp_path / "x.tlog")], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0 and "no autopilot answered" in out.stderr
    assert not (tmp_path / "x.tlog").exists()
