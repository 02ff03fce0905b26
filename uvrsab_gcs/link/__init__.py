"""The MAVSDK link: connect, check health, upload and verify a mission, fly it, stream telemetry
and record the flight as a ``.tlog``.

Built on MAVSDK 4.x's native binding (``mavsdk.asyncio``). The same code drives PX4, ArduPilot and
the simulated vehicle (``simlogs.vehicle``): nothing here knows which one answers.

* Commands go through MAVSDK's ``MissionRaw`` (upload with progress, download to verify, start,
  pause) and ``Action`` (arm, return to launch, land) plugins, each with a timeout.
* Telemetry and recording come from one ``MavlinkDirect`` subscription to every message of the
  vehicle: each message (as MAVSDK's JSON) updates a ``VehicleState`` (``link.state``) and, while
  recording, is packed again with pymavlink and written to the ``.tlog``. One subscription serves
  every transport MAVSDK supports (UDP, TCP, serial); a UDP forwarder in front of MAVSDK would
  only work for UDP.
* Link loss: no message for ``link_timeout_s`` makes ``link_ok`` False; ``fly_mission`` gives up
  with a ``LinkError`` after ``link_lost_s`` and closes the recording cleanly.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import AsyncIterator, Callable

from missions.model import Mission

from ..dataset import atomic_write_json
from ..errors import UserError
from .mavlink_adapter import (RETURNING_MODES, SCHEMES, check_url, destroy_plugin, is_retryable, mav,  # noqa: F401
                              quiet_mavsdk, result_name, set_mavsdk_timeout)
from .state import (MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_SYS_STATUS_PREARM_CHECK, TelemetrySnapshot, TlogWriter,
                    VehicleState)

MAV_MISSION_TYPE_MISSION = mav.MAV_MISSION_TYPE_MISSION
MAV_MISSION_TYPE_FENCE = mav.MAV_MISSION_TYPE_FENCE


class LinkError(UserError):
    """The vehicle refused, timed out or went silent: one line for the operator, exit status 2.

    ``result`` is MAVSDK's result code name when the vehicle (or MAVSDK) answered with one."""

    def __init__(self, message: str, path=None, result: str | None = None):
        super().__init__(message, path)
        self.result = result


@dataclass
class Health:
    """Whether the vehicle may be given a mission and flown."""

    link_ok: bool
    gps_ok: bool
    home_ok: bool
    armable: bool
    battery_pct: float
    gps_fix_type: int
    satellites: int
    armed: bool
    in_air: bool
    min_battery_pct: float = 20.0

    @property
    def battery_ok(self) -> bool:
        return math.isnan(self.battery_pct) or self.battery_pct >= self.min_battery_pct

    @property
    def ok_to_fly(self) -> bool:
        return self.link_ok and self.gps_ok and self.home_ok and self.armable and self.battery_ok

    @property
    def ok_to_upload(self) -> bool:
        return self.link_ok

    def problems(self) -> list[str]:
        """What stops a flight, in words."""
        out = []
        if not self.link_ok:
            out.append("no telemetry from the vehicle")
        if not self.gps_ok:
            out.append(f"no 3D GPS fix (fix type {self.gps_fix_type}, {self.satellites} satellites)")
        if not self.home_ok:
            out.append("no home position")
        if not self.armable:
            out.append("vehicle reports it is not armable (pre-arm checks)")
        if not self.battery_ok:
            out.append(f"battery at {self.battery_pct:.0f} % (below {self.min_battery_pct:.0f} %)")
        return out

    def as_dict(self) -> dict:
        d = asdict(self)
        d["ok_to_fly"] = self.ok_to_fly
        d["problems"] = self.problems()
        return d


