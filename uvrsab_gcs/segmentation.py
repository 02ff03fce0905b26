"""The roof segmentation interface: how the host (the CLI, the TUI) and other stages ask for a roof
without importing a plugin by name.

A stage that segments roofs (the project's own is ``roof_mask`` in ``plugins/roof_mask``) offers
two methods; the host finds it with ``roof_segmenter()`` (through ``discover_stages``)::

    seg = roof_segmenter()                       # the installed "roof_mask" stage
    prob = seg.segment_image(image_bgr)          # float32 (H, W) in [0, 1], the roof probability
    mask = seg.roof_mask_image(image_bgr)        # bool (H, W): the one roof (see below)

``segment_image(image_bgr, settings=None, prior=None, camera=None, exclude=None)``
    ``image_bgr``: 8-bit BGR (H, W, 3). ``settings``: the stage's ``Settings`` instance, a dict of
    its fields, or None for the defaults (backend, TTA, CLAHE ...). ``prior``: optional bool or
    uint8 (H, W) mask of where the roof is expected (e.g. the site footprint projected into the
    frame with the synced pose); it seeds and bounds the search, it is never the answer. Without a
    prior the roof nearest the image centre is segmented. ``camera``: optional ``(K, distortion)``
    so the image is undistorted before segmentation (the result is in the input's pixel grid).
    ``exclude``: optional bool (H, W) mask of certain background (e.g. the other buildings'
    footprints, eroded, so a neighbouring roof of the same colour is not taken).
    Returns the roof probability, float32 (H, W) in [0, 1]; threshold at 0.5. (The roof_mask
    stage also takes ``margin_px``: how far the prior may be off, in pixels.)

``roof_mask_image(image_bgr, settings=None, prior=None, camera=None, exclude=None)``
    The same, thresholded and cleaned: a bool (H, W) mask of the single roof region (the one
    overlapping ``prior`` most, else the one nearest the centre), small holes filled. Raises
    ``UserError`` when no roof is found.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from .errors import UserError

ROOF_STAGE = "roof_mask"


@runtime_checkable
class RoofSegmenter(Protocol):
    def segment_image(self, image_bgr: np.ndarray, settings: Any = None, prior: np.ndarray | None = None,
                      camera: tuple[np.ndarray, Any] | None = None, exclude: np.ndarray | None = None) -> np.ndarray:
        """Roof probability, float32 (H, W) in [0, 1]."""

    def roof_mask_image(self, image_bgr: np.ndarray, settings: Any = None, prior: np.ndarray | None = None,
                        camera: tuple[np.ndarray, Any] | None = None, exclude: np.ndarray | None = None) -> np.ndarray:
        """Bool (H, W) mask of the one roof."""


def roof_segmenter(name: str = ROOF_STAGE) -> RoofSegmenter:
    """The installed stage ``name`` as a ``RoofSegmenter``; ``UserError`` when it is missing."""
    from .stages import discover_stages

    stages, broken = discover_stages()
    stage = stages.get(name)
    if stage is None:
        why = f" ({broken[name]})" if name in broken else ""
        raise UserError(f"no roof segmentation stage {name!r} is installed{why}")
    if not isinstance(stage, RoofSegmenter):
        raise UserError(f"stage {name!r} does not offer segment_image/roof_mask_image")
    return stage
