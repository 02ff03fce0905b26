"""``uvrsab sim``: the simulated vehicle, replay of recorded flights, synthetic flights."""

import typer

from .common import PASS_THROUGH, not_built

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
    if gps_noise_m < 0 or baro_noise_m < 0:
        raise UserError("noise levels must not be negative")
    home_lla = parse_lat_lon_alt(home, "--home") if home else (DEMO_ORIGIN.lat0_deg, DEMO_ORIGIN.lon0_deg,
                                                                DEMO_ORIGIN.alt0_m)
    v = SimVehicle(connect, home=home_lla, speedup=speedup, truth_path=truth,
                   noise=NoiseModel(gps_noise_m=gps_noise_m, baro_noise_m=baro_noise_m, seed=seed))
    run_vehicle_forever(v)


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


@sim_app.command(context_settings=PASS_THROUGH)
def flight(ctx: typer.Context) -> None:
    """Plan, fly and render a synthetic flight with ground truth."""
    not_built("sim flight", "synthetic flights are issue 7")


def register(app: typer.Typer) -> None:
    app.add_typer(sim_app, name="sim")