def health_from_state(state: VehicleState, now_s: float, link_timeout_s: float,
                      min_battery_pct: float = 20.0) -> Health:
    """``Health`` from what the messages so far say (pure)."""
    snap = state.take(now_s, link_timeout_s)
    gps_ok = snap.gps_fix_type >= 3
    if state.sensors_present & MAV_SYS_STATUS_PREARM_CHECK:  # the autopilot reports its pre-arm checks
        armable = bool(state.sensors_health & MAV_SYS_STATUS_PREARM_CHECK)
    else:
        armable = gps_ok and state.home_ok
    return Health(link_ok=snap.link_ok, gps_ok=gps_ok, home_ok=state.home_ok, armable=armable,
                  battery_pct=snap.battery_pct, gps_fix_type=snap.gps_fix_type, satellites=snap.satellites,
                  armed=snap.armed, in_air=snap.in_air, min_battery_pct=min_battery_pct)


# --- mission items -----------------------------------------------------------------------------

ITEM_FIELDS = ("seq", "frame", "command", "current", "autocontinue", "param1", "param2", "param3", "param4",
               "x", "y", "z", "mission_type")


def _item_dict(item) -> dict:
    if isinstance(item, dict):
        return {k: item.get(k, 0) for k in ITEM_FIELDS}
    return {k: getattr(item, k) for k in ITEM_FIELDS}


def mission_upload_items(mission: Mission) -> tuple[list[dict], list[dict]]:
    """The mission's MAVLink items and geofence items as dicts of MISSION_ITEM_INT fields.

    Uses the planner's exporter (``missions.export.mavlink_items`` / ``geofence_items``)."""
    from missions import export

    items = [_item_dict(i) for i in export.mavlink_items(mission)]
    return items, [_item_dict(i) for i in export.geofence_items(mission)]


def ardupilot_home_item(snap: TelemetrySnapshot) -> dict:
    """Item 0 of an ArduPilot mission: home (ArduPilot replaces it with its own home anyway)."""
    lat = 0 if math.isnan(snap.home_lat) else int(round(snap.home_lat * 1e7))
    lon = 0 if math.isnan(snap.home_lon) else int(round(snap.home_lon * 1e7))
    alt = 0.0 if math.isnan(snap.home_alt_amsl_m) else float(snap.home_alt_amsl_m)
    return dict(seq=0, frame=mav.MAV_FRAME_GLOBAL, command=mav.MAV_CMD_NAV_WAYPOINT, current=0, autocontinue=1,
                param1=0.0, param2=0.0, param3=0.0, param4=0.0, x=lat, y=lon, z=alt,
                mission_type=MAV_MISSION_TYPE_MISSION)


def _f32(v: float) -> float:
    import struct

    return struct.unpack("f", struct.pack("f", float(v)))[0]


def items_match(sent: list[dict], got: list[dict]) -> list[str]:
    """Differences between uploaded and downloaded items (empty when identical).

    Parameters are compared as the float32 they travel as (NaN equals NaN); the ``current``
    flag is the autopilot's to set and is not compared."""
    diffs = []
    if len(sent) != len(got):
        return [f"vehicle holds {len(got)} items, {len(sent)} were sent"]
    for a, b in zip(sent, got):
        for k in ITEM_FIELDS:
            if k in ("current",):
                continue
            va, vb = a[k], b[k]
            if k.startswith("param") or k == "z":
                fa, fb = _f32(va), _f32(vb)
                same = (math.isnan(fa) and math.isnan(fb)) or fa == fb
            else:
                same = int(va) == int(vb)
            if not same:
                diffs.append(f"item {a['seq']}: {k} sent {va!r}, vehicle has {vb!r}")
                break
    return diffs


# --- the link ----------------------------------------------------------------------------------

