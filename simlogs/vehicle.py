"""A simulated MAVLink multicopter built on MAVSDK's server components.

``SimVehicle`` is an autopilot as far as any ground station can tell: it sends heartbeats,
accepts mission (and geofence) uploads through ``mission_raw_server``, arms and changes flight
mode through ``action_server``, answers LAND / RETURN_TO_LAUNCH / DO_PAUSE_CONTINUE /
MISSION_START commands, and publishes position, attitude, gimbal, GPS, battery and landed state.
It flies the uploaded items with the kinematic model of ``simlogs.kinematics`` (the same
``MissionRunner`` that ``fly_waypoints`` uses), ``speedup`` times faster than real time, and
writes its true trajectory (a ``Trajectory`` .npz in ENU metres around home) for tests.

One vehicle flies any number of missions, as PX4 does: on touch-down it disarms and holds; a new
upload replaces the mission and its progress (in the air it holds, or goes on returning or
landing); a start arms it again and flies from item 0 (a mission that has ended and landed starts
again from item 0 without an upload). Mission progress (MISSION_CURRENT, MISSION_ITEM_REACHED) and
a heartbeat on every change of armed state or mode are sent by the vehicle itself.

Mission items understood: NAV_TAKEOFF, NAV_WAYPOINT (param1 hold, param2 acceptance radius,
param4 yaw), NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND, DO_CHANGE_SPEED,
DO_MOUNT_CONTROL, DO_GIMBAL_MANAGER_PITCHYAW, IMAGE_START_CAPTURE / IMAGE_STOP_CAPTURE,
VIDEO_START_CAPTURE / VIDEO_STOP_CAPTURE, DO_SET_CAM_TRIGG_DIST; others are skipped with a
status text.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from simlogs.kinematics import MissionRunner, Multicopter, Step, TrajectoryRecorder, VehicleDynamics, Wind
from uvrsab_gcs.geo import LocalFrame
from uvrsab_gcs.link.mavlink_adapter import (destroy_plugin, px4_custom_mode, px4_mode_name, quiet_mavsdk, send_now,
                                             set_mav_type, set_mavsdk_timeout)
from uvrsab_gcs.rotations import euler_deg_to_quat

from uvrsab_gcs.link.mavlink_adapter import mav

# MAV_CMD numbers (pymavlink's)
NAV_WAYPOINT, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH = (mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_LOITER_TIME,
                                                       mav.MAV_CMD_NAV_RETURN_TO_LAUNCH)
NAV_LAND, NAV_TAKEOFF = mav.MAV_CMD_NAV_LAND, mav.MAV_CMD_NAV_TAKEOFF
DO_CHANGE_SPEED, DO_MOUNT_CONTROL = mav.MAV_CMD_DO_CHANGE_SPEED, mav.MAV_CMD_DO_MOUNT_CONTROL
DO_SET_CAM_TRIGG_DIST = mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST
DO_GIMBAL_MANAGER_PITCHYAW = mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW
DO_PAUSE_CONTINUE, MISSION_START = mav.MAV_CMD_DO_PAUSE_CONTINUE, mav.MAV_CMD_MISSION_START
DO_SET_MODE, COMPONENT_ARM_DISARM = mav.MAV_CMD_DO_SET_MODE, mav.MAV_CMD_COMPONENT_ARM_DISARM
IMAGE_START_CAPTURE, IMAGE_STOP_CAPTURE = mav.MAV_CMD_IMAGE_START_CAPTURE, mav.MAV_CMD_IMAGE_STOP_CAPTURE
VIDEO_START_CAPTURE, VIDEO_STOP_CAPTURE = mav.MAV_CMD_VIDEO_START_CAPTURE, mav.MAV_CMD_VIDEO_STOP_CAPTURE
# completed at once without a word: camera mode, yaw condition, VTOL transition (a multicopter has none)
INSTANT_SKIP = (mav.MAV_CMD_SET_CAMERA_MODE, mav.MAV_CMD_CONDITION_YAW, mav.MAV_CMD_DO_VTOL_TRANSITION)
# MAV_FRAME: altitude relative to home vs above mean sea level
FRAMES_RELATIVE = (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                   mav.MAV_FRAME_GLOBAL_TERRAIN_ALT, mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)
FRAMES_AMSL = (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT)
MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED = mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_DENIED
MAV_RESULT_UNSUPPORTED = mav.MAV_RESULT_UNSUPPORTED
PHYSICS_DT_S = 0.05
MAV_TYPE_QUADROTOR = mav.MAV_TYPE_QUADROTOR
# the flight modes (PX4 names) a DO_SET_MODE can ask for, as the simulated vehicle flies them
SET_MODES = {"TAKEOFF": "TAKEOFF", "HOLD": "HOLD", "MISSION": "MISSION", "RETURN_TO_LAUNCH": "RETURN_TO_LAUNCH",
             "LAND": "LAND", "ALTCTL": "HOLD", "POSCTL": "HOLD"}


@dataclass
class NoiseModel:
    """White Gaussian noise on published positions: GPS (horizontal) and barometer (altitude)."""

    gps_noise_m: float = 0.3
    baro_noise_m: float = 0.15
    seed: int = 0


def steps_from_items(items: list, frame: LocalFrame) -> tuple[list[Step], list[str]]:
    """Mission items (MISSION_ITEM_INT fields, as objects or dicts) to kinematic ``Step`` s, one
    per item so that a step's index is the item's seq; plus warnings for items it skips."""
    steps, warnings = [], []

    def g(it, k):
        return it[k] if isinstance(it, dict) else getattr(it, k)

    for i, it in enumerate(items):
        cmd, fr = int(g(it, "command")), int(g(it, "frame"))
        p1, p2, p3, p4 = (float(g(it, k)) for k in ("param1", "param2", "param3", "param4"))
        x, y, z = int(g(it, "x")), int(g(it, "y")), float(g(it, "z"))

        def position():
            up = z - frame.alt0_m if fr in FRAMES_AMSL else z
            if x == 0 and y == 0:
                return None
            e, n, _ = frame.to_enu(x * 1e-7, y * 1e-7, frame.alt0_m)
            return float(e), float(n), float(up)

        if cmd in (NAV_WAYPOINT, NAV_LOITER_TIME):
            pos = position()
            if pos is None:
                warnings.append(f"item {i}: waypoint without a position skipped")
                steps.append(Step("speed", i, value=None))
                continue
            hold = max(0.0, p1)
            radius = p2 if cmd == NAV_WAYPOINT and p2 > 0 else None
            yaw = None if math.isnan(p4) or cmd == NAV_LOITER_TIME else p4
            steps.append(Step("goto", i, position_m=pos, yaw_deg=yaw, acceptance_radius_m=radius, hold_s=hold))
        elif cmd == NAV_TAKEOFF:
            up = z - frame.alt0_m if fr in FRAMES_AMSL else z
            steps.append(Step("takeoff", i, position_m=(0.0, 0.0, up)))
        elif cmd == NAV_RETURN_TO_LAUNCH:
            steps.append(Step("rtl", i))
        elif cmd == NAV_LAND:
            steps.append(Step("land", i, position_m=position()))
        elif cmd == DO_CHANGE_SPEED:
            steps.append(Step("speed", i, value=p2 if p2 > 0 else None))
        elif cmd == DO_MOUNT_CONTROL:
            steps.append(Step("gimbal", i, value=p1, value2=p3))
        elif cmd == DO_GIMBAL_MANAGER_PITCHYAW:
            steps.append(Step("gimbal", i, value=None if math.isnan(p1) else p1, value2=None if math.isnan(p2) else p2))
        elif cmd == IMAGE_START_CAPTURE:
            steps.append(Step("photo", i))
        elif cmd == IMAGE_STOP_CAPTURE:
            steps.append(Step("trigger_distance", i, value=0.0))
        elif cmd == VIDEO_START_CAPTURE:
            steps.append(Step("video_start", i))
        elif cmd == VIDEO_STOP_CAPTURE:
            steps.append(Step("video_stop", i))
        elif cmd == DO_SET_CAM_TRIGG_DIST:
            steps.append(Step("trigger_distance", i, value=p1))
        else:
            if cmd not in INSTANT_SKIP:
                warnings.append(f"item {i}: command {cmd} not simulated, skipped")
            steps.append(Step("speed", i, value=None))  # a no-op that completes at once
    return steps, warnings


class SimVehicle:
    """A MAVLink multicopter on ``url`` (a MAVSDK connection URL, e.g. ``udpout://127.0.0.1:14540``
    to reach a ground station listening on ``udpin://0.0.0.0:14540``)."""

    def __init__(self, url: str, home=(26.51230, 80.23290, 126.0), speedup: float = 1.0,
                 noise: NoiseModel | None = None, truth_path: str | Path | None = None,
                 dynamics: VehicleDynamics | None = None, rate_hz: float = 20.0,
                 endurance_s: float = 1500.0, battery_cells: int = 4, transfer_timeout_s: float | None = None,
                 wind: Wind | None = None):
        self.url = url
        self.home = tuple(float(v) for v in home)
        self.frame = LocalFrame(*self.home)
        self.speedup = float(speedup)
        self.noise = noise or NoiseModel()
        self.truth_path = Path(truth_path) if truth_path else None
        self.dyn = dynamics or VehicleDynamics()
        self.rate_hz = rate_hz
        self.endurance_s = endurance_s
        self.cells = battery_cells
        self.transfer_timeout_s = transfer_timeout_s
        self.battery_frac = 1.0
        self.copter = Multicopter(self.dyn, wind=wind)  # in wind it publishes (and records) the pushed path
        self.runner = MissionRunner([], self.copter)
        self.runner.paused = True
        self.items: list = []
        self.fence: list = []
        self.armed = False
        self.mode = None
        self.t_sim_s = 0.0
        self.truth = TrajectoryRecorder()
        self.events: list = []
        self._completed = 0
        self._photo_index = 0
        self._video_on = False
        self._stop = asyncio.Event()
        self._rng = np.random.default_rng(self.noise.seed)
        self._t0_wall = time.time()
        self._status_queue: list[tuple[int, str]] = []
        self.sent_counts: dict[str, int] = {}

    # -- lifecycle -----------------------------------------------------------------------------

    def stop(self) -> None:
        """Ask ``run()`` to finish (it writes the truth file)."""
        self._stop.set()

    async def run(self) -> None:
        """Serve until ``stop()``."""
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
        from mavsdk.asyncio.plugins.mavlink_direct_server import MavlinkDirectServerAsync
        from mavsdk.asyncio.plugins.mission_raw_server import MissionRawServerAsync
        from mavsdk.asyncio.plugins.param_server import ParamServerAsync
        from mavsdk.asyncio.plugins.telemetry_server import TelemetryServerAsync

        quiet_mavsdk()
        config = Configuration.create_with_component_type(ComponentType.AUTOPILOT)
        set_mav_type(config, MAV_TYPE_QUADROTOR)
        self._mavsdk = Mavsdk(config)
        if self.transfer_timeout_s is not None:
            set_mavsdk_timeout(self._mavsdk, self.transfer_timeout_s)
        await self._mavsdk.add_any_connection(self.url)
        sc = await self._mavsdk.server_component()
        self.mission_server = MissionRawServerAsync(sc)
        self.telemetry = TelemetryServerAsync(sc)
        self._server_component = sc
        self.direct = MavlinkDirectServerAsync(sc)
        self.params = ParamServerAsync(sc)
        for name, value in (("MPC_XY_CRUISE", self.dyn.cruise_speed_m_s), ("MPC_XY_VEL_MAX", self.dyn.max_speed_m_s),
                            ("NAV_ACC_RAD", self.dyn.acceptance_radius_m), ("RTL_RETURN_ALT", self.dyn.rtl_alt_m),
                            ("SIM_SPEEDUP", self.speedup)):
            try:
                await self.params.provide_param_float(name, float(value))
            except Exception:
                pass
        self._set_heartbeat_state()  # READY, disarmed
        tasks = [asyncio.create_task(c) for c in (
            self._serve_missions(), self._serve_current(),
            self._serve_command(COMPONENT_ARM_DISARM), self._serve_command(DO_SET_MODE),
            self._serve_command(NAV_LAND), self._serve_command(NAV_RETURN_TO_LAUNCH),
            self._serve_command(DO_PAUSE_CONTINUE), self._serve_command(MISSION_START),
            self._serve_command(NAV_TAKEOFF),
        )]
        try:
            await self._loop()
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            self.write_truth()
            logging.getLogger("uvrsab.sim").info("sim vehicle sent %s", json.dumps(self.sent_counts))
            for p in (self.mission_server, self.telemetry, self.direct, self.params):
                destroy_plugin(p)
            self._mavsdk.destroy()

    def write_truth(self) -> Path | None:
        """Write the true trajectory so far (atomic); its path, or None when not asked for."""
        if self.truth_path is None or not self.truth.rows:
            return None
        frame = {"home": {"lat": self.home[0], "lon": self.home[1], "alt_amsl_m": self.home[2]},
                 "enu_origin": "home", "speedup": self.speedup}
        return self.truth.trajectory(self.events, frame=frame).save(self.truth_path)

    # -- ground station requests ---------------------------------------------------------------

    async def _serve_missions(self):
        from mavsdk.plugins.mission_raw_server import MissionRawServerResult

        async for result, plan in self.mission_server.subscribe_incoming_mission():
            if result != MissionRawServerResult.SUCCESS:  # an upload that broke off: keep the old mission
                self.status(4, f"mission upload failed ({MissionRawServerResult(result).name})")
                continue
            items = list(plan.mission_items)
            if items and all(int(i.mission_type) == 1 for i in items):
                self.fence = items  # a geofence: kept, not flown
                continue
            if items and any(int(i.mission_type) != 0 for i in items):
                continue  # rally points
            self.items = items
            steps, warnings = steps_from_items(items, self.frame)
            self._load_steps(steps)
            if self._mode_is("MISSION"):  # the old mission is gone: hold until the new one is started
                self.runner.pause()
                self.mode = self._flight_mode("HOLD")
                self._set_heartbeat_state()
            elif not self.runner.landed and self._mode_is("RETURN_TO_LAUNCH"):
                self.runner.return_to_launch()  # a return or a landing goes on with the new runner
            elif not self.runner.landed and self._mode_is("LAND"):
                self.runner.land()
            for w in warnings:
                self.status(4, w)
            self.status(6, f"mission received: {len(items)} items")

    def _load_steps(self, steps: list[Step]) -> None:
        """A fresh runner over ``steps`` at item 0, paused, on the ground or in the air as the
        vehicle is now; mission progress starts again from item 0."""
        flying = not self.runner.landed
        self.runner = MissionRunner(steps, self.copter, home_m=(0.0, 0.0, 0.0))
        self.runner.paused = True
        self.runner.landed = not flying
        self._completed = 0
        self._send_mission_current()

    @staticmethod
    def _flight_mode(name: str):
        from mavsdk.plugins.action_server import FlightMode

        return getattr(FlightMode, name)

    def _mode_is(self, name: str) -> bool:
        return self.mode is not None and self.mode == self._flight_mode(name)

    async def _serve_current(self):
        # MISSION_SET_CURRENT from the ground station, read directly: mission_raw_server's
        # current-item callback also fires for our own set_current_item_complete() calls,
        # late, and following those would send the vehicle back to items it has flown
        async for msg in self.direct.subscribe_message("MISSION_SET_CURRENT"):
            seq = int(json.loads(msg.fields_json).get("seq", -1))
            if seq != self.runner.index and 0 <= seq < len(self.runner.steps):
                self.runner.set_current(seq)
                self._completed = seq

    def _set_heartbeat_state(self) -> None:
        """Put armed state and flight mode into the heartbeat MAVSDK sends for us.

        The heartbeat's base and custom mode are only reachable through ``action_server``, but
        a live ``action_server`` also answers DO_SET_MODE itself and refuses HOLD (MAVSDK's
        ActionServerImpl allows only a few modes). So the vehicle answers the commands itself
        and creates an ``action_server`` just long enough to set the two fields."""
        from mavsdk.plugins.action_server import ActionServer, FlightMode

        mode = self.mode if self.mode is not None else FlightMode.READY
        a = ActionServer(self._server_component)
        try:
            a.set_armed_state(self.armed)
            a.set_flight_mode(mode)
        finally:
            a.destroy()
        # and one heartbeat now, the same as MAVSDK's next one: MAVSDK beats at 1 Hz, and a
        # ground station must not see "armed" for up to a second after the touch-down
        self._send("HEARTBEAT", {"type": MAV_TYPE_QUADROTOR, "autopilot": mav.MAV_AUTOPILOT_GENERIC,
                                 "mavlink_version": 3, "system_status": 0,
                                 "base_mode": mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                                 | (mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0),
                                 "custom_mode": px4_custom_mode(mode.name)})

    def _apply_mode(self, mode) -> None:
        from mavsdk.plugins.action_server import FlightMode

        self.mode = mode
        if mode == FlightMode.MISSION:
            if self.armed and self.runner.steps:
                if self.runner.landed and self.runner.finished:
                    # like PX4: a mission that has ended (or was cut short by RTL/land) and
                    # landed starts again from item 0
                    self._load_steps(self.runner.steps)
                elif self.runner.finished and self.runner.index >= len(self.runner.steps):
                    self.status(4, "mission already complete")
                self.runner.resume()
                self.status(6, f"mission: flying item {self.runner.index}")
        elif mode == FlightMode.HOLD:
            self.runner.pause()
            self.status(6, "holding position")
        elif mode == FlightMode.RETURN_TO_LAUNCH:
            self.runner.return_to_launch()
            self.status(6, "returning to launch")
        elif mode == FlightMode.LAND:
            self.runner.land()
            self.status(6, "landing")
        elif mode == FlightMode.TAKEOFF and self.armed:
            self.runner.pause()
            self.runner.landed = False
            c = self.copter
            c.set_target((c.pos_m[0], c.pos_m[1], self.dyn.takeoff_alt_m), yaw_deg=c.yaw_deg)

    async def _serve_command(self, command: int):
        async for msg in self.direct.subscribe_command(command):
            f = json.loads(msg.fields_json)
            result = self._handle_command(command, f)
            await self._ack(msg, command, result)
            if result == MAV_RESULT_ACCEPTED:
                self._set_heartbeat_state()

    def _handle_command(self, command: int, f: dict) -> int:
        """Act on one COMMAND_LONG/INT; the MAV_RESULT to answer with."""
        from mavsdk.plugins.action_server import FlightMode

        p = [float(f.get(f"param{i}") or 0.0) for i in range(1, 8)]
        if command == COMPONENT_ARM_DISARM:
            if p[0] >= 1:
                self.armed = True
            elif self.runner.landed or p[1] == 21196:  # disarm on the ground, or forced
                self.armed = False
            else:
                return MAV_RESULT_DENIED
        elif command == DO_SET_MODE:
            if not int(p[0]) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:  # only PX4-style custom modes
                return MAV_RESULT_UNSUPPORTED
            name = SET_MODES.get(px4_mode_name(int(p[1]), int(p[2])))
            if name is None:
                return MAV_RESULT_UNSUPPORTED
            mode = getattr(FlightMode, name)
            if mode in (FlightMode.MISSION, FlightMode.TAKEOFF) and not self.armed:
                return MAV_RESULT_DENIED
            # a start (MISSION, TAKEOFF) acts even in the same mode: after a new upload or a
            # landing the runner waits for it; another mode only acts when it changes
            if mode != self.mode or mode in (FlightMode.MISSION, FlightMode.TAKEOFF):
                self._apply_mode(mode)
        elif command == NAV_LAND:
            self._apply_mode(FlightMode.LAND)
        elif command == NAV_RETURN_TO_LAUNCH:
            self._apply_mode(FlightMode.RETURN_TO_LAUNCH)
        elif command == DO_PAUSE_CONTINUE:
            self._apply_mode(FlightMode.MISSION if p[0] >= 1 else FlightMode.HOLD)
        elif command in (MISSION_START, NAV_TAKEOFF):
            if not self.armed:
                return MAV_RESULT_DENIED
            self._apply_mode(FlightMode.MISSION if command == MISSION_START else FlightMode.TAKEOFF)
        return MAV_RESULT_ACCEPTED

    async def _ack(self, msg, command: int, result: int) -> None:
        from mavsdk.plugins.mavlink_direct_server import MavlinkMessage

        fields = {"command": command, "result": result, "progress": 255, "result_param2": 0,
                  "target_system": msg.system_id, "target_component": msg.component_id}
        await self.direct.send_message(MavlinkMessage("COMMAND_ACK", 0, 0, msg.system_id, msg.component_id,
                                                      json.dumps(fields)))

    def status(self, severity: int, text: str) -> None:
        self._status_queue.append((severity, text[:50]))

    # -- simulation ---------------------------------------------------------------------------

    async def _loop(self) -> None:
        period = 1.0 / self.rate_hz
        last = time.monotonic()
        tick = 0
        while not self._stop.is_set():
            try:
                await asyncio.wait_for(self._stop.wait(), period)
                break
            except asyncio.TimeoutError:
                pass
            now = time.monotonic()
            sim_dt = min(now - last, 1.0) * self.speedup
            last = now
            n = max(1, math.ceil(sim_dt / PHYSICS_DT_S - 1e-9))
            h = sim_dt / n
            for _ in range(n):
                before = len(self.runner.events)
                self.t_sim_s += h
                self.runner.step(h, self.t_sim_s)
                self.truth.sample(self.t_sim_s, self.copter)
                new = self.runner.events[before:]
                if new:
                    await self._on_events(new)
            await self._sync_mission_progress()
            self._drain_battery(sim_dt)
            await self._publish(tick)
            tick += 1

    async def _on_events(self, events) -> None:
        reached = False
        for t, kind, item in events:
            self.events.append((t, kind, item))
            if kind == "reached":
                reached = True
            elif kind == "photo":
                await self._send_image_captured()
            elif kind in ("video_start", "video_stop"):
                self._video_on = kind == "video_start"
                await self._send_capture_status()
            elif kind == "landed":
                # auto-disarm on touch-down (PX4's COM_DISARM_LAND, here at once) and wait in
                # HOLD, so that the next start arms and flies from the ground again
                self.status(6, "landed, disarmed")
                self._publish_position()  # the ground position goes out before the news of landing
                self.armed = False
                self.mode = self._flight_mode("HOLD")
                self.runner.paused = True
                self._set_heartbeat_state()
                await self._publish_landed_state()
                self.write_truth()
        if reached:  # the position inside the acceptance radius goes out at once
            self._publish_position()

    async def _sync_mission_progress(self) -> None:
        # MISSION_ITEM_REACHED and MISSION_CURRENT sent by the vehicle itself: mission_raw_server's
        # set_current_item_complete() cannot go back to item 0 for a mission flown again
        target = min(self.runner.index, len(self.runner.steps))
        while self._completed < target:
            self._send("MISSION_ITEM_REACHED", {"seq": self._completed})
            self._completed += 1
            self._send_mission_current()

    def _send_mission_current(self) -> None:
        """MISSION_CURRENT: the item flown to, the item count when the mission is over."""
        n = len(self.runner.steps)
        if n == 0:
            return
        seq = min(self._completed, n)
        r = self.runner
        # MISSION_STATE: 2 not started, 3 active, 4 paused, 5 complete
        state = 5 if seq >= n else 2 if r.landed and seq == 0 else 4 if r.paused else 3
        self._send("MISSION_CURRENT", {"seq": seq, "total": n, "mission_state": state,
                                       "mission_mode": 1 if self._mode_is("MISSION") else 0,
                                       "mission_id": 0, "fence_id": 0, "rally_points_id": 0})

    def _drain_battery(self, sim_dt_s: float) -> None:
        if self.runner.landed:
            return
        load = 1.0 + 0.03 * self.copter.speed()
        self.battery_frac = max(0.0, self.battery_frac - sim_dt_s * load / self.endurance_s)

    def _noisy_position(self):
        c = self.copter
        e, n, up = (float(x) for x in c.true_position_m())
        if self.noise.gps_noise_m > 0:
            e += self._rng.normal(0, self.noise.gps_noise_m)
            n += self._rng.normal(0, self.noise.gps_noise_m)
        if self.noise.baro_noise_m > 0:
            up += self._rng.normal(0, self.noise.baro_noise_m)
        lat, lon, _ = self.frame.to_wgs84(e, n, 0.0)
        return float(lat), float(lon), float(up)

    def _send(self, name: str, fields: dict) -> None:
        """Send one message now (MavlinkDirectServer queues it without waiting)."""
        send_now(self.direct, name, json.dumps(fields))
        self.sent_counts[name] = self.sent_counts.get(name, 0) + 1

    def _publish_position(self) -> None:
        # GLOBAL_POSITION_INT sent directly: telemetry_server's publish_position goes out at its
        # own rate, so a position published between two of its sends can be lost
        lat, lon, up = self._noisy_position()
        v = self.copter.vel_m_s + (self.copter.push_vel_m_s if self.copter.wind is not None else 0.0)
        self._send("GLOBAL_POSITION_INT", {
            "time_boot_ms": self._boot_ms(), "lat": int(round(lat * 1e7)), "lon": int(round(lon * 1e7)),
            "alt": int(round((self.home[2] + up) * 1000)), "relative_alt": int(round(up * 1000)),
            "vx": int(round(v[1] * 100)), "vy": int(round(v[0] * 100)), "vz": int(round(-v[2] * 100)),
            "hdg": int(round((self.copter.yaw_deg % 360.0) * 100)) % 36000})

    async def _publish(self, tick: int) -> None:
        from mavsdk.plugins import telemetry_server as ts

        c = self.copter
        self._publish_position()
        roll, pitch, yaw = c.attitude_deg()
        self._send("ATTITUDE", {"time_boot_ms": self._boot_ms(), "roll": math.radians(roll),
                                "pitch": math.radians(pitch), "yaw": math.radians(yaw), "rollspeed": 0.0,
                                "pitchspeed": 0.0, "yawspeed": 0.0})
        q = euler_deg_to_quat(0.0, c.gimbal_pitch_deg, c.gimbal_yaw_deg)
        self._send("GIMBAL_DEVICE_ATTITUDE_STATUS", {
            "time_boot_ms": self._boot_ms(), "q": q, "flags": 0, "angular_velocity_x": 0.0,
            "angular_velocity_y": 0.0, "angular_velocity_z": 0.0, "failure_flags": 0})
        while self._status_queue:
            sev, text = self._status_queue.pop(0)
            await self.telemetry.publish_status_text(ts.StatusText(ts.StatusTextType(7 - sev), text))
        if tick % max(1, int(self.rate_hz)) == 0:  # streamed at 1 Hz, as the protocol asks
            self._send_mission_current()
        if tick % max(1, int(self.rate_hz // 4)) == 0:
            volts = self.cells * (3.5 + 0.7 * self.battery_frac)
            bat = ts.Battery(volts, self.battery_frac)
            await self.telemetry.publish_sys_status(bat, True, True, True, True, True)
            await self.telemetry.publish_battery(bat)
            lat, lon, up = self._noisy_position()
            await self.telemetry.publish_raw_gps(
                ts.RawGps(timestamp_us=int(time.time() * 1e6), latitude_deg=lat, longitude_deg=lon,
                          absolute_altitude_m=self.home[2] + up, hdop=0.8, vdop=1.1, velocity_m_s=c.speed(),
                          cog_deg=float(c.yaw_deg % 360), altitude_ellipsoid_m=self.home[2] + up,
                          horizontal_uncertainty_m=max(0.1, self.noise.gps_noise_m),
                          vertical_uncertainty_m=max(0.1, self.noise.baro_noise_m), velocity_uncertainty_m_s=0.2,
                          heading_uncertainty_deg=5.0, yaw_deg=0.0),
                ts.GpsInfo(12, ts.FixType.FIX_3D))
            await self._publish_landed_state()
            # HOME_POSITION directly: MAVSDK's publish_home leaves its altitude at 0
            self._send("HOME_POSITION", {
                "latitude": int(round(self.home[0] * 1e7)), "longitude": int(round(self.home[1] * 1e7)),
                "altitude": int(round(self.home[2] * 1000)), "x": 0.0, "y": 0.0, "z": 0.0, "q": [1.0, 0.0, 0.0, 0.0],
                "approach_x": 0.0, "approach_y": 0.0, "approach_z": 0.0, "time_usec": int(time.time() * 1e6)})

    async def _publish_landed_state(self) -> None:
        from mavsdk.plugins import telemetry_server as ts

        landed = ts.LandedState.ON_GROUND if self.runner.landed else ts.LandedState.IN_AIR
        await self.telemetry.publish_extended_sys_state(ts.VtolState.MC, landed)

    def _boot_ms(self) -> int:
        return int((time.time() - self._t0_wall) * 1000) & 0xFFFFFFFF

    async def _send_image_captured(self) -> None:
        lat, lon, up = self._noisy_position()
        c = self.copter
        q = euler_deg_to_quat(0.0, c.gimbal_pitch_deg, c.yaw_deg + c.gimbal_yaw_deg)
        self._send("CAMERA_IMAGE_CAPTURED", {
            "time_boot_ms": self._boot_ms(), "time_utc": int(time.time() * 1e6), "camera_id": 0,
            "lat": int(round(lat * 1e7)), "lon": int(round(lon * 1e7)), "alt": int(round((self.home[2] + up) * 1000)),
            "relative_alt": int(round(up * 1000)), "q": q, "image_index": self._photo_index, "capture_result": 1,
            "file_url": ""})
        self._photo_index += 1

    async def _send_capture_status(self) -> None:
        self._send("CAMERA_CAPTURE_STATUS", {
            "time_boot_ms": self._boot_ms(), "image_status": 0, "video_status": 1 if self._video_on else 0,
            "image_interval": 0.0, "recording_time_ms": 0, "available_capacity": 1000.0,
            "image_count": self._photo_index, "camera_device_id": 0})


def start_sim_vehicle_process(url: str, home=(26.51230, 80.23290, 126.0), speedup: float = 1.0,
                              truth_path: str | Path | None = None, gps_noise_m: float = 0.3,
                              baro_noise_m: float = 0.15, log_path: str | Path | None = None) -> subprocess.Popen:
    """Start ``uvrsab sim vehicle`` as a child process; stop it with ``.terminate()`` (it then
    writes ``truth_path``) and ``.wait()``."""
    cmd = [sys.executable, "-m", "uvrsab_gcs.cli", "sim", "vehicle", "--connect", url,
           "--home", ",".join(repr(float(v)) for v in home), "--speedup", repr(float(speedup)),
           "--gps-noise-m", repr(float(gps_noise_m)), "--baro-noise-m", repr(float(baro_noise_m))]
    if truth_path is not None:
        cmd += ["--truth", str(truth_path)]
    out = open(log_path, "ab") if log_path else subprocess.DEVNULL
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    try:
        return subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT if log_path else subprocess.DEVNULL,
                                env=env)
    finally:
        if log_path:
            out.close()


def run_vehicle_forever(vehicle: SimVehicle) -> None:
    """Run ``vehicle`` until SIGINT/SIGTERM (what ``uvrsab sim vehicle`` does)."""

    async def main():
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, vehicle.stop)
            except (NotImplementedError, RuntimeError):
                pass
        await vehicle.run()

    asyncio.run(main())
