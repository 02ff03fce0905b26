"""``uvrsab sim``: the simulated vehicle, replay of recorded flights, synthetic flights."""

import typer


sim_app = typer.Typer(help="Simulated vehicle, replay of recorded flights, synthetic flights with ground truth.",
                      no_args_is_help=True)


@sim_app.command()
def vehicle(
    connect: str = typer.Option("udpout://127.0.0.1:14540", "--connect",
                                help="MAVSDK connection URL towards the ground station "
                                     "(the GCS listens with udpin://0.0.0.0:14540)"),
    home: str = typer.Option(None, "--home", help="LAT,LON,ALT_AMSL of home (default: the demo site)"),
    speedup: float = typer.Option(1.0, "--speedup", help="simulated seconds per real second"),
    truth: str = typer.Option(None, "--truth", help="write the true trajectory here (.npz)"),
    gps_noise_m: float = typer.Option(0.3, "--gps-noise-m", help="GPS horizontal noise (1 sigma, m)"),
    baro_noise_m: float = typer.Option(0.15, "--baro-noise-m", help="barometer altitude noise (1 sigma, m)"),
    seed: int = typer.Option(0, "--seed", help="noise seed"),
    wind_m_s: float = typer.Option(0.0, "--wind-m-s", help="mean wind speed (m/s; its direction drawn from --seed); "
                                   "the vehicle is pushed off its path and tilts into it"),
    gust_m_s: float = typer.Option(0.0, "--gust-m-s", help="wind gusts, RMS per horizontal axis (m/s)"),
    transfer_timeout_s: float = typer.Option(None, "--transfer-timeout-s",
                                             help="MAVSDK's per-step timeout (default 0.5 s)"),
) -> None:
    """Run a simulated MAVLink multicopter that flies uploaded missions."""
    from simlogs.demo_site import DEMO_ORIGIN
    from simlogs.vehicle import NoiseModel, SimVehicle, run_vehicle_forever
    from uvrsab_gcs.errors import UserError
    from uvrsab_gcs.link import check_url

    from .common import parse_lat_lon_alt

    check_url(connect)
    if speedup <= 0:
        raise UserError(f"--speedup must be positive, got {speedup}")
    if gps_noise_m < 0 or baro_noise_m < 0 or wind_m_s < 0 or gust_m_s < 0:
        raise UserError("noise levels and wind speeds must not be negative")
    wind = None
    if wind_m_s > 0 or gust_m_s > 0:
        from dataclasses import replace

        from simlogs.noise import NO_NOISE, draw_field_terms, wind_of

        calm = replace(NO_NOISE, wind_min_m_s=wind_m_s, wind_max_m_s=wind_m_s, wind_gust_sigma_m_s=gust_m_s)
        wind = wind_of(calm, draw_field_terms(calm, seed, 1280))
    home_lla = parse_lat_lon_alt(home, "--home") if home else (DEMO_ORIGIN.lat0_deg, DEMO_ORIGIN.lon0_deg,
                                                                DEMO_ORIGIN.alt0_m)
    v = SimVehicle(connect, home=home_lla, speedup=speedup, truth_path=truth,
                   noise=NoiseModel(gps_noise_m=gps_noise_m, baro_noise_m=baro_noise_m, seed=seed),
                   transfer_timeout_s=transfer_timeout_s, wind=wind)
    print(f"simulated vehicle: {listening_words(connect)}; home {home_lla[0]:.6f}, {home_lla[1]:.6f}, "
          f"{home_lla[2]:.1f} m AMSL; {speedup:g}x real time; Ctrl-C stops it", flush=True)
    run_vehicle_forever(v)


def listening_words(url: str) -> str:
    """Where a vehicle on MAVSDK connection URL ``url`` can be reached, in words."""
    from ..link.mavlink_adapter import split_url

    scheme, rest = split_url(url)
    if scheme == "udpout":
        return f"sending to a ground station at {rest} (connect it with udpin://{rest})"
    if scheme == "tcpout":
        return f"connecting to a ground station at {rest}"
    if scheme == "serial":
        return f"on the serial port {rest}"
    return f"listening on {rest} ({scheme})"


@sim_app.command()
def replay(
    log: str = typer.Argument(..., help="a recorded flight: .tlog, PX4 .ulg or ArduPilot DataFlash .bin"),
    connect: str = typer.Option("udpout://127.0.0.1:14540", "--connect",
                                help="MAVSDK connection URL towards the ground station"),
    speed: float = typer.Option(1.0, "--speed", help="playback speed (2 = twice as fast)"),
    json_out: bool = typer.Option(False, "--json", help="print what was sent as JSON"),
) -> None:
    """Play a recorded flight log back as a live MAVLink vehicle."""
    from simlogs.replay import replay_log

    from .common import print_json

    result = replay_log(log, connect, speed=speed)
    if json_out:
        print_json(result)
    else:
        print(f"replayed {result['messages_sent']} messages of {result['log']} in {result['duration_s']:.1f} s")