class Link:
    """A connection to one autopilot. Create with ``await Link.connect(url)``; ``await close()``."""

    def __init__(self, mavsdk, system, url: str, link_timeout_s: float = 3.0, command_timeout_s: float = 10.0):
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

        self.url = url
        self._mavsdk = mavsdk
        self._system = system
        self.link_timeout_s = link_timeout_s
        self.command_timeout_s = command_timeout_s
        self.state = VehicleState()
        self._mission_raw = MissionRawAsync(system)
        self._action = ActionAsync(system)
        self._direct = MavlinkDirectAsync(system)
        self._recorder: TlogWriter | None = None
        self._record_events_from = 0
        self._record_reached: list = []
        self._reader: asyncio.Task | None = None
        self._closed = False
        self.uploaded_count = 0
        self.uploaded_items: list[dict] = []  # the mission items as the vehicle holds them
        self.upload_retries = 0
        self.mission_seq_offset = 0  # 1 on ArduPilot (its item 0 is home)

    @classmethod
    async def connect(cls, url: str, timeout_s: float = 20, link_timeout_s: float = 3.0,
                      transfer_timeout_s: float | None = None) -> "Link":
        """Open ``url`` and wait up to ``timeout_s`` for an autopilot; ``LinkError`` if none answers.

        ``transfer_timeout_s`` sets MAVSDK's per-step timeout (default: MAVSDK's 0.5 s)."""
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkConnectionError

        check_url(url)
        quiet_mavsdk()
        mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        if transfer_timeout_s is not None:
            set_mavsdk_timeout(mavsdk, transfer_timeout_s)
        try:
            await mavsdk.add_any_connection(url)
        except MavsdkConnectionError as exc:
            mavsdk.destroy()
            raise LinkError(f"cannot open {url}: {exc}") from None
        system = await mavsdk.first_autopilot(timeout_s=float(timeout_s))
        if system is None:
            mavsdk.destroy()
            raise LinkError(f"no autopilot answered on {url} within {timeout_s:g} s")
        link = cls(mavsdk, system, url, link_timeout_s=link_timeout_s)
        link._reader = asyncio.create_task(link._read_messages())
        # the first messages (heartbeat, position) arrive within a second on a live link
        deadline = time.monotonic() + min(5.0, float(timeout_s))
        while math.isnan(link.state.last_message_s) and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        return link

    async def _read_messages(self) -> None:
        async for msg in self._direct.subscribe_message(""):
            t = time.time()
            try:
                fields = json.loads(msg.fields_json)
            except ValueError:
                continue
            name = msg.message_name
            self.state.update(name, fields, t)
            if name == "MISSION_ITEM_REACHED":
                self._record_reached.append({"t_s": t, "seq": int(fields.get("seq", -1))})
            rec = self._recorder
            if rec is not None:
                rec.write_fields(t, fields.get("message_id", -1), fields, msg.system_id, msg.component_id)

    # -- state -------------------------------------------------------------------------------

    def snapshot(self) -> TelemetrySnapshot:
        """The latest state (no waiting)."""
        return self.state.take(time.time(), self.link_timeout_s)

    def health_now(self, min_battery_pct: float = 20.0) -> Health:
        """Health from what the vehicle has said so far (no waiting)."""
        return health_from_state(self.state, time.time(), self.link_timeout_s, min_battery_pct)

    async def health(self, min_battery_pct: float = 20.0) -> Health:
        """Health as the vehicle reports it now."""
        return self.health_now(min_battery_pct)

    def progress(self, snap: TelemetrySnapshot | None = None) -> "MissionProgress":
        """How far the uploaded mission has come, in items and in waypoints."""
        snap = self.snapshot() if snap is None else snap
        return mission_progress(self.uploaded_items, snap.mission_item, self.mission_seq_offset, snap.mission_count)

    def reset_progress(self) -> None:
        """Forget the items reached on an earlier flight, so that a new start is followed from zero."""
        self.state.items_reached.clear()
        self.state.was_in_air = False

    def mission_complete(self) -> bool:
        """The vehicle flew through the last uploaded item and is back on the ground."""
        return bool(self.uploaded_items) and mission_complete(self.state, len(self.uploaded_items))

    def last_item_reached(self) -> bool:
        """The vehicle has reached the last uploaded item (it may still be in the air)."""
        reached = self.state.items_reached
        return bool(self.uploaded_items) and bool(reached) and max(reached) >= len(self.uploaded_items) - 1

    def items_reached(self) -> int:
        """How many of the uploaded mission's items (ArduPilot's home item not counted) were reached."""
        return len(self.state.items_reached - set(range(self.mission_seq_offset)))

    async def wait_healthy(self, timeout_s: float = 30.0, min_battery_pct: float = 20.0) -> Health:
        """Wait until ``ok_to_fly``; ``LinkError`` listing the problems after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            h = await self.health(min_battery_pct)
            if h.ok_to_fly:
                return h
            if time.monotonic() > deadline:
                raise LinkError("vehicle is not ready to fly: " + "; ".join(h.problems()))
            await asyncio.sleep(0.1)

    async def telemetry(self, rate_hz: float = 10.0) -> AsyncIterator[TelemetrySnapshot]:
        """Snapshots at ``rate_hz`` until the link is closed; never blocks the event loop."""
        period = 1.0 / rate_hz
        while not self._closed:
            yield self.snapshot()
            await asyncio.sleep(period)

    # -- commands ----------------------------------------------------------------------------

    async def _command(self, what: str, coro, timeout_s: float | None = None):
        from mavsdk.asyncio import MavsdkError

        timeout_s = self.command_timeout_s if timeout_s is None else timeout_s
        try:
            return await asyncio.wait_for(coro, timeout_s)
        except asyncio.TimeoutError:
            raise LinkError(f"{what}: no answer from the vehicle within {timeout_s:g} s"
                            + self._silence_note()) from None
        except MavsdkError as exc:
            result = result_name(exc)
            raise LinkError(f"{what} failed: {result or exc}{self._silence_note()}", result=result) from None

    def _silence_note(self) -> str:
        snap = self.snapshot()
        if not snap.link_ok:
            return f" (link lost: nothing heard from the vehicle for {snap.last_message_age_s:.1f} s)"
        if snap.last_message_age_s > 1.0:
            return f" (nothing heard from the vehicle for {snap.last_message_age_s:.1f} s)"
        return ""

    async def upload(self, mission: Mission | list, progress: Callable[[float], None] | None = None,
                     verify: bool = True, fence: list | None = None, attempts: int = 3) -> int:
        """Upload a mission (a ``Mission`` or a list of MAVLink items) and its geofence, then
        download it back and compare; the number of mission items on the vehicle.

        A transfer that times out while the vehicle is still heard (packet loss) is retried
        from the start, ``attempts`` times in all."""
        from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionPlan

        if isinstance(mission, Mission):
            items, fence_items = mission_upload_items(mission)
        else:
            items, fence_items = [_item_dict(i) for i in mission], []
        if fence is not None:
            fence_items = [_item_dict(i) for i in fence]
        if not items:
            raise UserError("the mission has no items to upload")
        h = await self.health()
        if not h.ok_to_upload:
            raise LinkError("cannot upload: " + "; ".join(h.problems()))
        n_mission = len(items)
        self.mission_seq_offset = 0
        if self.state.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
            # ArduPilot keeps home in item 0 and overwrites whatever is sent there
            items = [ardupilot_home_item(self.snapshot())] + [dict(i, seq=i["seq"] + 1, current=0) for i in items]
            self.mission_seq_offset = 1
        plan = MissionPlan([MissionItem(**i) for i in items])
        timeout_s = 15.0 + 0.1 * len(items)
        last = [0.0]

        async def _upload():
            async for result, data in self._mission_raw.upload_mission_with_progress(plan):
                p = float(data.progress) if data is not None and not math.isnan(data.progress) else last[0]
                last[0] = p
                if progress is not None:
                    progress(p)

        await self._retrying(f"mission upload ({len(items)} items)", _upload, timeout_s, attempts)
        if fence_items:
            fence_plan = [MissionItem(**i) for i in fence_items]
            await self._retrying(f"geofence upload ({len(fence_items)} items)",
                                 lambda: self._mission_raw.upload_geofence(fence_plan), timeout_s, attempts)
        if verify:
            got = await self._retrying("mission download (verify)", self._mission_raw.download_mission, timeout_s,
                                       attempts)
            got = [_item_dict(i) for i in got]
            skip = self.mission_seq_offset  # ArduPilot's home item is its own
            diffs = items_match(items[skip:], got[skip:]) if len(got) == len(items) else items_match(items, got)
            if diffs:
                raise LinkError("mission verification failed: " + "; ".join(diffs[:3]))
        if progress is not None:
            progress(1.0)
        self.uploaded_count = n_mission
        self.uploaded_items = items
        self.state.snapshot.mission_count = len(items)
        return n_mission

    async def _retrying(self, what: str, make_coro, timeout_s: float, attempts: int):
        """Run a mission transfer; one that timed out on a lossy link is tried again from the
        start, as long as the vehicle is still heard. A refusal or a silent vehicle is final."""
        for attempt in range(1, attempts + 1):
            try:
                return await self._command(what, make_coro(), timeout_s)
            except LinkError as exc:
                if attempt == attempts or not is_retryable(exc.result) or not self.snapshot().link_ok:
                    if attempt > 1:
                        raise LinkError(f"{exc} (after {attempt} attempts)", result=exc.result) from None
                    raise
                self.upload_retries += 1

    async def arm(self) -> None:
        await self._command("arm", self._action.arm())

    async def start(self, require_health: bool = True) -> None:
        """Arm (if needed) and start the uploaded mission.

        On the ground it always arms: an autopilot that has just landed disarms itself, and the
        heartbeat that says so can be a second behind; arming an armed vehicle is accepted."""
        if require_health:
            h = await self.health()
            if not h.ok_to_fly:
                raise LinkError("will not start: " + "; ".join(h.problems()))
        snap = self.snapshot()
        if not snap.armed or not snap.in_air:
            await self.arm()
        await self._command("start mission", self._mission_raw.start_mission())

    async def pause(self) -> None:
        """Hold position (the mission can be resumed)."""
        await self._command("pause mission", self._mission_raw.pause_mission())

    async def resume(self) -> None:
        """Continue the mission from the current item."""
        await self._command("resume mission", self._mission_raw.start_mission())

    async def return_to_launch(self) -> None:
        await self._command("return to launch", self._action.return_to_launch())

    async def land(self) -> None:
        await self._command("land", self._action.land())

    # -- recording ---------------------------------------------------------------------------

    async def start_recording(self, path: str | Path) -> Path:
        """Record every message from the vehicle to ``path`` (a ``.tlog``) from now on."""
        if self._recorder is not None:
            await self.stop_recording()
        self._recorder = TlogWriter(path)
        self._record_events_from = len(self.state.camera_events)
        self._record_reached = []
        return Path(path)

    async def stop_recording(self) -> Path | None:
        """Close the ``.tlog`` and write the camera events beside it (``NAME.events.json``);
        the path of the ``.tlog``, or None if nothing was recorded."""
        rec, self._recorder = self._recorder, None
        if rec is None:
            return None
        path = rec.close()
        if path is not None:
            atomic_write_json(events_path(path), {
                "tlog": path.name, "messages": rec.count, "messages_not_recorded": rec.skipped,
                "camera_events": self.state.camera_events[self._record_events_from:],
                "items_reached": self._record_reached,
                "status_texts": [{"t_s": t, "severity": s, "text": x} for t, s, x in self.state.status_texts],
            })
        return path

    async def close(self) -> None:
        """Stop recording (cleanly), stop reading and release MAVSDK."""
        if self._closed:
            return
        self._closed = True
        await self.stop_recording()
        if self._reader is not None:
            self._reader.cancel()
            try:
                await self._reader
            except (asyncio.CancelledError, Exception):
                pass
        for plugin in (self._direct, self._mission_raw, self._action):
            destroy_plugin(plugin)
        self._mavsdk.destroy()

    async def __aenter__(self):
        return self

    async def __aexit__(self, *exc):
        await self.close()


def events_path(tlog_path: str | Path) -> Path:
    """Where the camera events of a recording are written: ``flight.tlog`` -> ``flight.events.json``."""
    p = Path(tlog_path)
    return p.with_name(p.stem + ".events.json")


def mission_complete(state: VehicleState, count: int) -> bool:
    """The vehicle has flown through the last item and is back on the ground."""
    snap = state.snapshot
    last_reached = max(state.items_reached) if state.items_reached else -1
    done_items = snap.mission_item >= count - 1 or last_reached >= count - 1
    return done_items and state.was_in_air and not snap.in_air


@dataclass
class MissionProgress:
    """How far a mission has come: the current item (1-based, None before the start) of the items
    on the vehicle, and the waypoint reached or flown to (1-based, None before the first) of the
    mission's waypoints, the unit the operator planned."""

    item: int | None
    items: int
    waypoint: int | None
    waypoints: int


