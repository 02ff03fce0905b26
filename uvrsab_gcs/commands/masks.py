"""``uvrsab roof-mask``, ``nse-mask``, ``stitch``: single-image tools of the roof pipeline."""

import typer

from .common import PASS_THROUGH, not_built


def register(app: typer.Typer) -> None:
    @app.command("roof-mask")
    def roof_mask(
        image: str = typer.Argument(..., help="A nadir image (JPEG, PNG ...)."),
        out: str = typer.Option(..., "--out", help="The mask to write: 8-bit PNG, 255 = roof, 0 = not roof."),
        backend: str = typer.Option("classical", "--backend", help="classical, or onnx:PATH (a roof segmenter)."),
        tta: bool = typer.Option(False, "--tta", help="Test-time augmentation: 4 rotations x 2 flips averaged."),
        no_clahe: bool = typer.Option(False, "--no-clahe", help="Do not equalise the image (CLAHE) first."),
        distance_m: float = typer.Option(None, "--distance-m", help="Camera height above the roof: report the area C (D/f)^2."),
        camera: str = typer.Option(None, "--camera", help="Camera profile or camera.json for f (with --distance-m)."),
        json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
    ) -> None:
        """Segment the roof nearest the image centre (threshold, optional TTA) and report its area."""
        from pathlib import Path

        import cv2
        import numpy as np

        from ..dataset import atomic_write_bytes
        from ..errors import UserError
        from ..segmentation import roof_segmenter
        from .common import print_json

        image, out = Path(image), Path(out)
        if not image.is_file():
            raise UserError("image not found", image)
        if out.suffix.lower() != ".png":
            raise UserError("the mask is written as PNG: give --out a .png name", out)
        img = cv2.imread(str(image), cv2.IMREAD_COLOR)
        if img is None:
            raise UserError("not a readable image", image)
        if distance_m is not None and distance_m <= 0:
            raise UserError(f"--distance-m must be positive, got {distance_m}")
        seg = roof_segmenter()
        settings = {"backend": backend, "tta": tta, "clahe": not no_clahe}
        mask = seg.roof_mask_image(img, settings)
        ok, buf = cv2.imencode(".png", mask.astype(np.uint8) * 255)
        if not ok:
            raise UserError("could not encode the mask", out)
        atomic_write_bytes(out, buf.tobytes())
        pixels = int(mask.sum())
        summary = {"image": str(image), "out": str(out), "width_px": img.shape[1], "height_px": img.shape[0],
                   "roof_pixels": pixels, "roof_fraction": round(pixels / mask.size, 6), "backend": backend,
                   "tta": tta, "area_m2": None}
        if distance_m is not None:
            from ..camera import load_camera

            f_px = load_camera(camera).focal_px("photo", img.shape[1])
            summary.update({"distance_m": distance_m, "f_px": round(f_px, 3),
                            "area_m2": round(pixels * (distance_m / f_px) ** 2, 3)})
        if json_out:
            print_json(summary)
            return
        area = f", area {summary['area_m2']:.2f} m2 (C (D/f)^2)" if summary["area_m2"] is not None else ""
        print(f"{out}: roof {pixels} px ({100 * summary['roof_fraction']:.1f} % of the image){area}")

    @app.command("nse-mask", context_settings=PASS_THROUGH)
    def nse_mask(ctx: typer.Context) -> None:
        """Detect non-structural elements (rooftop objects) in a nadir image."""
        not_built("nse-mask", "NSE detection comes with the analysis stages")

    @app.command(context_settings=PASS_THROUGH)
    def stitch(ctx: typer.Context) -> None:
        """Stitch nadir frames of a constant-height flight into one roof mosaic."""
        not_built("stitch", "stitching comes with the analysis stages")