@sim_app.command()
def flight(
    site: str = typer.Option(..., "--site", help="site file (GeoJSON or KML), or 'demo' for the built-in demo site"),
    mode: str = typer.Option(..., "--mode", help="capture mode: roof, frontal or in-between"),
    building: list[str] = typer.Option(..., "--building", "-b", help="building name; give twice for a pair"),
    out: str = typer.Option(..., "--out", help="output folder (must not exist or be empty)"),
    fps: float = typer.Option(10.0, "--fps", help="video frame rate"),
    resolution: str = typer.Option("1280x720", "--resolution", help="video size WIDTHxHEIGHT"),
    noise: str = typer.Option("default", "--noise",
                              help="noise model: default (a consumer drone's telemetry and sensor noise), none, "
                                   "field (what real drone video has: a true camera off its nominal profile, lens "
                                   "distortion, rolling shutter, motion blur, codec loss, gimbal tilt and jitter, "
                                   "wind, GPS multipath; the truth in truth.json) or a JSON file of noise terms"),
    seed: int = typer.Option(0, "--seed", help="random seed (same seed, same files)"),
    camera: str = typer.Option("sim_720p", "--camera", help="camera profile or camera.json"),
    depth: bool = typer.Option(False, "--depth", help="also write per-frame depth (frames_truth/depth/*.npy)"),
    labels: bool = typer.Option(False, "--labels", help="also write per-frame labels (frames_truth/labels/*.png)"),
    no_shadows: bool = typer.Option(False, "--no-shadows", help="render without sun shadows (faster)"),
    sun: str = typer.Option("135,55", "--sun", help="sun direction AZIMUTH,ELEVATION in degrees (azimuth "
                            "clockwise from north)"),
    max_frames: int = typer.Option(0, "--max-frames", help="render only the first N frames (0: all)"),
    vegetation: str = typer.Option("auto", "--vegetation",
                                   help="auto: the site's trees and shrubs, else some generated in and at the "
                                        "ends of each pair's gap; none: no vegetation"),
    nse: str = typer.Option("default", "--nse",
                            help="rooftop objects: default (the site's nse lists, else generated on flat roofs), "
                                 "none, or a JSON file {BUILDING: [{kind, center_m, size_m, yaw_deg}]}"),
    mission: str = typer.Option(None, "--mission", help="fly this mission.json instead of planning one"),
    trajectory: str = typer.Option(None, "--trajectory",
                                   help="render along this flown trajectory (.npz, e.g. the simulated vehicle's) "
                                        "instead of the kinematic playback"),
    json_: bool = typer.Option(False, "--json", help="print the summary as one JSON object"),
) -> None:
    """Plan, fly and render a synthetic flight with ground truth."""
    import sys

    from simlogs.noise import load_noise
    from simlogs.synthetic import FlightSettings, parse_resolution, synthetic_flight
    from ..errors import UserError
    from .common import print_json

    if mode not in ("roof", "frontal", "in-between"):
        raise UserError(f"--mode must be roof, frontal or in-between, not {mode!r}")
    if max_frames < 0:
        raise UserError("--max-frames must be 0 (all) or positive")
    if vegetation not in ("auto", "none"):
        raise UserError(f"--vegetation must be auto or none, not {vegetation!r}")
    width, height = parse_resolution(resolution)
    try:
        sun_az, sun_el = (float(x) for x in sun.split(","))
    except ValueError:
        raise UserError(f"--sun takes AZIMUTH,ELEVATION in degrees, got {sun!r}") from None
    load_noise(noise)  # a bad --noise fails before any planning
    settings = FlightSettings(fps=fps, width_px=width, height_px=height, camera=camera, seed=seed,
                              shadows=not no_shadows, sun_azimuth_deg=sun_az, sun_elevation_deg=sun_el,
                              write_depth=depth, write_labels=labels,
                              max_frames=max_frames or None, vegetation=vegetation, nse=nse)

    def progress(stage: str, k: int, total: int) -> None:
        if not json_ and (k == total or k % 25 == 0):
            print(f"{stage}: frame {k}/{total}", file=sys.stderr, flush=True)

    summary = synthetic_flight(None if site == "demo" else site, mode, building, out, settings, noise, progress,
                               mission=mission, trajectory=trajectory)
    summary["noise"] = noise
    if json_:
        print_json(summary)
    else:
        gaps = ", ".join(f"{'/'.join(p['buildings'])} gap {p['gap_m']:.3f} m" for p in summary["truth"]["pairs"])
        print(f"wrote {summary['out']}: {summary['frames']} frames at {fps:g} fps ({width}x{height}), "
              f"flight {summary['duration_s']:.0f} s, {summary['tlog_messages']} tlog messages"
              + (f"; truth: {gaps}" if gaps else ""))


def register(app: typer.Typer) -> None:
    app.add_typer(sim_app, name="sim")