def mission_progress(items: list[dict], current_seq: int, seq_offset: int = 0, count: int = 0) -> MissionProgress:
    """``MissionProgress`` of the vehicle's current item ``current_seq`` (0-based, -1 before a
    mission is known) among ``items`` as the vehicle holds them (``seq_offset`` items of its own
    first: ArduPilot's home); ``count`` is the vehicle's own item count when it reports one."""
    total = count or len(items)
    nav = [int(i["seq"]) for i in items[seq_offset:] if int(i["command"]) == mav.MAV_CMD_NAV_WAYPOINT]
    if current_seq < 0:
        return MissionProgress(None, total, None, len(nav))
    item = min(current_seq + 1, total) if total else current_seq + 1
    done = sum(1 for seq in nav if seq <= current_seq)
    return MissionProgress(item, total, done or None, len(nav))


def refuse_infeasible(mission: Mission) -> None:
    """Re-run the planner's feasibility check on ``mission`` (against its embedded site) and raise a
    ``UserError`` naming every violation when it fails."""
    from missions.feasibility import check_saved_mission

    violations = check_saved_mission(mission)
    if violations:
        listed = "; ".join(v["message"] for v in violations[:3])
        more = f" (and {len(violations) - 3} more)" if len(violations) > 3 else ""
        raise UserError(f"refusing to upload: the mission fails its feasibility check: {listed}{more}; "
                        "re-plan it, or pass --force to fly it anyway")


