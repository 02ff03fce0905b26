"""The Fly screen against the built-in simulated vehicle (real MAVLink over loopback UDP):
connect, upload with progress and verification, start (confirmed), follow to the end, .tlog
written; and following a replayed recorded log."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from missions.export import mavlink_items
from uvrsab_gcs.link.state import read_tlog_positions
from uvrsab_gcs.tui import build_app
from uvrsab_gcs.tui.config import load_config
from uvrsab_gcs.tui.sim import free_udp_port, start_sim, stop_sim
from tui_helpers import connect_and_upload, text, wait_for

pytestmark = pytest.mark.slow
SIZE = (80, 24)
SPEEDUP = 20.0
DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


@pytest.fixture(autouse=True)
def _config_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("UVRSAB_CONFIG_DIR", str(tmp_path / "config"))
    monkeypatch.chdir(tmp_path)


async def test_connect_upload_start_and_follow_to_the_end(tmp_path):
    proc, url = start_sim(SPEEDUP)
    try:
        app = build_app(demo=True, url=url, sim_url=url, sim_process=proc, tlog_dir=tmp_path / "flights")
        app.session.mode = "in-between"
        async with app.run_test(size=SIZE) as pilot:
            await wait_for(pilot, lambda: app.session.mission is not None, 20, "the plan")
            mission = app.session.mission
            assert mission.mode == "in-between" and not mission.violations
            await pilot.press("f4")
            await pilot.pause()
            fly = app.screen
            assert type(fly).__name__ == "FlyScreen"
            assert fly.query_one("#fly-url").value == url  # the simulated vehicle's URL is filled in
            await pilot.press("s")  # start before connecting: refused with the reason
            await pilot.pause()
            assert "not connected" in text(fly, "#fly-message")
            await pilot.press("c")
            await wait_for(pilot, lambda: fly.link is not None, 30, "the connection")
            await wait_for(pilot, lambda: "ready to fly" in text(fly, "#fly-status"), 30, "health")
            assert fly.tlog_path is not None and str(fly.tlog_path) in text(fly, "#fly-record")
            await pilot.press("u")
            await wait_for(pilot, lambda: fly.uploaded is not None, 30, "the upload")
            n_items = len(mavlink_items(mission))
            assert f"uploaded and verified: {n_items} mission items" in text(fly, "#fly-message")
            bar = fly.query_one("#fly-progress")
            assert bar.percentage == pytest.approx(1.0)
            await pilot.press("s")
            await pilot.pause()
            assert type(app.screen).__name__ == "Confirm"
            await pilot.press("n")  # declined: nothing is sent
            await pilot.pause()
            assert "cancelled" in text(fly, "#fly-message") and not fly.flying
            await pilot.press("s")
            await pilot.pause()
            await pilot.press("y")
            await wait_for(pilot, lambda: fly.flying, 10, "the start")
            await wait_for(pilot, lambda: fly.last_snapshot.mission_item >= 4, 30, "item 4")
            await pilot.press("p", "y")  # hold: the vehicle stops where it is
            await wait_for(pilot, lambda: "HOLD" in text(fly, "#fly-hud"), 10, "the hold")
            held_at = fly.last_snapshot.mission_item
            await pilot.pause(1.0)  # 1 s at 20x is 20 simulated seconds
            assert fly.last_snapshot.mission_item == held_at
            await pilot.press("p", "y")  # resume
            await wait_for(pilot, lambda: "MISSION" in text(fly, "#fly-hud"), 10, "the resume")
            await wait_for(pilot, lambda: fly.mission_done, 120, "the end of the mission")
            assert bar.total == n_items and bar.progress == n_items
            assert f"item {n_items} of {n_items}" in text(fly, "#fly-hud")
            tlog = fly.recorded_path
            assert tlog is not None and tlog.exists() and tlog.suffix == ".tlog"
            assert str(tlog) in text(fly, "#fly-record")
            track = list(fly.track)
    finally:
        stop_sim(proc)
    # the recording holds the flight: it climbed to the planned rows and came back down
    positions = read_tlog_positions(tlog)
    assert len(positions) > 50
    top_planned_m = max(w.alt_rel_m for w in mission.waypoints)
    assert max(p["alt_rel_m"] for p in positions) == pytest.approx(top_planned_m, abs=1.5)
    assert positions[-1]["alt_rel_m"] < 1.0
    # the track drawn on the map (site ENU metres) runs along the planned rows inside the gap
    rows = [w for w in mission.waypoints if w.segment in ("gap", "approach")]
    gap_e = rows[0].east_m
    lo_n, hi_n = min(w.north_m for w in rows), max(w.north_m for w in rows)
    inside = [(e, n) for e, n in track if lo_n + 3 < n < hi_n - 3]
    assert len(track) > 20 and len(inside) > 5
    # the gap is 3 m wide: the (GPS-noisy, 0.3 m sigma) track stays between the two facades
    assert max(abs(e - gap_e) for e, _ in inside) < 1.5


@pytest.mark.realdata
async def test_follow_a_replayed_real_log(tmp_path):
    log = DATA / "telemetry" / "ardupilot" / "vtol.tlog"
    if not log.exists():
        pytest.skip(f"real data not found: {log} (../shared/data is absent)")
    recorded = read_tlog_positions(log)
    lats = [p["lat"] for p in recorded if p["lat"] != 0]
    lons = [p["lon"] for p in recorded if p["lon"] != 0]
    port = free_udp_port()
    app = build_app(demo=True, start_screen="fly", url=f"udpin://127.0.0.1:{port}", tlog_dir=tmp_path / "flights")
    replay = None
    try:
        async with app.run_test(size=SIZE) as pilot:
            fly = app.screen
            await pilot.press("c")
            replay = subprocess.Popen([sys.executable, "-m", "uvrsab_gcs.cli", "sim", "replay", str(log),
                                       "--connect", f"udpout://127.0.0.1:{port}", "--speed", "20"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            await wait_for(pilot, lambda: fly.link is not None, 40, "the replayed vehicle")
            await wait_for(pilot, lambda: len(fly.track) > 20, 60, "the replayed track")
            snap = fly.last_snapshot
            assert min(lats) - 1e-4 <= snap.lat <= max(lats) + 1e-4
            assert min(lons) - 1e-4 <= snap.lon <= max(lons) + 1e-4
            # the log is far from the demo site: the map shows the track on its own
            assert fly.track_frame is not None
            assert "far from the site" in text(fly, "#fly-message")
            assert not math.isnan(snap.alt_rel_m)
            assert "alt " in text(fly, "#fly-hud") and "alt —" not in text(fly, "#fly-hud")
    finally:
        if replay is not None:
            replay.terminate()
            replay.wait(10)


async def test_connection_errors_are_shown_and_the_url_is_remembered(tmp_path):
    port = free_udp_port()  # nothing sends to it
    app = build_app(demo=True, start_screen="fly")
    app.connect_timeout_s = 1.0
    async with app.run_test(size=SIZE) as pilot:
        fly = app.screen
        url_input = fly.query_one("#fly-url")
        url_input.value = "udp:/nowhere"
        await pilot.press("c")
        await wait_for(pilot, lambda: "not one of" in text(fly, "#fly-message"), 10, "the bad-URL error")
        assert fly.query_one("#fly-message").has_class("error") and fly.link is None
        assert load_config().get("url") is None  # a URL that is not one is not remembered
        url_input.value = f"udpin://127.0.0.1:{port}"
        await pilot.press("c")
        await wait_for(pilot, lambda: "no autopilot answered" in text(fly, "#fly-message"), 20, "the timeout")
        assert "not connected" in text(fly, "#fly-status")
    again = build_app(demo=True, start_screen="fly")
    async with again.run_test(size=SIZE) as pilot:
        await pilot.pause()
        assert again.screen.query_one("#fly-url").value == f"udpin://127.0.0.1:{port}"


async def test_upload_is_refused_when_the_vehicle_is_far_from_the_mission(tmp_path):
    from simlogs.vehicle import start_sim_vehicle_process

    from uvrsab_gcs.tui.sim import demo_home

    lat, lon, alt = demo_home()
    port = free_udp_port()
    proc = start_sim_vehicle_process(f"udpout://127.0.0.1:{port}", home=(lon, lat, alt), speedup=SPEEDUP)
    url = f"udpin://127.0.0.1:{port}"
    try:
        app = build_app(demo=True, url=url, sim_url=url, tlog_dir=tmp_path / "flights")
        async with app.run_test(size=SIZE) as pilot:
            fly = await connect_and_upload(pilot, app)
            await wait_for(pilot, lambda: "refusing to upload" in text(fly, "#fly-message"), 20, "the refusal")
            message = text(fly, "#fly-message")
            assert " km from the mission's first waypoint" in message and "--force" not in message
            assert fly.uploaded is None and fly.query_one("#fly-message").has_class("error")
    finally:
        stop_sim(proc)


async def test_a_return_ends_the_flight_through_the_same_policy(tmp_path):
    proc, url = start_sim(SPEEDUP)
    try:
        app = build_app(demo=True, url=url, sim_url=url, sim_process=proc, tlog_dir=tmp_path / "flights")
        async with app.run_test(size=SIZE) as pilot:
            fly = await connect_and_upload(pilot, app)
            await wait_for(pilot, lambda: fly.uploaded is not None, 30, "the upload")
            await pilot.press("s", "y")
            await wait_for(pilot, lambda: fly.flying and fly.last_progress.waypoint, 30, "the first waypoint")
            hud = text(fly, "#fly-hud")
            assert f"/{len(fly.uploaded.waypoints)} · item " in hud  # waypoints, the unit planned
            await pilot.press("t", "y")
            await wait_for(pilot, lambda: not fly.flying, 60, "the end of the flight")
            message = text(fly, "#fly-message")
            assert "flight ended: the vehicle landed at waypoint" in message and "before the end" in message
            assert not fly.query_one("#fly-message").has_class("error") and not fly.mission_done
            await wait_for(pilot, lambda: fly.recorded_path is not None, 10, "the recording")
            assert fly.recorded_path.exists() and not fly.recorded_path.with_name(
                fly.recorded_path.name + ".part").exists()
    finally:
        stop_sim(proc)
