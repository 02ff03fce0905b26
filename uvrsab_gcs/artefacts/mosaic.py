"""The roof mosaic (``stitch/mosaic.json`` with ``stitch/mosaic.png`` and the roof on it).

Written by the ``stitch`` stage, read by ``nse``, ``roof_layout``, ``roof_area`` and the ``uvrsab
stitch`` tool. The JSON holds, per frame, the 2x3 canvas-from-frame transform, the mosaic's metres
per pixel and the ENU of the canvas (``enu_from_canvas``: east = a x + c, north = d y + f), the
mosaics of a broken chain (``mosaics``, ``breaks``) and where the roof on the mosaic came from
(``roof_source``, ``roof_measured``, ``roof_mask``: the roof mask PNG or null). The binary parts:
``IMAGE`` (BGR, the largest mosaic; the others ``stitch/mosaic_partN.png``) and ``ROOF_MASK``
(255 = roof), written only from the ``roof_mask`` stage's measured masks.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..stages import Figure, MeasurementUnavailable
from .base import JsonArtefact


@dataclass
class Mosaic(JsonArtefact):
    FILE = "stitch/mosaic.json"
    KIND = "uvrsab.mosaic"
    SCHEMA = 1
    STAGE = "stitch"
    IMAGE: ClassVar[str] = "stitch/mosaic.png"
    ROOF_MASK: ClassVar[str] = "stitch/roof_mask.png"

    anchored: bool
    units: str  # "m" (anchored on the GPS track) or "px"
    gsd_m: float | None
    gsd_measured: bool  # False: the altitude's prior (see ``gsd_figure``)
    m_per_px: float | None
    canvas_px: list[int]
    origin_enu_m: list[float] | None
    enu_from_canvas: list[list[float]] | None
    frames_total: int
    frames_used: int
    frames_left_out: list[int]
    mosaics: list[dict]  # per mosaic: image, frames, canvas_px, units, m_per_px (and its ENU when anchored)
    breaks: list[dict]  # {"i", "j", "reason"}
    rmse_px: float
    gps_residual_m: float | None
    pairs: dict
    timing: dict
    notes: list[str]
    # the stage adds these (the ``uvrsab stitch`` tool's in-memory mosaic has none)
    frames: list[dict] = dataclasses.field(default_factory=list)  # file, index, mosaic, canvas_from_frame
    roof_source: str = ""
    roof_measured: bool = False
    roof_mask: str | None = None
    roof_threshold: float = 0.5

    @staticmethod
    def image_name(q: int) -> str:
        """The file of mosaic ``q`` (0: the largest)."""
        return Mosaic.IMAGE if q == 0 else f"stitch/mosaic_part{q + 1}.png"

    def save(self, ds, by: str | None = None, images: list[np.ndarray] | None = None,
             roof: np.ndarray | None = None):
        """The mosaics' images (``images``, largest first), the roof mask (``roof``, bool; without
        one a roof mask of an earlier run is removed: it is not this mosaic's) and the JSON."""
        by = by or self.STAGE
        for q, image in enumerate(images or []):
            ds.write_image(self.image_name(q), image, by=by)
        if roof is not None:
            ds.write_image(self.ROOF_MASK, (np.asarray(roof) > 0).astype(np.uint8) * 255, by=by)
        elif images is not None:
            ds.path(self.ROOF_MASK).unlink(missing_ok=True)
        return super().save(ds, by=by)

    @classmethod
    def read_image(cls, ds, q: int = 0) -> np.ndarray:
        import cv2

        return ds.read_image(cls.image_name(q), cv2.IMREAD_COLOR)

    def measured_roof(self, ds, stage: str) -> np.ndarray:
        """The measured roof on the mosaic (bool, the mosaic's size) for a stage that measures on
        it; ``MeasurementUnavailable`` with what to run when stitch wrote none (no roof masks) or
        it is empty."""
        return measured_roof(ds, self.roof_measured, self.roof_source, stage)

    def gsd_figure(self) -> Figure:
        return gsd_figure({"gsd_m": self.gsd_m, "gsd_measured": self.gsd_measured})

    def area_provenance(self) -> dict:
        return mosaic_area_provenance({"gsd_measured": self.gsd_measured})


def measured_roof(ds, measured: bool, roof_source: str | None, stage: str) -> np.ndarray:
    """See ``Mosaic.measured_roof``."""
    import cv2

    fix = (f"run the roof_mask stage before stitch: uvrsab analyze {ds.root} --stage roof_mask --stage stitch "
           f"--stage {stage}")
    if not measured or not ds.has(Mosaic.ROOF_MASK):
        why = roof_source or "no roof masks"
        raise MeasurementUnavailable(f"no measured roof on the mosaic ({why})", fix)
    roof = ds.read_image(Mosaic.ROOF_MASK, cv2.IMREAD_GRAYSCALE) > 127
    if not roof.any():
        raise MeasurementUnavailable(f"no roof on the mosaic: {Mosaic.ROOF_MASK} is empty (the roof masks fused to "
                                     "no roof)", fix + " (look at the masks in masks/roof_mask)")
    return roof


def gsd_figure(info: dict[str, Any]) -> Figure:
    """The mosaic's metres per pixel at the roof: measured (GPS metres over image pixels), or, when
    the flight did not measure it, assumed from the altitude above take-off and the focal length."""
    value = None if info.get("gsd_m") is None else round(info["gsd_m"], 5)
    if info.get("gsd_measured", True) or value is None:
        return Figure(value, "m/px", "measured ground-sampling distance at the roof (GPS metres over image pixels)")
    return Figure(value, "m/px", "ground-sampling distance assumed from the altitude (not measured: too few "
                  "tracked pairs)", provenance="assumed",
                  source="median height above take-off / focal length (the roof is nearer: too coarse)")


def mosaic_area_provenance(info: dict[str, Any]) -> dict:
    """``Figure`` keywords for an area counted on the mosaic: measured when its scale was measured,
    else assumed (the altitude's GSD, see ``gsd_figure``)."""
    if info.get("gsd_measured", True):
        return {}
    return {"provenance": "assumed", "source": "the mosaic's scale is the altitude's GSD, not measured"}