MAX_START_DISTANCE_M = 300.0  # the vehicle (and its home) must be this close to the first waypoint


def first_waypoint(mission: Mission | list) -> tuple[float, float] | None:
    """(lat, lon) of the mission's first waypoint (a ``Mission`` or MAVLink items), None if none."""
    if isinstance(mission, Mission):
        return (float(mission.waypoints[0].lat), float(mission.waypoints[0].lon)) if mission.waypoints else None
    for it in (_item_dict(i) for i in mission):
        if int(it["command"]) == mav.MAV_CMD_NAV_WAYPOINT and (it["x"] or it["y"]):
            return it["x"] * 1e-7, it["y"] * 1e-7
    return None


def _site_reach(mission: Mission | list) -> tuple[float, float, float] | None:
    """(lat, lon, radius m) of a circle around the mission's site holding all its footprint vertices."""
    from ..geo import haversine_m

    if not isinstance(mission, Mission) or not mission.site:
        return None
    lonlats = [ll for f in mission.site.get("features", [])
               for ll in _lonlats((f.get("geometry") or {}).get("coordinates") or [])]
    if not lonlats:
        return None
    lon0 = sum(ll[0] for ll in lonlats) / len(lonlats)
    lat0 = sum(ll[1] for ll in lonlats) / len(lonlats)
    return lat0, lon0, max(float(haversine_m(lat0, lon0, lat, lon)) for lon, lat in lonlats)


