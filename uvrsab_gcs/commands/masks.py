"""``uvrsab roof-mask``, ``nse-mask``, ``stitch``: single-image tools of the roof pipeline."""

import typer

from .common import PASS_THROUGH, not_built


def register(app: typer.Typer) -> None:
    @app.command("roof-mask", context_settings=PASS_THROUGH)
    def roof_mask(ctx: typer.Context) -> None:
        """Segment the roof in a nadir image (TTA, threshold) and report its area."""
        not_built("roof-mask", "roof segmentation comes with the analysis stages")

    @app.command("nse-mask", context_settings=PASS_THROUGH)
    def nse_mask(ctx: typer.Context) -> None:
        """Detect non-structural elements (rooftop objects) in a nadir image."""
        not_built("nse-mask", "NSE detection comes with the analysis stages")

    @app.command(context_settings=PASS_THROUGH)
    def stitch(ctx: typer.Context) -> None:
        """Stitch nadir frames of a constant-height flight into one roof mosaic."""
        not_built("stitch", "stitching comes with the analysis stages")
