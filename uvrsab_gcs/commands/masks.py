"""``uvrsab roof-mask``, ``nse-mask``, ``stitch``: single-image tools of the roof pipeline."""

import typer

from .common import PASS_THROUGH, not_built


def register(app: typer.Typer) -> None:
    @app.command("roof-mask")
    def roof_mask(
        image: str = typer.Argument(..., help="A nadir image (JPEG, PNG ...)."),
        out: str = typer.Option(..., "--out", help="The mask to write: 8-bit PNG, 255 = roof, 0 = not roof."),
        backend: str = typer.Option("classical", "--backend", help="classical, learned (the shipped model), learned:PATH, or onnx:PATH (a roof segmenter)."),
        tta: bool = typer.Option(False, "--tta", help="Test-time augmentation: 4 rotations x 2 flips averaged."),
        no_clahe: bool = typer.Option(False, "--no-clahe", help="Do not equalise the image (CLAHE) first."),
        distance_m: float = typer.Option(None, "--distance-m", help="Camera height above the roof: report the area C (D/f)^2."),
        camera: str = typer.Option(None, "--camera", help="Camera profile or camera.json for f (with --distance-m)."),
        json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
    ) -> None:
        """Segment the roof nearest the image centre (threshold, optional TTA) and report its area."""
        from ..roof_tools import roof_mask_to_file
        from .common import print_json

        summary = roof_mask_to_file(image, out, {"backend": backend, "tta": tta, "clahe": not no_clahe},
                                    distance_m, camera)
        if json_out:
            print_json(summary)
            return
        area = f", area {summary['area_m2']:.2f} m2 (C (D/f)^2)" if summary["area_m2"] is not None else ""
        print(f"{out}: roof {pixels} px ({100 * summary['roof_fraction']:.1f} % of the image){area}")

    @app.command("nse-mask")
    def nse_mask(
        image: str = typer.Argument(..., help="A nadir image or a roof mosaic (JPEG, PNG ...)."),
        out: str = typer.Option(..., "--out", help="The mask to write: 8-bit PNG of the image's size, 255 = NSE."),
        roof: str = typer.Option(None, "--roof", help="Roof mask PNG (255 = roof); default: the roof segmentation finds it."),
        backend: str = typer.Option("classical", "--backend", help="classical, learned (the shipped model), learned:PATH, or onnx:PATH (a detector or segmenter)."),
        classes: str = typer.Option(None, "--classes", help="With onnx: the model's class names, comma-separated."),
        m_per_px: float = typer.Option(None, "--m-per-px", help="Ground size of a pixel (minimum object area in m2)."),
        json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
    ) -> None:
        """Detect non-structural elements (rooftop objects) inside the roof of a nadir image."""
        import sys

        from ..roof_tools import nse_mask_to_file
        from .common import print_json

        settings = {"backend": backend}
        if classes:
            settings["onnx_classes"] = classes
        summary = nse_mask_to_file(image, out, roof, settings, m_per_px,
                                   warn=lambda m: print(f"warning: {m}", file=sys.stderr))
        if json_out:
            print_json(summary)
            return
        occ = f", {summary['occupancy_pct']:.2f} % of the roof" if summary["occupancy_pct"] is not None else ""
        print(f"{summary['out']}: {summary['objects']} objects, {summary['nse_px']} px{occ} "
              f"(roof: {summary['roof_source']})")

    @app.command()
    def stitch(
        source: str = typer.Argument(..., help="A flight video, or a folder of frames/photos in order."),
        out: str = typer.Option(..., "--out", help="The mosaic to write (PNG); OUT.json gets the frame transforms."),
        log: str = typer.Option(None, "--log", help="Flight log (.tlog, .ulg, .bin, .SRT; a CSV per photo for a "
                                                   "folder): anchors the mosaic on the GPS track and yaw."),
        json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
    ) -> None:
        """Stitch nadir frames of a constant-height flight into one roof mosaic."""
        import sys

        from ..roof_tools import stitch_to_file
        from .common import print_json

        summary = stitch_to_file(source, out, log, warn=lambda m: print(f"warning: {m}", file=sys.stderr))
        if json_out:
            print_json(summary)
            return
        scale = f", {summary['m_per_px'] * 100:.2f} cm/px, anchored" if summary["anchored"] else ", not anchored (pixels)"
        print(f"{summary['out']}: {summary['frames_used']} of {summary['frames_total']} frames, "
              f"{summary['canvas_px'][0]}x{summary['canvas_px'][1]} px{scale}, rmse {summary['rmse_px']:.2f} px"
              + (f"; {summary['mosaics']} separate mosaics: {', '.join(summary['parts'])}" if summary["parts"] else ""))