def _lonlats(coords):
    if coords and isinstance(coords[0], (int, float)):
        yield float(coords[0]), float(coords[1])
        return
    for c in coords:
        yield from _lonlats(c)


def _km(d_m: float) -> str:
    return f"{d_m / 1000:,.1f} km" if d_m >= 10_000 else f"{d_m:,.0f} m"


def refuse_far_vehicle(snap: TelemetrySnapshot, mission: Mission | list, max_distance_m: float = MAX_START_DISTANCE_M,
                       override: str | None = "pass --force to fly it anyway") -> None:
    """A ``UserError`` (one line, with the distance) when the vehicle or its home is farther than
    ``max_distance_m`` from the mission's first waypoint, or the mission's site is farther than that
    from the vehicle: a vehicle whose home is elsewhere (or latitude and longitude swapped) must not
    take off towards it."""
    from ..geo import haversine_m

    first = first_waypoint(mission)
    where = [(name, lat, lon) for name, lat, lon in (("the vehicle", snap.lat, snap.lon),
                                                     ("the vehicle's home", snap.home_lat, snap.home_lon))
             if not (math.isnan(lat) or math.isnan(lon)) and not (lat == 0 and lon == 0)]
    hint = "; check the vehicle's home and the mission's site (latitude and longitude swapped?)" + (
        f", or {override}" if override else "")
    for name, lat, lon in where:
        if first is not None:
            d = float(haversine_m(lat, lon, *first))
            if d > max_distance_m:
                raise UserError(f"refusing to upload: {name} at {lat:.5f}, {lon:.5f} is {_km(d)} from the mission's "
                                f"first waypoint (the limit is {max_distance_m:g} m){hint}")
    reach = _site_reach(mission)
    if reach is not None and where:
        name, lat, lon = where[0]
        d = float(haversine_m(lat, lon, reach[0], reach[1]))
        if d > reach[2] + max_distance_m:
            raise UserError(f"refusing to upload: the mission's site is {_km(d)} from {name} at {lat:.5f}, {lon:.5f}"
                            f" (the limit is {max_distance_m:g} m beyond the site){hint}")


