"""``uvrsab tui --sim``: the built-in simulated vehicle on loopback, at the demo site's home."""

from __future__ import annotations

import subprocess

from ..link.relay import free_udp_port


def demo_home() -> tuple[float, float, float]:
    """Home for the simulated vehicle: the demo site's origin (lat, lon, ground altitude AMSL)."""
    from simlogs.demo_site import DEMO_ORIGIN

    # a little south of the pair, on open ground, so take-off is clear of the buildings
    lat, lon, alt = DEMO_ORIGIN.to_wgs84(0.0, -25.0, 0.0)
    return float(lat), float(lon), float(alt)


def start_sim(speedup: float = 4.0, truth_path=None):
    """Start the simulated vehicle; returns (process handle, the URL the ground station connects to).
    ``truth_path``: where the vehicle writes its true trajectory (after each landing), which the
    Process screen renders the flight along."""
    from simlogs.vehicle import start_sim_vehicle_process

    port = free_udp_port()
    gcs_url = f"udpin://127.0.0.1:{port}"
    vehicle_url = f"udpout://127.0.0.1:{port}"
    proc = start_sim_vehicle_process(vehicle_url, demo_home(), speedup, truth_path=truth_path)
    return proc, gcs_url


def stop_sim(proc) -> None:
    """Stop the simulated vehicle process (no error when it is gone already)."""
    proc.terminate()
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
