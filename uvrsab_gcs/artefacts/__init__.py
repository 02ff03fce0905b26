"""Typed artefacts: what stages, the report, the TUI, batch and the demo pass through the flight
dataset, one small module per kind (see ``base``)."""

from .base import ArtefactError, JsonArtefact

__all__ = ["ArtefactError", "JsonArtefact"]
from .mosaic import Mosaic  # noqa: E402
__all__ += ["Mosaic"]
from .nse_objects import NseObjects  # noqa: E402
__all__ += ["NseObjects"]
from .occupancy import LayoutObject, Occupancy  # noqa: E402
__all__ += ["LayoutObject", "Occupancy"]
from .roof_masks import RoofMaskFrame, RoofMasks  # noqa: E402
__all__ += ["RoofMaskFrame", "RoofMasks"]
from .roof_areas import RoofAreas, RoofPlan  # noqa: E402
__all__ += ["RoofAreas", "RoofPlan"]