ON_INTERRUPT = ("hold", "rtl", "continue")


class FlightInterrupted(Exception):
    """The operator interrupted ``fly_mission`` (Ctrl-C); the message says what the vehicle was told."""


async def tell_vehicle_on_interrupt(link: Link, action: str, started: bool) -> str:
    """Act on an interrupt: hold, return or let the vehicle go on; what it was told, in words."""
    if not started:
        return "the mission was not started: nothing was sent to the vehicle that makes it fly"
    at = _progress_words(link.progress())
    if action == "continue":
        return f"the vehicle was told nothing and flies on with its mission ({at})"
    what = "hold position" if action == "hold" else "return to launch"
    try:
        await (link.pause() if action == "hold" else link.return_to_launch())
    except LinkError as exc:
        return f"the vehicle was told to {what} ({at}) but did not confirm it: {exc}"
    return f"the vehicle was told to {what} and confirmed it ({at})"


def _progress_words(p: MissionProgress) -> str:
    if p.waypoint is None:
        return f"before waypoint 1 of {p.waypoints}" if p.item is not None else "before its first item"
    return f"at waypoint {p.waypoint} of {p.waypoints}"


async def follow_mission(link: Link, timeout_s: float = 3600.0, link_lost_s: float = 5.0,
                         on_telemetry: Callable[[TelemetrySnapshot, MissionProgress], None] | None = None,
                         rtl_after_s: float = 2.0, landed_after_s: float = 2.0) -> dict:
    """The flight policy, from a start until the vehicle has flown the uploaded mission and landed.

    Snapshots at 10 Hz go to ``on_telemetry(snapshot, progress)``. A vehicle that has reached the
    last item and hovers (not returning or landing) for ``rtl_after_s`` is told once to return to
    launch. ``LinkError`` after ``link_lost_s`` of silence, when the mission takes longer than
    ``timeout_s``, or when the vehicle has flown and is on the ground again for ``landed_after_s``
    before the last item (a return, a landing or a failsafe ended the flight early).
    Returns ``{"items_uploaded", "items_reached", "duration_s"}``."""
    n = link.uploaded_count
    t0 = time.monotonic()
    rtl_sent = False
    hover_since = None
    landed_since = None
    async for snap in link.telemetry(rate_hz=10):
        progress = link.progress(snap)
        if on_telemetry is not None:
            on_telemetry(snap, progress)
        if not snap.link_ok and snap.last_message_age_s > link_lost_s:
            raise LinkError(f"link lost: nothing heard from the vehicle for {snap.last_message_age_s:.1f} s"
                            f" (at mission item {snap.mission_item} of {n})")
        if link.mission_complete():
            break
        if link.state.was_in_air and not snap.in_air and snap.mission_item < len(link.uploaded_items) - 1 \
                and not link.last_item_reached():
            landed_since = landed_since or time.monotonic()
            if time.monotonic() - landed_since > landed_after_s:
                raise LinkError(f"the vehicle landed {_progress_words(progress)} before the end of the mission")
        else:
            landed_since = None
        # mission done but still flying and not returning: bring it home once
        if link.last_item_reached() and snap.in_air and snap.flight_mode not in RETURNING_MODES:
            hover_since = hover_since or time.monotonic()
            if not rtl_sent and time.monotonic() - hover_since > rtl_after_s:
                await link.return_to_launch()
                rtl_sent = True
        if time.monotonic() - t0 > timeout_s:
            raise LinkError(f"mission did not complete within {timeout_s:g} s "
                            f"(at item {snap.mission_item} of {n})")
    else:  # the telemetry ended: the link was closed under the flight
        raise LinkError(f"the link was closed during the flight ({_progress_words(link.progress())})")
    return {"items_uploaded": n, "items_reached": link.items_reached(), "duration_s": round(time.monotonic() - t0, 3)}


