"""``uvrsab calibrate``: a calibrated camera file from a video or photos of a chessboard or ChArUco board."""

from __future__ import annotations

from pathlib import Path

import typer

from .common import print_json


def register(app: typer.Typer) -> None:
    @app.command()
    def calibrate(
        source: Path = typer.Argument(..., help="a video, a photo or a folder of photos of the board"),
        board: str = typer.Option(..., "--board", help="chessboard:COLSxROWS:SQUARE_M (inner corners, e.g. "
                                                       "chessboard:9x6:0.025) or charuco:COLSxROWS:SQUARE_M:"
                                                       "MARKER_M[:DICT] (squares; DICT default DICT_6X6_250)"),
        out: Path = typer.Option(..., "--out", help="the camera file to write (e.g. camera.json)"),
        camera: str = typer.Option(None, "--camera", help="the camera's profile (or camera file): its sensor "
                                                          "size gives the focal length in mm too"),
        frames: int = typer.Option(60, "--frames", min=1, help="video frames looked at, sampled evenly"),
        min_views: int = typer.Option(5, "--min-views", min=3, help="refuse with fewer views of the board"),
        max_error_px: float = typer.Option(2.0, "--max-error-px", min=0.0,
                                           help="refuse a calibration whose RMS reprojection error is larger"),
        k3: bool = typer.Option(False, "--k3", help="fit the radial k3 too (fixed at 0 otherwise: it overfits "
                                                    "a few views)"),
        name: str = typer.Option(None, "--name", help="the camera's name in the file"),
        json_out: bool = typer.Option(False, "--json", help="print the camera file as JSON"),
    ) -> None:
        """Calibrate a camera from views of a board (OpenCV) and write a calibrated camera file
        for `uvrsab ingest --camera FILE`."""
        from ..calibrate import calibrate as run

        d = run(source, board, out, camera=camera, max_frames=frames, min_views=min_views,
                max_error_px=max_error_px, fit_k3=k3, name=name)
        if json_out:
            print_json(d)
            return
        c = d["calibration"]
        k = d["distortion"]
        mm = f" ({d['focal_length_mm']:.3f} mm)" if d.get("focal_length_mm") else ""
        sigma = c["sigma"].get("fx")
        typer.echo(f"{out}: focal {d['focal_length_px']:.1f}" + (f" +- {sigma:.1f}" if sigma else "") + f" px{mm}, "
                   f"principal point ({d['principal_point_px'][0]:.1f}, {d['principal_point_px'][1]:.1f}) px, "
                   f"k1 {k[0]:+.4f} k2 {k[1]:+.4f} p1 {k[2]:+.5f} p2 {k[3]:+.5f} k3 {k[4]:+.4f}; "
                   f"reprojection error {d['reprojection_error_px']:.3f} px over {c['frames_used']} of "
                   f"{c['frames_tried']} frames ({d['image_width_px']}x{d['image_height_px']} px)")
