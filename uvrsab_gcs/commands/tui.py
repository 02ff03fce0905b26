"""``uvrsab tui``: the Textual ground station."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer


def register(app: typer.Typer) -> None:
    @app.command()
    def tui(
        site: Optional[Path] = typer.Option(None, "--site", help="Site file to open (GeoJSON or KML)."),
        sim: bool = typer.Option(False, "--sim", help="Start the built-in simulated vehicle on loopback and "
                                                      "open the demo site on the Plan screen."),
        connect: Optional[str] = typer.Option(None, "--connect", help="Connection URL for the Fly screen "
                                                                      "(default: the last one used)."),
        camera: Optional[str] = typer.Option(None, "--camera", help="Camera profile or camera.json."),
        tlog_dir: Path = typer.Option(Path("flights"), "--tlog-dir", help="Where flights are recorded (.tlog)."),
        speedup: float = typer.Option(4.0, "--speedup", help="With --sim: how much faster than real time "
                                                             "the simulated vehicle flies."),
    ) -> None:
        """Open the Textual ground station (--sim: with the built-in simulated vehicle and demo site)."""
        import os

        os.environ.setdefault("GLOG_minloglevel", "2")  # pycolmap's log lines would land on the screen
        from ..errors import UserError
        from ..tui import build_app
        from ..tui.sim import start_sim

        sim_process = sim_url = notice = truth = None
        if sim:
            truth = (tlog_dir / "sim-vehicle-truth.npz").resolve()  # the vehicle's true path, for the render
            truth.parent.mkdir(parents=True, exist_ok=True)
            try:
                sim_process, sim_url = start_sim(speedup, truth_path=truth)
            except UserError as exc:  # plan without a vehicle; the Fly screen says why
                notice = f"no simulated vehicle: {exc}"
        try:
            gcs = build_app(site_path=site, demo=sim and site is None, url=connect or sim_url,
                            sim_url=sim_url, sim_process=sim_process, tlog_dir=tlog_dir, camera=camera,
                            notice=notice)
            gcs.sim_truth_path = truth
            from ..tui.pictures import prepare

            prepare()  # textual-image asks the terminal what it can show before the app starts
            gcs.run()
        finally:
            if sim_process is not None:
                from ..tui.sim import stop_sim

                stop_sim(sim_process)