async def fly_mission(url: str, mission: Mission | list, record: str | Path | None = None,
                      progress: Callable[[str, float], None] | None = None, timeout_s: float = 3600.0,
                      connect_timeout_s: float = 20.0, health_timeout_s: float = 30.0,
                      link_lost_s: float = 5.0, on_telemetry: Callable[[TelemetrySnapshot], None] | None = None,
                      transfer_timeout_s: float | None = None, check_feasibility: bool = True,
                      check_location: bool = True, max_start_distance_m: float = MAX_START_DISTANCE_M,
                      on_interrupt: str | None = None) -> dict:
    """What ``uvrsab fly`` does: connect, wait for health, check that the vehicle is where the
    mission is, record, upload and verify, start, follow the mission (``follow_mission``) until it
    is complete and the vehicle has landed, and close the recording.

    ``progress(phase, fraction)`` is called with phase "upload" or "fly". Returns
    ``{"items_uploaded", "items_reached", "duration_s", "record"}``; a ``LinkError`` when the
    vehicle refuses, times out or the link is lost (the recording is still closed cleanly).

    A planned mission (one that carries its site) is checked for feasibility again before
    anything is sent, and refused with its violations unless ``check_feasibility`` is False; a
    vehicle (or home) far from the mission is refused (``refuse_far_vehicle``) unless
    ``check_location`` is False.

    With ``on_interrupt`` ("hold", "rtl" or "continue") a cancellation of the task (the CLI's
    Ctrl-C) tells the vehicle that, closes the recording and raises ``FlightInterrupted`` saying
    what the vehicle was told; without it a cancellation is passed on as it is."""
    if on_interrupt is not None and on_interrupt not in ON_INTERRUPT:
        raise UserError(f"--on-interrupt must be one of {', '.join(ON_INTERRUPT)}, not {on_interrupt!r}")
    if check_feasibility and isinstance(mission, Mission) and mission.site:
        refuse_infeasible(mission)
    link = None
    started = False
    try:
        link = await Link.connect(url, connect_timeout_s, transfer_timeout_s=transfer_timeout_s)
        await link.wait_healthy(health_timeout_s)
        if check_location:
            refuse_far_vehicle(link.snapshot(), mission, max_start_distance_m)
        if record is not None:
            await link.start_recording(record)
        await link.upload(mission, progress=(lambda p: progress("upload", p)) if progress else None)
        link.reset_progress()
        started = True  # from here the vehicle may be flying: an interrupt tells it what to do
        await link.start()

        def report(snap: TelemetrySnapshot, p: MissionProgress) -> None:
            if on_telemetry is not None:
                on_telemetry(snap)
            if progress is not None:
                progress("fly", max(0.0, min(1.0, p.item / p.items)) if p.item and p.items else 0.0)

        result = await follow_mission(link, timeout_s, link_lost_s, report)
    except asyncio.CancelledError:
        if on_interrupt is None:
            raise
        asyncio.current_task().uncancel()
        told = ("the vehicle had not answered yet: nothing was sent" if link is None
                else await tell_vehicle_on_interrupt(link, on_interrupt, started))
        record_path = await link.stop_recording() if link is not None else None
        rec = f"; the recording is closed: {record_path}" if record_path else ""
        raise FlightInterrupted(f"interrupted: {told}{rec}") from None
    finally:
        record_path = await link.stop_recording() if link is not None else None
        if link is not None:
            await link.close()
    return dict(result, record=str(record_path) if record_path else None)
