"""One simulated vehicle, several missions: after a landing it disarms and holds, a new upload
replaces the mission and its progress, and the next start flies from item 0 again, with pause,
return to launch and land still answered (the bug: the second start left it armed on the ground).

Every test picks its own free port on 127.0.0.1; noise is off so recorded positions can be held to
the acceptance radius."""

import asyncio
import math
import time

import numpy as np
import pytest

from simlogs.vehicle import start_sim_vehicle_process
from test_link_sim import FRAME, HOME, _wait, item, vehicle_in_process
from uvrsab_gcs.link import Link, fly_mission, mission_complete
from uvrsab_gcs.link.relay import free_udp_port
from uvrsab_gcs.link.state import read_tlog_positions

pytestmark = pytest.mark.timeout(90)
RADIUS_M = 1.0


def mission_a():
    """Take off to 12 m, two corners, return to launch: ends at home."""
    pts = [(25.0, 0.0, 12.0), (25.0, 20.0, 12.0)]
    items = [item(0, 22, up_m=12.0)] + [item(i + 1, 16, e, n, u, p2=RADIUS_M) for i, (e, n, u) in enumerate(pts)]
    items.append(item(len(items), 20, position=False))
    return items, pts, (0.0, 0.0)


def mission_b():
    """Take off to 8 m, three points to the west and south at other heights, land at the last one."""
    pts = [(-15.0, 5.0, 8.0), (-20.0, -15.0, 10.0), (-5.0, -20.0, 9.0)]
    items = [item(0, 22, up_m=8.0)] + [item(i + 1, 16, e, n, u, p2=RADIUS_M) for i, (e, n, u) in enumerate(pts)]
    items.append(item(len(items), 21, pts[-1][0], pts[-1][1], 0.0))
    return items, pts, pts[-1][:2]


def track_enu(tlog) -> np.ndarray:
    pos = read_tlog_positions(tlog)
    e, n, _ = FRAME.to_enu([p["lat"] for p in pos], [p["lon"] for p in pos], HOME[2])
    return np.column_stack([e, n, [p["alt_rel_m"] for p in pos]])


def assert_flew(tlog, pts, end_en):
    """The recorded track passes within the acceptance radius of every waypoint and ends on the
    ground at ``end_en``."""
    track = track_enu(tlog)
    assert len(track) > 10
    for p in pts:
        assert np.linalg.norm(track - np.array(p), axis=1).min() <= RADIUS_M + 0.05, p
    assert math.hypot(track[-1, 0] - end_en[0], track[-1, 1] - end_en[1]) < 1.5
    assert abs(track[-1, 2]) < 0.1


async def fly_once(link: Link, items, record, timeout_s=30.0):
    """Upload, record, start and follow one mission on an open link until it has landed."""
    await link.wait_healthy(5)
    n = await link.upload(items)
    assert n == len(items)
    link.state.items_reached.clear()
    link.state.was_in_air = False
    await link.start_recording(record)
    await link.start()
    await _wait(lambda: mission_complete(link.state, n), timeout_s, "the mission to complete and land")
    await link.stop_recording()
    return set(link.state.items_reached)


async def assert_disarmed_on_ground(link: Link, v=None):
    """What a PX4 reports after touch-down: disarmed, on the ground, holding."""
    def on_ground(s):
        return not s.armed and not s.in_air and s.flight_mode == "HOLD" and abs(s.alt_rel_m) < 0.1

    await _wait(lambda: on_ground(link.snapshot()), 3, "telemetry to say disarmed, on the ground, HOLD")
    if v is not None:
        assert not v.armed and v.runner.landed


async def test_two_missions_one_after_the_other_on_one_vehicle(tmp_path):
    port = free_udp_port()
    (items_a, pts_a, end_a), (items_b, pts_b, end_b) = mission_a(), mission_b()
    async with vehicle_in_process(port, speedup=40.0) as v:
        link = await Link.connect(f"udpin://127.0.0.1:{port}", timeout_s=10)
        try:
            reached_a = await fly_once(link, items_a, tmp_path / "a.tlog")
            # MISSION_ITEM_REACHED is sent once and not acknowledged: under load the last one can be
            # lost on loopback; the track below (every waypoint passed) and MISSION_CURRENT confirm the end
            assert reached_a >= set(range(len(items_a) - 1))
            await assert_disarmed_on_ground(link, v)
            takeoffs_before = sum(1 for _, k, _ in v.events if k == "takeoff")

            reached_b = await fly_once(link, items_b, tmp_path / "b.tlog")
            assert reached_b >= set(range(len(items_b) - 1))
            await assert_disarmed_on_ground(link, v)
            assert link.snapshot().mission_item == len(items_b)  # MISSION_CURRENT: past the last item
            assert sum(1 for _, k, _ in v.events if k == "takeoff") == takeoffs_before + 1
        finally:
            await link.close()
    assert_flew(tmp_path / "a.tlog", pts_a, end_a)
    assert_flew(tmp_path / "b.tlog", pts_b, end_b)
    # each recording is its own flight: the second one takes off from home (where the first
    # landed) and never goes near the first one's corners
    track_b = track_enu(tmp_path / "b.tlog")
    assert math.hypot(*track_b[0, :2]) < 1.5
    for p in pts_a:
        assert np.linalg.norm(track_b - np.array(p), axis=1).min() > 10.0


