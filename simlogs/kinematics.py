"""A kinematic multicopter and a mission interpreter: pure numpy, no MAVLink.

``Multicopter`` is a point mass that flies towards a target with speed, acceleration, climb,
descent and yaw-rate limits and carries a rate-limited gimbal. ``MissionRunner`` executes a list
of ``Step`` s (take-off, go-to, speed change, gimbal, camera, return, land) on it and records
events; the simulated vehicle (``simlogs.vehicle``) builds its steps from uploaded MAVLink items
and ``fly_waypoints`` builds them from a ``Mission``'s waypoints, so both fly the same way.

Frames: ENU metres around the site origin; yaw is the heading in degrees clockwise from north;
gimbal pitch is 0 forward, -90 straight down; gimbal yaw is relative to the vehicle heading.

Wind (``Wind``, off unless given): the air drags the vehicle towards the wind's velocity
(``drag_per_s`` times the airspeed); the controller learns the drag with a lag (``rejection_s``,
an integrator) and tilts against it, so a steady wind costs a steady tilt; what it has not learnt
yet (the gusts) pushes the vehicle off the path it would fly in calm air, and its position loop
(``hold_hz``, damping 0.7) pulls it back. The trajectory records the pushed path and the tilt
that was flown; the mission logic (waypoints reached, photo distances) follows the calm-air path
the controller aims along.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from missions.model import Mission

GRAVITY_M_S2 = 9.80665
EVENT_KINDS = ("reached", "photo", "video_start", "video_stop", "takeoff", "landed")


@dataclass
class VehicleDynamics:
    """Limits of the kinematic multicopter model."""

    max_speed_m_s: float = 12.0
    cruise_speed_m_s: float = 5.0  # until a waypoint or DO_CHANGE_SPEED sets another
    max_accel_m_s2: float = 3.0
    max_climb_m_s: float = 3.0
    max_descent_m_s: float = 2.0
    yaw_rate_deg_s: float = 90.0
    acceptance_radius_m: float = 1.0
    gimbal_rate_deg_s: float = 60.0
    takeoff_alt_m: float = 10.0  # above home when a take-off gives no altitude
    rtl_alt_m: float = 15.0  # minimum return altitude above home
    land_speed_m_s: float = 1.0


@dataclass
class Wind:
    """The wind at any time: a mean (east, north, up m/s) plus gusts (callables of time, one per
    axis, e.g. ``simlogs.noise.SumOfSines``), and how the air and the controller act on the vehicle."""

    mean_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gusts: tuple | None = None
    drag_per_s: float = 0.3
    rejection_s: float = 1.0
    hold_hz: float = 0.15

    def velocity_m_s(self, t_s: float) -> np.ndarray:
        v = np.array(self.mean_m_s, float)
        if self.gusts is not None:
            v = v + np.array([float(g(t_s)) for g in self.gusts])
        return v


def wrap_deg(angle_deg: float) -> float:
    """Angle wrapped to [-180, 180)."""
    return (angle_deg + 180.0) % 360.0 - 180.0


def _rate_limit(current: float, target: float, max_step: float) -> float:
    return current + max(-max_step, min(max_step, target - current))


class Multicopter:
    """Point-mass multicopter flying to a target position under ``VehicleDynamics`` limits."""

    def __init__(self, dynamics: VehicleDynamics | None = None, position_m=(0.0, 0.0, 0.0), yaw_deg: float = 0.0,
                 wind: Wind | None = None):
        self.dyn = dynamics or VehicleDynamics()
        self.wind = wind
        self.t_s = 0.0  # the model's own clock (the wind's time)
        self.drag_estimate_m_s2 = np.zeros(3)  # what the controller has learnt of the air's drag
        self.push_m, self.push_vel_m_s = np.zeros(3), np.zeros(3)  # the offset from the calm-air path
        self.hold_accel_m_s2 = np.zeros(3)  # the position loop's pull back
        self.ground_up_m = float(position_m[2])  # where it started: no wind acts below 0.3 m above it
        self.pos_m = np.array(position_m, float)
        self.vel_m_s = np.zeros(3)
        self.accel_m_s2 = np.zeros(3)
        self.yaw_deg = float(yaw_deg)
        self.gimbal_pitch_deg = 0.0
        self.gimbal_yaw_deg = 0.0
        self.target_m: np.ndarray | None = None
        self.target_yaw_deg: float | None = None  # None: face the direction of travel
        self.target_gimbal_pitch_deg = 0.0
        self.target_gimbal_yaw_deg = 0.0
        self.speed_m_s = self.dyn.cruise_speed_m_s
        self.vertical_speed_limit_m_s: float | None = None  # e.g. the landing speed

    def set_target(self, position_m, yaw_deg: float | None = None) -> None:
        self.target_m = np.array(position_m, float)
        self.target_yaw_deg = yaw_deg

    def hold(self) -> None:
        """Brake and hover where the vehicle is."""
        self.target_m = None

    def distance_to_target_m(self) -> float:
        return 0.0 if self.target_m is None else float(np.linalg.norm(self.target_m - self.pos_m))

    def _desired_velocity(self) -> np.ndarray:
        if self.target_m is None:
            return np.zeros(3)
        d = self.target_m - self.pos_m
        dist = float(np.linalg.norm(d))
        if dist < 1e-6:
            return np.zeros(3)
        # fly a straight line, slowing so as to stop at the target
        speed = min(self.speed_m_s, self.dyn.max_speed_m_s, math.sqrt(2.0 * self.dyn.max_accel_m_s2 * dist))
        v = d / dist * speed
        climb = self.dyn.max_climb_m_s
        descent = self.dyn.max_descent_m_s
        if self.vertical_speed_limit_m_s is not None:
            climb = min(climb, self.vertical_speed_limit_m_s)
            descent = min(descent, self.vertical_speed_limit_m_s)
        limit = climb if v[2] > 0 else descent
        if abs(v[2]) > limit:
            v *= limit / abs(v[2])
        return v

    def step(self, dt_s: float) -> None:
        """Advance the model by ``dt_s`` seconds."""
        v_des = self._desired_velocity()
        dv = v_des - self.vel_m_s
        max_dv = self.dyn.max_accel_m_s2 * dt_s
        n = float(np.linalg.norm(dv))
        if n > max_dv:
            dv *= max_dv / n
        self.accel_m_s2 = dv / dt_s if dt_s > 0 else np.zeros(3)
        self.vel_m_s = self.vel_m_s + dv
        self.pos_m = self.pos_m + self.vel_m_s * dt_s
        if self.wind is not None:
            self._push(dt_s)
        target_yaw = self.target_yaw_deg
        if target_yaw is None:
            vh = self.vel_m_s[:2]
            if float(np.hypot(*vh)) > 0.5:
                target_yaw = math.degrees(math.atan2(vh[0], vh[1]))
        if target_yaw is not None:
            err = wrap_deg(target_yaw - self.yaw_deg)
            step = self.dyn.yaw_rate_deg_s * dt_s
            self.yaw_deg = wrap_deg(self.yaw_deg + max(-step, min(step, err)))
        g_step = self.dyn.gimbal_rate_deg_s * dt_s
        self.gimbal_pitch_deg = _rate_limit(self.gimbal_pitch_deg, self.target_gimbal_pitch_deg, g_step)
        self.gimbal_yaw_deg = _rate_limit(self.gimbal_yaw_deg, self.target_gimbal_yaw_deg, g_step)

    def _push(self, dt_s: float) -> None:
        """The wind's drag minus what the controller has learnt of it accelerates the push (the
        offset from the calm-air path); the position loop pulls the push back."""
        self.t_s += dt_s
        if self.pos_m[2] < self.ground_up_m + 0.3:  # on the ground: no push
            self.drag_estimate_m_s2 = np.zeros(3)
            self.push_m, self.push_vel_m_s = np.zeros(3), np.zeros(3)
            return
        w = self.wind
        drag = w.drag_per_s * (w.velocity_m_s(self.t_s) - self.vel_m_s - self.push_vel_m_s)
        self.drag_estimate_m_s2 = self.drag_estimate_m_s2 + min(1.0, dt_s / max(w.rejection_s, 1e-6)) * (
            drag - self.drag_estimate_m_s2)
        omega = 2 * math.pi * w.hold_hz
        self.hold_accel_m_s2 = -omega * omega * self.push_m - 1.4 * omega * self.push_vel_m_s
        self.push_vel_m_s = self.push_vel_m_s + (drag - self.drag_estimate_m_s2 + self.hold_accel_m_s2) * dt_s
        self.push_m = self.push_m + self.push_vel_m_s * dt_s

    def true_position_m(self) -> np.ndarray:
        """Where the vehicle is: the calm-air path plus the wind's push."""
        return self.pos_m if self.wind is None else self.pos_m + self.push_m

    def attitude_deg(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) in degrees, the tilt that produces the current horizontal acceleration
        (with wind: the thrust's, which also cancels the drag the controller has learnt)."""
        yaw = math.radians(self.yaw_deg)
        ae, an = float(self.accel_m_s2[0]), float(self.accel_m_s2[1])
        if self.wind is not None:  # the thrust also cancels the learnt drag and pulls the push back
            ae += float(self.hold_accel_m_s2[0] - self.drag_estimate_m_s2[0])
            an += float(self.hold_accel_m_s2[1] - self.drag_estimate_m_s2[1])
        forward = ae * math.sin(yaw) + an * math.cos(yaw)
        right = ae * math.cos(yaw) - an * math.sin(yaw)
        pitch = -math.degrees(math.atan2(forward, GRAVITY_M_S2))  # nose down to accelerate forward
        roll = math.degrees(math.atan2(right, GRAVITY_M_S2))
        return roll, pitch, self.yaw_deg

    def speed(self) -> float:
        return float(np.linalg.norm(self.vel_m_s))


@dataclass
class Step:
    """One mission instruction. ``kind`` is one of takeoff, goto, speed, gimbal, photo, video_start,
    video_stop, trigger_distance, rtl, land; ``item_index`` is the MAVLink seq or waypoint index."""

    kind: str
    item_index: int
    position_m: tuple[float, float, float] | None = None  # goto target, take-off/land (up only)
    yaw_deg: float | None = None
    acceptance_radius_m: float | None = None
    hold_s: float = 0.0
    value: float | None = None  # speed_m_s, gimbal pitch, trigger distance
    value2: float | None = None  # gimbal yaw


class MissionRunner:
    """Executes ``Step`` s on a ``Multicopter``; ``events`` collects (t_s, kind, item_index)."""

    def __init__(self, steps: list[Step], copter: Multicopter, home_m=(0.0, 0.0, 0.0)):
        self.steps = steps
        self.copter = copter
        self.home_m = np.array(home_m, float)
        self.index = 0
        self.events: list[tuple[float, str, int]] = []
        self.paused = False
        self.finished = not steps
        self.landed = True
        self._hold_left_s: float | None = None
        self._trigger_distance_m = 0.0
        self._since_trigger_m = 0.0
        self._mode: str | None = None  # None: follow steps; "rtl" / "land": an override
        self._rtl_phase = 0
        self._current_started = False
        self.last_reached_index = -1

    @property
    def current(self) -> Step | None:
        return self.steps[self.index] if self.index < len(self.steps) else None

    def set_current(self, index: int) -> None:
        self.index = max(0, min(index, len(self.steps)))
        self._current_started = False
        self._hold_left_s = None
        self.finished = self.index >= len(self.steps) and self._mode is None

    def pause(self) -> None:
        """Hover where the vehicle is (also interrupts a return or a landing)."""
        self.paused = True
        self._mode = None
        self.copter.vertical_speed_limit_m_s = None
        self.copter.hold()

    def resume(self) -> None:
        if self.paused:
            self.paused = False
            self._current_started = False

    def return_to_launch(self) -> None:
        self._mode, self._rtl_phase, self.paused, self.finished = "rtl", 0, False, False

    def land(self) -> None:
        self._mode, self.paused, self.finished = "land", False, False
        self._start_land()

    def _emit(self, t_s: float, kind: str, item: int) -> None:
        self.events.append((round(t_s, 4), kind, item))

    def _start_land(self) -> None:
        c = self.copter
        c.vertical_speed_limit_m_s = c.dyn.land_speed_m_s
        c.set_target((c.pos_m[0], c.pos_m[1], self.home_m[2]), yaw_deg=c.yaw_deg)

    def _touched_down(self) -> bool:
        c = self.copter
        return c.pos_m[2] - self.home_m[2] < 0.05 and abs(c.vel_m_s[2]) < 0.3

    def _finish_landing(self, t_s: float, item: int) -> None:
        c = self.copter
        c.pos_m[2] = self.home_m[2]
        c.vel_m_s[:] = 0.0
        c.vertical_speed_limit_m_s = None
        c.hold()
        self.landed = True
        self._emit(t_s, "landed", item)

    def step(self, dt_s: float, t_s: float) -> None:
        """Advance the copter by ``dt_s`` and the mission logic at time ``t_s``."""
        before = self.copter.pos_m.copy()
        self.copter.step(dt_s)
        self._camera_trigger(before, t_s)
        if self._mode == "rtl":
            self._step_rtl(t_s)
            return
        if self._mode == "land":
            if self._touched_down():
                self._finish_landing(t_s, -1)
                self._mode, self.finished = None, True
            return
        if self.paused or self.finished:
            return
        # instantaneous steps run back to back in one tick; a motion step ends the tick
        for _ in range(len(self.steps) + 1):
            step = self.current
            if step is None:
                self.finished = True
                return
            if not self._run(step, t_s, dt_s):
                return
            self.index += 1
            self._current_started = False

    def _camera_trigger(self, before: np.ndarray, t_s: float) -> None:
        if self._trigger_distance_m <= 0 or self.landed:
            return
        self._since_trigger_m += float(np.linalg.norm(self.copter.pos_m - before))
        if self._since_trigger_m >= self._trigger_distance_m:
            self._since_trigger_m -= self._trigger_distance_m
            self._emit(t_s, "photo", self.index)

    def _run(self, step: Step, t_s: float, dt_s: float) -> bool:
        """Run ``step``; True when it is complete."""
        c = self.copter
        k = step.kind
        if k == "speed":
            if step.value and step.value > 0:
                c.speed_m_s = min(float(step.value), c.dyn.max_speed_m_s)
            return True
        if k == "gimbal":  # completes when the gimbal has turned, so a photo after it is aimed
            if step.value is not None:
                c.target_gimbal_pitch_deg = float(step.value)
            if step.value2 is not None:
                c.target_gimbal_yaw_deg = float(step.value2)
            return (abs(c.gimbal_pitch_deg - c.target_gimbal_pitch_deg) < 0.5
                    and abs(c.gimbal_yaw_deg - c.target_gimbal_yaw_deg) < 0.5)
        if k in ("photo", "video_start", "video_stop"):
            self._emit(t_s, k, step.item_index)
            return True
        if k == "trigger_distance":
            self._trigger_distance_m = float(step.value or 0.0)
            self._since_trigger_m = 0.0
            if self._trigger_distance_m > 0:
                self._emit(t_s, "photo", step.item_index)
            return True
        if k == "takeoff":
            if not self._current_started:
                up = step.position_m[2] if step.position_m else self.home_m[2] + c.dyn.takeoff_alt_m
                c.set_target((c.pos_m[0], c.pos_m[1], up), yaw_deg=c.yaw_deg)
                self._current_started = True
                if self.landed:
                    self.landed = False
                    self._emit(t_s, "takeoff", step.item_index)
            if c.distance_to_target_m() <= (step.acceptance_radius_m or c.dyn.acceptance_radius_m):
                self._reached(step, t_s)
                return True
            return False
        if k == "goto":
            if not self._current_started:
                c.set_target(step.position_m, yaw_deg=step.yaw_deg)
                self._current_started = True
                self._hold_left_s = None
                if self.landed:
                    self.landed = False
                    self._emit(t_s, "takeoff", step.item_index)
            if self._hold_left_s is None:
                radius = step.acceptance_radius_m or c.dyn.acceptance_radius_m
                if c.distance_to_target_m() > radius or not self._yaw_settled(step):
                    return False
                self._reached(step, t_s)
                self._hold_left_s = step.hold_s
            if self._hold_left_s > 0:
                self._hold_left_s -= dt_s
                return False
            self._hold_left_s = None
            return True
        if k == "rtl":
            self._emit(t_s, "reached", step.item_index)
            self.return_to_launch()
            self.index = len(self.steps)
            return False
        if k == "land":
            if not self._current_started:
                self._current_started = True
                if step.position_m is not None and np.hypot(*(np.array(step.position_m[:2]) - c.pos_m[:2])) > 1.0:
                    c.set_target((step.position_m[0], step.position_m[1], c.pos_m[2]), yaw_deg=None)
                    self._land_phase = 0
                else:
                    self._land_phase = 1
                    self._start_land()
            if self._land_phase == 0:
                if c.distance_to_target_m() > c.dyn.acceptance_radius_m:
                    return False
                self._land_phase = 1
                self._start_land()
            if self._touched_down():
                self._reached(step, t_s)
                self._finish_landing(t_s, step.item_index)
                return True
            return False
        raise ValueError(f"unknown mission step {k!r}")

    def _yaw_settled(self, step: Step) -> bool:
        if step.yaw_deg is None:
            return True
        return abs(wrap_deg(step.yaw_deg - self.copter.yaw_deg)) < 5.0

    def _reached(self, step: Step, t_s: float) -> None:
        self.last_reached_index = step.item_index
        self._emit(t_s, "reached", step.item_index)

    def _step_rtl(self, t_s: float) -> None:
        c = self.copter
        home = self.home_m
        if self._rtl_phase == 0:  # climb to the return altitude
            up = max(c.pos_m[2], home[2] + c.dyn.rtl_alt_m)
            c.set_target((c.pos_m[0], c.pos_m[1], up), yaw_deg=c.yaw_deg)
            self._rtl_alt_up_m = up
            self._rtl_phase = 1
        elif self._rtl_phase == 1 and c.distance_to_target_m() < c.dyn.acceptance_radius_m:
            c.set_target((home[0], home[1], self._rtl_alt_up_m), yaw_deg=None)
            self._rtl_phase = 2
        elif self._rtl_phase == 2 and c.distance_to_target_m() < c.dyn.acceptance_radius_m:
            self._start_land()
            self._rtl_phase = 3
        elif self._rtl_phase == 3 and self._touched_down():
            self._finish_landing(t_s, -1)
            self._mode, self.finished = None, True


@dataclass
class Trajectory:
    """The vehicle's true path sampled in time, with its mission events."""

    t_s: np.ndarray
    east_m: np.ndarray
    north_m: np.ndarray
    up_m: np.ndarray
    yaw_deg: np.ndarray
    pitch_deg: np.ndarray
    roll_deg: np.ndarray
    gimbal_pitch_deg: np.ndarray
    gimbal_yaw_deg: np.ndarray
    speed_m_s: np.ndarray
    events: list[tuple[float, str, int]] = field(default_factory=list)
    frame: dict | None = None  # how ENU ties to WGS84, e.g. {"home": mission.home}

    ARRAYS = ("t_s", "east_m", "north_m", "up_m", "yaw_deg", "pitch_deg", "roll_deg",
              "gimbal_pitch_deg", "gimbal_yaw_deg", "speed_m_s")

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if len(self.t_s) else 0.0

    def events_of(self, kind: str) -> list[tuple[float, str, int]]:
        return [e for e in self.events if e[1] == kind]

    def positions_m(self) -> np.ndarray:
        return np.column_stack([self.east_m, self.north_m, self.up_m])

    def save(self, path: str | Path) -> Path:
        """Write an ``.npz`` (arrays plus the events and frame as JSON) atomically."""
        import io

        from uvrsab_gcs.dataset import atomic_write_bytes

        buf = io.BytesIO()
        meta = json.dumps({"events": [list(e) for e in self.events], "frame": self.frame})
        np.savez(buf, meta_json=np.array(meta), **{k: np.asarray(getattr(self, k), float) for k in self.ARRAYS})
        path = Path(path)
        atomic_write_bytes(path, buf.getvalue())
        return path

    @classmethod
    def load(cls, path: str | Path) -> "Trajectory":
        with np.load(Path(path), allow_pickle=False) as z:
            meta = json.loads(str(z["meta_json"]))
            arrays = {k: np.array(z[k]) for k in cls.ARRAYS}
        events = [(float(t), str(k), int(i)) for t, k, i in meta["events"]]
        return cls(**arrays, events=events, frame=meta.get("frame"))

    def interpolate(self, t_s: float) -> dict:
        """Pose at time ``t_s`` (clamped to the trajectory): a dict with the array names as keys."""
        t = np.asarray(self.t_s)
        out = {"t_s": float(np.clip(t_s, t[0], t[-1]))}
        for k in self.ARRAYS[1:]:
            v = np.asarray(getattr(self, k), float)
            if k in ("yaw_deg", "gimbal_yaw_deg"):  # angles wrap
                un = np.degrees(np.unwrap(np.radians(v)))
                out[k] = wrap_deg(float(np.interp(t_s, t, un)))
            else:
                out[k] = float(np.interp(t_s, t, v))
        return out


class TrajectoryRecorder:
    """Collects ``Multicopter`` samples into a ``Trajectory``."""

    def __init__(self):
        self.rows: list[tuple] = []

    def sample(self, t_s: float, c: Multicopter) -> None:
        roll, pitch, yaw = c.attitude_deg()
        self.rows.append((t_s, *c.true_position_m(), yaw, pitch, roll, c.gimbal_pitch_deg, c.gimbal_yaw_deg,
                          c.speed()))

    def trajectory(self, events=(), frame: dict | None = None) -> Trajectory:
        a = np.array(self.rows, float).reshape(-1, 10)
        return Trajectory(*[a[:, i] for i in range(10)], events=list(events), frame=frame)


def waypoint_steps(mission: Mission, dynamics: VehicleDynamics) -> list[Step]:
    """Steps that fly ``mission``'s waypoints in the order ``missions.export.mavlink_items``
    uploads them, so ``fly_waypoints`` flies what the simulated vehicle flies: take-off to the
    first waypoint's height, then for each waypoint the go-to followed (on arrival) by its speed
    change (for the leg leaving it), gimbal pitch, photo and camera action; then return to launch
    and land. ``item_index`` is the waypoint index (-1 for take-off and return)."""
    wps = mission.waypoints
    if not wps:
        return []
    home = _home_enu(mission)
    steps = [Step("takeoff", -1, position_m=(home[0], home[1], max(wps[0].up_m, home[2] + 1.0)))]
    for i, w in enumerate(wps):
        steps.append(Step("goto", i, position_m=(w.east_m, w.north_m, w.up_m), yaw_deg=w.yaw_deg,
                          acceptance_radius_m=w.acceptance_radius_m or dynamics.acceptance_radius_m, hold_s=w.hold_s))
        if w.speed_m_s:
            steps.append(Step("speed", i, value=w.speed_m_s))
        if w.gimbal_pitch_deg is not None:
            steps.append(Step("gimbal", i, value=w.gimbal_pitch_deg))
        if w.photo:
            steps.append(Step("photo", i))
        if w.camera_action == "start_video":
            steps.append(Step("video_start", i))
        elif w.camera_action == "stop_video":
            steps.append(Step("video_stop", i))
        elif w.camera_action == "photo_distance":
            steps.append(Step("trigger_distance", i, value=w.photo_distance_m or 0.0))
        elif w.camera_action == "stop_photo_distance":
            steps.append(Step("trigger_distance", i, value=0.0))
    steps.append(Step("rtl", -1))
    return steps


def _home_enu(mission: Mission) -> tuple[float, float, float]:
    h = mission.home or {}
    return float(h.get("east_m", 0.0)), float(h.get("north_m", 0.0)), float(h.get("up_m", 0.0))


def run_steps(steps: list[Step], home_m, dynamics: VehicleDynamics, dt_s: float = 0.05,
              max_duration_s: float = 36_000.0, frame: dict | None = None, wind: Wind | None = None) -> Trajectory:
    """Fly ``steps`` from the ground at ``home_m`` until landed (in ``wind`` if given); the sampled
    ``Trajectory``."""
    copter = Multicopter(dynamics, position_m=home_m, wind=wind)
    runner = MissionRunner(steps, copter, home_m=home_m)
    rec = TrajectoryRecorder()
    t = 0.0
    rec.sample(t, copter)
    while not runner.finished or runner._mode is not None:
        t += dt_s
        runner.step(dt_s, t)
        rec.sample(t, copter)
        if t > max_duration_s:
            raise RuntimeError(f"mission did not finish within {max_duration_s} s of simulated time")
    return rec.trajectory(runner.events, frame=frame)


def fly_waypoints(mission: Mission, dynamics: VehicleDynamics | None = None, dt_s: float = 0.05,
                  wind: Wind | None = None) -> Trajectory:
    """Fly ``mission`` with the kinematic model: take off from home, visit every waypoint in order
    (speed, yaw or direction of travel, gimbal pitch, photo and video events), return home and land;
    in ``wind`` when given (the trajectory is then the pushed path)."""
    dynamics = dynamics or VehicleDynamics()
    frame = None
    if mission.home and "lat" in mission.home:
        # the ENU origin is the site origin, not home: keep what the mission knows
        frame = {"home": dict(mission.home)}
    return run_steps(waypoint_steps(mission, dynamics), _home_enu(mission), dynamics, dt_s, frame=frame, wind=wind)


__all__ = ["VehicleDynamics", "Wind", "Multicopter", "Step", "MissionRunner", "Trajectory", "TrajectoryRecorder",
           "waypoint_steps", "run_steps", "fly_waypoints", "wrap_deg", "EVENT_KINDS", "asdict"]
