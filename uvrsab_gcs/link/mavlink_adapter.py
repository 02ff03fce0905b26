"""The one place that knows MAVSDK's and MAVLink's particulars.

* The private MAVSDK calls the Python binding does not expose (the command/transfer timeout,
  the heartbeat ``type`` of a component, sending a message without waiting, destroying a plugin
  handle), checked against the installed version range (``MAVSDK_REQUIREMENT``, the same as
  ``pyproject.toml``'s; ``tests/test_mavlink_adapter.py`` checks both).
* MAVSDK's own log lines, sent to Python logging, with the noise that is not the operator's
  concern kept at debug level.
* MAVLink numbers from pymavlink's constants (``mav.MAV_CMD_NAV_WAYPOINT`` ...).
* The one PX4 / ArduPilot flight-mode table: names of a HEARTBEAT's custom mode, PX4's custom
  mode of a name, PX4's ``nav_state`` (ULog) as a name.
* Whether a failed MAVSDK request is worth another try, from its result code.
* Connection URLs: MAVSDK's schemes checked, and the same URL as a pymavlink connection string.
"""

from __future__ import annotations

import ctypes
import logging

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from ..errors import UserError

MAVSDK_REQUIREMENT = ">=4.1,<5"  # the range the private calls below are known to work with

# --- MAVSDK's private corners --------------------------------------------------------------------


def _lib():
    from mavsdk.cmavsdk_loader import _cmavsdk_lib

    return _cmavsdk_lib


def set_mavsdk_timeout(mavsdk, timeout_s: float) -> None:
    """MAVSDK's timeout for command acks and mission-transfer steps (its default is 0.5 s; a
    shorter one recovers faster from lost packets on a fast link such as loopback)."""
    lib = _lib()
    lib.mavsdk_set_timeout_s.argtypes = [ctypes.c_void_p, ctypes.c_double]
    lib.mavsdk_set_timeout_s.restype = None
    lib.mavsdk_set_timeout_s(mavsdk._mavsdk._handle, float(timeout_s))


def set_mav_type(config, mav_type: int) -> None:
    """Heartbeat ``type`` of a component's configuration (the binding has no setter for it)."""
    lib = _lib()
    lib.mavsdk_configuration_set_mav_type.argtypes = [ctypes.c_void_p, ctypes.c_uint8]
    lib.mavsdk_configuration_set_mav_type.restype = None
    lib.mavsdk_configuration_set_mav_type(config._handle, int(mav_type))


def send_now(direct_server, name: str, fields_json: str) -> None:
    """Send one message through a ``MavlinkDirectServerAsync`` at once (its synchronous plugin
    queues it without a round trip through the event loop)."""
    from mavsdk.plugins.mavlink_direct_server import MavlinkMessage

    direct_server._plugin.send_message(MavlinkMessage(name, 0, 0, 0, 0, fields_json))


def destroy_plugin(plugin) -> None:
    """Release the C handle behind an asyncio plugin wrapper (errors on the way out ignored)."""
    inner = getattr(plugin, "_plugin", plugin)
    try:
        inner.destroy()
    except Exception:
        pass


# --- MAVSDK's log ----------------------------------------------------------------------------

_log = logging.getLogger("uvrsab.mavsdk")
_quiet = False
# MAVSDK lines about its own internals, not about the vehicle: never shown to the operator
NOT_THE_OPERATORS_CONCERN = ("Dropping subscription callbacks",)


def _mavsdk_levels() -> dict:
    from mavsdk.logging import LogLevel

    return {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.DEBUG, LogLevel.WARN: logging.INFO,
            LogLevel.ERROR: logging.WARNING}


def on_mavsdk_log(level, message, file=None, line=None) -> bool:
    """Where one MAVSDK log line goes: ``uvrsab.mavsdk`` at its level, internals at debug."""
    message = str(message)
    py_level = _mavsdk_levels().get(level, logging.INFO)
    if any(message.startswith(noise) for noise in NOT_THE_OPERATORS_CONCERN):
        py_level = logging.DEBUG
    _log.log(py_level, "%s", message)
    return True  # handled: MAVSDK prints nothing itself


def quiet_mavsdk() -> None:
    """Send MAVSDK's own log lines to Python logging (``uvrsab.mavsdk``) instead of stdout, so
    that ``--json`` output stays clean; warnings and errors still reach the log."""
    global _quiet
    if _quiet:
        return
    from mavsdk.logging import log_subscribe

    log_subscribe(on_mavsdk_log)
    _quiet = True


# --- results ---------------------------------------------------------------------------------

RETRYABLE_RESULTS = ("TIMEOUT",)  # a transfer step that went unanswered: lost packets, try again