@pytest.mark.slow
@pytest.mark.flight
async def test_second_mission_answers_pause_rtl_land_and_flies_again_without_upload(tmp_path):
    port = free_udp_port()
    items_a, _, _ = mission_a()
    items_b, pts_b, end_b = mission_b()
    async with vehicle_in_process(port, speedup=20.0) as v:
        link = await Link.connect(f"udpin://127.0.0.1:{port}", timeout_s=10)
        try:
            await fly_once(link, items_a, tmp_path / "a.tlog")
            await assert_disarmed_on_ground(link, v)

            # second mission: pause on the first leg, hold, resume, then return to launch
            await link.upload(items_b)
            await link.start()
            await _wait(lambda: v.runner.index >= 2 and v.copter.speed() > 2.0, 15, "the second leg")
            await link.pause()
            await _wait(lambda: v.copter.speed() < 0.05, 10, "the vehicle to stop")
            held = v.copter.pos_m.copy()
            await asyncio.sleep(0.5)  # 10 s of simulated time
            assert np.linalg.norm(v.copter.pos_m - held) < 0.05 and held[2] > 5.0
            await _wait(lambda: link.snapshot().flight_mode == "HOLD", 3, "HOLD in the heartbeat")
            await link.resume()
            await _wait(lambda: v.runner.index >= 3, 15, "the third point")
            await link.return_to_launch()
            await _wait(lambda: v.runner.landed, 20, "landing at home")
            assert math.hypot(*v.copter.pos_m[:2]) < 1.5
            assert max(r[3] for r in v.truth.rows[-400:]) >= v.dyn.rtl_alt_m - 0.5  # climbed to RTL height
            await assert_disarmed_on_ground(link, v)

            # the same mission again, no upload: from item 0, and a land command brings it down where it is
            t_start = v.t_sim_s
            link.state.items_reached.clear()
            await link.start()
            await _wait(lambda: v.runner.index >= 2 and v.copter.pos_m[0] < -10.0, 15, "the first point again")
            reached_again = sorted({i for t, k, i in v.events if k == "reached" and t >= t_start})
            assert reached_again[:2] == [0, 1]
            await _wait(lambda: 0 in link.state.items_reached and 1 in link.state.items_reached, 3,
                        "MISSION_ITEM_REACHED 0 and 1 again")
            await link.land()
            await _wait(lambda: v.runner.landed, 20, "touch-down")
            e, n, u = v.copter.pos_m
            assert e < -10.0 and abs(u) < 0.05  # where it was, not at home
            await assert_disarmed_on_ground(link, v)
        finally:
            await link.close()


@pytest.mark.slow
@pytest.mark.flight
async def test_vehicle_process_flies_two_fly_mission_calls(tmp_path):
    """``uvrsab sim vehicle`` once, ``uvrsab fly`` twice (each its own connection)."""
    port = free_udp_port()
    proc = start_sim_vehicle_process(f"udpout://127.0.0.1:{port}", HOME, speedup=40, gps_noise_m=0.0,
                                     baro_noise_m=0.0)
    try:
        results = []
        for items, _, _ in (mission_a(), mission_b()):
            name = f"m{len(results)}.tlog"
            t0 = time.monotonic()
            results.append(await fly_mission(f"udpin://127.0.0.1:{port}", items, record=tmp_path / name,
                                             timeout_s=30, connect_timeout_s=20))
            assert time.monotonic() - t0 < 60
    finally:
        proc.terminate()
        proc.wait(15)
    for r, (items, pts, end) in zip(results, (mission_a(), mission_b())):
        assert r["items_uploaded"] == len(items) and r["items_reached"] == len(items)
        assert_flew(r["record"], pts, end)


@pytest.mark.slow
@pytest.mark.flight
async def test_upload_in_flight_replaces_the_mission_and_an_upload_during_rtl_keeps_returning():
    port = free_udp_port()
    (items_a, _, _), (items_b, _, end_b) = mission_a(), mission_b()
    async with vehicle_in_process(port, speedup=20.0) as v:
        link = await Link.connect(f"udpin://127.0.0.1:{port}", timeout_s=10)
        try:
            await link.wait_healthy(5)
            await link.upload(items_a)
            await link.start()
            await _wait(lambda: v.runner.index >= 1 and v.copter.pos_m[0] > 8.0, 15, "the first leg of A")
            await link.upload(items_b)  # in the air: the new mission waits, the vehicle holds
            await _wait(lambda: v.copter.speed() < 0.05, 10, "the vehicle to stop")
            await _wait(lambda: link.snapshot().flight_mode == "HOLD" and link.snapshot().mission_item == 0, 3,
                        "HOLD at item 0")
            assert link.snapshot().armed and link.snapshot().in_air and v.copter.pos_m[0] < 25.0 - 2.0
            t_b = v.t_sim_s
            link.state.items_reached.clear()
            await link.start()
            await _wait(lambda: v.runner.landed, 40, "B to end with its landing")
            reached = sorted({i for t, k, i in v.events if k == "reached" and t >= t_b})
            assert reached == list(range(len(items_b)))
            assert math.hypot(v.copter.pos_m[0] - end_b[0], v.copter.pos_m[1] - end_b[1]) < 1.5
            await assert_disarmed_on_ground(link, v)

            # returning home, a new upload arrives: the return goes on to a landing at home
            await link.upload(items_a)
            await link.start()
            await _wait(lambda: v.copter.pos_m[2] > 8.0, 15, "A's climb")
            await link.return_to_launch()
            await link.upload(items_b)
            await _wait(lambda: v.runner.landed, 40, "landing at home")
            assert math.hypot(*v.copter.pos_m[:2]) < 1.5
            await assert_disarmed_on_ground(link, v)
        finally:
            await link.close()
