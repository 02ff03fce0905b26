"""The MAVSDK link: connect, check health, upload and verify a mission, fly it, stream telemetry
and record the flight as a ``.tlog``.

Built on MAVSDK 4.x's native binding (``mavsdk.asyncio``). The same code drives PX4, ArduPilot and
the simulated vehicle (``simlogs.vehicle``): nothing here knows which one answers.

* Commands go through MAVSDK's ``MissionRaw`` (upload with progress, download to verify, start,
  pause) and ``Action`` (arm, return to launch, land) plugins, each with a timeout.
* Telemetry and recording come from one ``MavlinkDirect`` subscription to every message of the
  vehicle: each message (as MAVSDK's JSON) updates a ``VehicleState`` (``link_state``) and, while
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

from .dataset import atomic_write_json
from .errors import UserError
from .link_state import (MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_SYS_STATUS_PREARM_CHECK, TelemetrySnapshot, TlogWriter,
                         VehicleState)

SCHEMES = ("udpin", "udpout", "tcpin", "tcpout", "serial", "udp", "tcp")
MAV_MISSION_TYPE_MISSION = 0
MAV_MISSION_TYPE_FENCE = 1


_log = logging.getLogger("uvrsab.mavsdk")
_quiet = False


def quiet_mavsdk() -> None:
    """Send MAVSDK's own log lines to Python logging (``uvrsab.mavsdk``) instead of stdout, so
    that ``--json`` output stays clean; warnings and errors still reach the log."""
    global _quiet
    if _quiet:
        return
    from mavsdk.logging import LogLevel, log_subscribe

    levels = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.DEBUG, LogLevel.WARN: logging.INFO,
              LogLevel.ERROR: logging.WARNING}

    def handler(level, message, file, line):
        _log.log(levels.get(level, logging.INFO), "%s", message)
        return True

    log_subscribe(handler)
    _quiet = True


def set_mavsdk_timeout(mavsdk, timeout_s: float) -> None:
    """MAVSDK's timeout for command acks and mission-transfer steps (its default is 0.5 s; a
    shorter one recovers faster from lost packets on a fast link such as loopback)."""
    import ctypes

    from mavsdk.cmavsdk_loader import _cmavsdk_lib as lib

    lib.mavsdk_set_timeout_s.argtypes = [ctypes.c_void_p, ctypes.c_double]
    lib.mavsdk_set_timeout_s.restype = None
    lib.mavsdk_set_timeout_s(mavsdk._mavsdk._handle, float(timeout_s))


class LinkError(UserError):
    """The vehicle refused, timed out or went silent: one line for the operator, exit status 2."""


def check_url(url: str) -> str:
    """The MAVSDK connection URL, or a ``UserError`` naming what is wrong with it."""
    scheme, sep, rest = url.partition("://")
    if not sep or scheme not in SCHEMES or not rest:
        raise UserError(f"connection URL {url!r} is not one of {', '.join(s + '://' for s in SCHEMES)}"
                        " (e.g. udpin://0.0.0.0:14540, serial:///dev/ttyUSB0:57600)")
    return url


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
    try:
        from missions import export
    except ImportError:  # the exporter is another issue's work; say so rather than guess
        raise UserError("missions.export is not available: cannot turn the mission into MAVLink items") from None
    items = [_item_dict(i) for i in export.mavlink_items(mission)]
    fence = [_item_dict(i) for i in export.geofence_items(mission)] if hasattr(export, "geofence_items") else []
    return items, fence


def ardupilot_home_item(snap: TelemetrySnapshot) -> dict:
    """Item 0 of an ArduPilot mission: home (ArduPilot replaces it with its own home anyway)."""
    lat = 0 if math.isnan(snap.home_lat) else int(round(snap.home_lat * 1e7))
    lon = 0 if math.isnan(snap.home_lon) else int(round(snap.home_lon * 1e7))
    alt = 0.0 if math.isnan(snap.home_alt_amsl_m) else float(snap.home_alt_amsl_m)
    return dict(seq=0, frame=0, command=16, current=0, autocontinue=1, param1=0.0, param2=0.0, param3=0.0,
                param4=0.0, x=lat, y=lon, z=alt, mission_type=MAV_MISSION_TYPE_MISSION)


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

    async def health(self, min_battery_pct: float = 20.0) -> Health:
        """Health as the vehicle reports it now."""
        return health_from_state(self.state, time.time(), self.link_timeout_s, min_battery_pct)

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
            result = getattr(exc, "result", None)
            reason = getattr(result, "name", None) or str(exc)
            raise LinkError(f"{what} failed: {reason}{self._silence_note()}") from None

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
        self.state.snapshot.mission_count = len(items)
        return n_mission

    async def _retrying(self, what: str, make_coro, timeout_s: float, attempts: int):
        """Run a mission transfer; one that timed out on a lossy link is tried again from the
        start, as long as the vehicle is still heard. A refusal or a silent vehicle is final."""
        for attempt in range(1, attempts + 1):
            try:
                return await self._command(what, make_coro(), timeout_s)
            except LinkError as exc:
                if attempt == attempts or "TIMEOUT" not in str(exc) or not self.snapshot().link_ok:
                    if attempt > 1:
                        raise LinkError(f"{exc} (after {attempt} attempts)") from None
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
            try:
                plugin._plugin.destroy()
            except Exception:
                pass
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


async def fly_mission(url: str, mission: Mission | list, record: str | Path | None = None,
                      progress: Callable[[str, float], None] | None = None, timeout_s: float = 3600.0,
                      connect_timeout_s: float = 20.0, health_timeout_s: float = 30.0,
                      link_lost_s: float = 5.0, on_telemetry: Callable[[TelemetrySnapshot], None] | None = None,
                      transfer_timeout_s: float | None = None, check_feasibility: bool = True) -> dict:
    """What ``uvrsab fly`` does: connect, wait for health, record, upload and verify, start,
    follow the mission until it is complete and the vehicle has landed (returning it home if
    the mission does not), and close the recording.

    ``progress(phase, fraction)`` is called with phase "upload" or "fly". Returns
    ``{"items_uploaded", "items_reached", "duration_s", "record"}``; a ``LinkError`` when the
    vehicle refuses, times out or the link is lost (the recording is still closed cleanly).

    A planned mission (one that carries its site) is checked for feasibility again before
    anything is sent, and refused with its violations unless ``check_feasibility`` is False."""
    if check_feasibility and isinstance(mission, Mission) and mission.site:
        refuse_infeasible(mission)
    link = await Link.connect(url, connect_timeout_s, transfer_timeout_s=transfer_timeout_s)
    record_path = None
    try:
        await link.wait_healthy(health_timeout_s)
        if record is not None:
            await link.start_recording(record)
        n = await link.upload(mission, progress=(lambda p: progress("upload", p)) if progress else None)
        total = n + link.mission_seq_offset  # items on the vehicle
        link.state.items_reached.clear()
        link.state.was_in_air = False
        await link.start()
        t0 = time.monotonic()
        rtl_sent = False
        hover_since = None
        async for snap in link.telemetry(rate_hz=10):
            if on_telemetry is not None:
                on_telemetry(snap)
            if progress is not None:
                progress("fly", max(0.0, min(1.0, (snap.mission_item + 1) / total)) if snap.mission_item >= 0 else 0.0)
            if not snap.link_ok and snap.last_message_age_s > link_lost_s:
                raise LinkError(f"link lost: nothing heard from the vehicle for {snap.last_message_age_s:.1f} s"
                                f" (at mission item {snap.mission_item} of {n})")
            if mission_complete(link.state, total):
                break
            # mission done but still flying and not returning: bring it home once
            last = max(link.state.items_reached) if link.state.items_reached else -1
            if last >= total - 1 and snap.in_air and snap.flight_mode not in ("RETURN_TO_LAUNCH", "LAND", "RTL"):
                hover_since = hover_since or time.monotonic()
                if not rtl_sent and time.monotonic() - hover_since > 2.0:
                    await link.return_to_launch()
                    rtl_sent = True
            if time.monotonic() - t0 > timeout_s:
                raise LinkError(f"mission did not complete within {timeout_s:g} s "
                                f"(at item {snap.mission_item} of {n})")
        duration = time.monotonic() - t0
        reached = len(link.state.items_reached - set(range(link.mission_seq_offset)))
    finally:
        record_path = await link.stop_recording()
        await link.close()
    return {"items_uploaded": n, "items_reached": reached, "duration_s": round(duration, 3),
            "record": str(record_path) if record_path else None}