def result_name(exc: BaseException) -> str | None:
    """The result code name of a MAVSDK error (``MissionRawError.result`` ...), None if it has none."""
    result = getattr(exc, "result", None)
    return getattr(result, "name", None) if result is not None else None


def is_retryable(result: str | None) -> bool:
    """Whether a request that failed with this result code may be sent again."""
    return result in RETRYABLE_RESULTS


# --- flight modes ----------------------------------------------------------------------------

PX4_MAIN_MODES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED", 8: "RATTITUDE"}
PX4_AUTO = 4  # main mode of PX4's automatic sub-modes
PX4_AUTO_MODES = {1: "READY", 2: "TAKEOFF", 3: "HOLD", 4: "MISSION", 5: "RETURN_TO_LAUNCH", 6: "LAND",
                  8: "FOLLOW_ME", 9: "PRECLAND"}
# PX4's vehicle_status.nav_state (in a ULog) as a mode name
PX4_NAV_STATES = {0: "MANUAL", 1: "ALTCTL", 2: "POSCTL", 3: "MISSION", 4: "HOLD", 5: "RETURN_TO_LAUNCH",
                  10: "ACRO", 14: "OFFBOARD", 15: "STABILIZED", 17: "TAKEOFF", 18: "LAND", 19: "FOLLOW_ME",
                  20: "PRECLAND"}
# modes in which the vehicle is already coming home or down (PX4 and ArduPilot names)
RETURNING_MODES = ("RETURN_TO_LAUNCH", "LAND", "RTL")


def px4_mode_name(main: int, sub: int) -> str:
    """PX4's name of a (main mode, sub mode) pair."""
    if main == PX4_AUTO:
        return PX4_AUTO_MODES.get(sub, f"AUTO({sub})")
    return PX4_MAIN_MODES.get(main, f"MODE({main})")


def px4_custom_mode(name: str) -> int:
    """PX4's HEARTBEAT ``custom_mode`` of a mode name (main mode in bits 16-23, sub mode in 24-31)."""
    for sub, n in PX4_AUTO_MODES.items():
        if n == name:
            return (PX4_AUTO << 16) | (sub << 24)
    for main, n in PX4_MAIN_MODES.items():
        if n == name:
            return main << 16
    raise ValueError(f"no PX4 flight mode named {name!r}")


def px4_nav_state_custom_mode(nav_state: int) -> int:
    """The HEARTBEAT ``custom_mode`` of a PX4 ``nav_state`` (unknown ones: HOLD)."""
    return px4_custom_mode(PX4_NAV_STATES.get(int(nav_state), "HOLD"))


def flight_mode_name(autopilot: int, base_mode: int, custom_mode: int, vehicle_type: int = 2) -> str:
    """The flight mode of a HEARTBEAT as a short upper-case name (PX4 or ArduPilot)."""
    if autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA:
        mapping = mavutil.mode_mapping_bynumber(vehicle_type) or {}
        return str(mapping.get(custom_mode, f"MODE({custom_mode})")).upper()
    if not base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return "UNKNOWN"
    return px4_mode_name((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


# --- connection URLs -------------------------------------------------------------------------

SCHEMES = ("udpin", "udpout", "tcpin", "tcpout", "serial", "udp", "tcp")
PYMAVLINK_SCHEMES = {"udpout": "udpout", "udpin": "udpin", "udp": "udpin", "tcpout": "tcp", "tcp": "tcp",
                     "tcpin": "tcpin"}


def split_url(url: str) -> tuple[str, str]:
    """(scheme, the rest) of a MAVSDK connection URL, or a ``UserError`` naming what is wrong."""
    scheme, sep, rest = url.partition("://")
    if not sep or scheme not in SCHEMES or not rest:
        raise UserError(f"connection URL {url!r} is not one of {', '.join(s + '://' for s in SCHEMES)}"
                        " (e.g. udpin://0.0.0.0:14540, serial:///dev/ttyUSB0:57600)")
    return scheme, rest


def check_url(url: str) -> str:
    """The MAVSDK connection URL, or a ``UserError`` naming what is wrong with it."""
    split_url(url)
    return url


def pymavlink_url(url: str) -> tuple[str, int | None]:
    """A MAVSDK connection URL as a pymavlink connection string (and baud rate for serial)."""
    scheme, rest = split_url(url)
    if scheme == "serial":
        dev, _, baud = rest.rpartition(":")
        if not dev or not baud.isdigit():
            raise UserError(f"serial URL {url!r} needs a device and a baud rate: serial:///dev/ttyUSB0:57600")
        return dev, int(baud)
    return f"{PYMAVLINK_SCHEMES[scheme]}:{rest}", None
