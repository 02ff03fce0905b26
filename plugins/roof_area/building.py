"""One building's roof: its component in each frame, the roof plane, the height check, the frames'
areas, then their median (``outline``) or, when no frame holds the roof whole, the fusion
(``fusion``); beside the area, the spread of the areas of the frames that hold it whole
(``repeatability``)."""

from __future__ import annotations

from uvrsab_gcs.errors import UserError
from uvrsab_gcs.stages import MeasurementUnavailable

from . import plane as roof_planes
from .area import touches_border
from .context import RoofContext
from .fusion import roof_in_pieces
from .outline import combine_frames
from .per_frame import frame_entries, height_check, pick_roofs
from .repeatability import with_spread


def measure_building(ctx: RoofContext) -> dict:
    """The building's entry of ``roof_area.json`` (with its ``notes``), its frames' own areas and
    their spread beside its area (``repeatability``); ``ValueError`` or ``MeasurementUnavailable``
    saying why there is no area."""
    return with_spread(_area_and_plan(ctx), ctx.label)


def _area_and_plan(ctx: RoofContext) -> dict:
    """The building's area and plan, from the frames' median or fused (see the module)."""
    s = ctx.settings
    picked = pick_roofs(ctx)
    if not picked:
        raise ValueError(f"no roof found for {ctx.label} in any frame (roof_mask found none there)")
    try:
        plane = roof_planes.roof_plane(ctx, picked)
    except MeasurementUnavailable as exc:
        if all(touches_border(m, s.border_px) for m in picked.values()):
            raise MeasurementUnavailable(exc.reason + "; and every frame's roof touches the frame border (no "
                                         "frame holds the whole roof)", exc.fix) from None
        raise
    notes = list(plane.get("notes", []))
    ctx = ctx.with_plane(plane)  # the frames' cameras in the plane's datum (see RoofContext.view_pose)
    checked, outline_z = {}, {}
    if s.height_check and plane["source"] in ("parallax", "sfm") and ctx.image is not None:
        picked, checked, outline_z = height_check(ctx, picked, plane)
    per_frame = frame_entries(ctx, picked, plane, checked, outline_z)
    used = [e for e in per_frame if e.get("area_m2") is not None and "excluded" not in e]
    if not used:
        return roof_in_pieces(ctx, per_frame, picked, plane, notes)
    if ctx.use_sfm_centres and s.fuse_with_sfm:
        # every frame's mask voted on the roof plane with the sfm centres: an edge lies where the
        # frames that see it near their centre put it, so the area hardly moves with the ground
        # sample distance D / f, which a frame's C (D / f)^2 takes whole (the sfm cloud's depth
        # and its focal length need not agree to a few per cent on a nadir flight)
        fused = roof_in_pieces(ctx, per_frame, picked, plane, notes, why=f"{len(used)} frames hold the whole roof")
        if fused is not None:
            return fused
    return combine_frames(ctx, used, per_frame, picked, plane, notes)


def measure_buildings(base: RoofContext, targets: list) -> tuple[dict[str, dict], dict[str, str], list[str]]:
    """Each target building's result (``"roof"`` without a site), those without an area with
    why, and the notes saying so. The first building's failure is the stage's (its figures
    describe the flight's own building): it is raised."""
    results, without, skipped = {}, {}, []
    for i, b in enumerate(targets):
        try:
            results[b.name if b else "roof"] = measure_building(base.for_building(b))
        except (ValueError, UserError, MeasurementUnavailable) as exc:
            if i == 0:
                raise
            why = exc.reason if isinstance(exc, MeasurementUnavailable) else str(exc)
            without[b.name] = why + (f" ({exc.fix})" if isinstance(exc, MeasurementUnavailable) and exc.fix else "")
            skipped.append(f"{b.name}: no area ({without[b.name]})")
    return results, without, skipped
