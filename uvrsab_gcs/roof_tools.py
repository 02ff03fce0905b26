"""The single-shot roof tools behind ``uvrsab stitch`` and ``uvrsab nse-mask`` (the TUI can call the same).

``stitch_to_file(source, out, log=None)``: a video or a folder of frames (with an optional flight
log, or per-photo telemetry for a folder) becomes a temporary flight dataset (through ingest when
there is telemetry), the installed ``stitch`` stage runs on it, and the largest mosaic is written
to ``out`` (other mosaics of a broken chain beside it, ``OUT_partN.png``, and ``OUT.json`` with the
frame transforms). ``nse_mask_to_file(image, out, roof=None)`` runs the installed ``nse`` stage's
``detect`` on one image, inside a roof mask given by file or found by the roof segmentation stage.

Both find the stages through ``discover_stages`` (never a plugin import) and write atomically.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from .artefacts.mosaic import Mosaic
from .dataset import FlightDataset, atomic_write_bytes, atomic_write_json
from .errors import UserError

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp")
STITCH_FPS_HZ = 2.0


def _stage(name: str):
    from .stages import discover_stages

    stages, broken = discover_stages()
    if name not in stages:
        why = f" ({broken[name]})" if name in broken else ""
        raise UserError(f"no {name!r} stage is installed{why}")
    return stages[name]


def _encode(path: Path, image: np.ndarray) -> bytes:
    suffix = path.suffix.lower()
    if suffix not in (".png", ".jpg", ".jpeg"):
        raise UserError("give the output a .png (or .jpg) name", path)
    ok, buf = cv2.imencode(suffix, image)
    if not ok:
        raise UserError("could not encode the image", path)
    return buf.tobytes()


def _frames_from_folder(folder: Path, warn: Callable[[str], None]) -> list[tuple[str, np.ndarray]]:
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise UserError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in the folder", folder)
    out, size = [], None
    for p in files:
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if img is None:
            warn(f"{p}: not a readable image, skipped")
            continue
        if size is None:
            size = img.shape[:2]
        if img.shape[:2] != size:
            warn(f"{p}: {img.shape[1]}x{img.shape[0]}, not the first frame's {size[1]}x{size[0]}: skipped")
            continue
        out.append((f"frame_{len(out):06d}.png", img))
    if len(out) < 2:
        raise UserError("fewer than two readable frames of one size in the folder", folder)
    return out


def _dataset_for(source: Path, log: Path | None, root: Path, warn) -> FlightDataset:
    from .ingest import Capture, ingest_photos, ingest_video

    capture = Capture(mode="roof")
    if source.is_dir():
        try:
            ingest_photos(source, root, capture, telemetry=log)
            return FlightDataset(root)
        except UserError as exc:
            if log is not None:
                raise
            warn(f"no usable GPS in the photos ({exc}): stitching without telemetry (not anchored)")
            shutil.rmtree(root, ignore_errors=True)
    elif log is not None:
        try:
            ingest_video(source, log, root, capture, fps_hz=STITCH_FPS_HZ)
            return FlightDataset(root)
        except UserError as exc:
            warn(f"the log cannot be used ({exc}): stitching without telemetry (not anchored)")
            shutil.rmtree(root, ignore_errors=True)
    ds = FlightDataset.create(root, capture={"mode": "roof"})
    if source.is_dir():
        ds.write_frames(_frames_from_folder(source, warn))
    else:
        from .ingest.video import sample_frames

        frames = sample_frames(source, STITCH_FPS_HZ)
        if len(frames) < 2:
            raise UserError("the video holds fewer than two frames", source)
        ds.write_frames([(f"frame_{k:06d}.png", f.image) for k, f in enumerate(frames)],
                        times_s=[float(f.t_video_s) for f in frames])
    return ds


def stitch_to_file(source: str | Path, out: str | Path, log: str | Path | None = None,
                   settings: dict | None = None, warn: Callable[[str], None] = lambda m: None) -> dict:
    """Stitch a video or a frames folder into ``out`` (see the module docstring); returns a summary."""
    from .stages import run_stages

    source, out = Path(source), Path(out)
    if not source.exists():
        raise UserError("video or frames folder not found", source)
    if log is not None and not Path(log).is_file():
        raise UserError("flight log not found", log)
    _encode(out, np.zeros((1, 1, 3), np.uint8))  # a bad --out name fails before any work
    stage = _stage("stitch")
    with tempfile.TemporaryDirectory(prefix="uvrsab-stitch-") as tmp:
        ds = _dataset_for(source, Path(log) if log else None, Path(tmp) / "dataset", warn)
        results = run_stages(ds, ["stitch"], {"stitch": dict(settings or {})}, stages={"stitch": stage}, force=True)
        entry = results["stages"]["stitch"]
        if entry["status"] != "ok":
            raise UserError(f"stitching failed: {entry.get('error')}", source)
        mosaic = Mosaic.load(ds)
        info = {"schema": Mosaic.schema_tag(), **mosaic.to_json()}  # the stage's file as it is
        atomic_write_bytes(out, _encode(out, Mosaic.read_image(ds)))
        parts = []
        for q in range(1, len(mosaic.mosaics)):
            part = out.with_name(f"{out.stem}_part{q + 1}{out.suffix}")
            atomic_write_bytes(part, _encode(part, Mosaic.read_image(ds, q)))
            parts.append(str(part))
        atomic_write_json(out.with_suffix(".json"), info)
        for note in entry.get("notes", []):
            warn(note)
    return {"out": str(out), "json": str(out.with_suffix(".json")), "parts": parts,
            "frames_total": info["frames_total"], "frames_used": info["frames_used"],
            "mosaics": len(info["mosaics"]), "anchored": info["anchored"], "m_per_px": info["m_per_px"],
            "canvas_px": info["canvas_px"], "rmse_px": info["rmse_px"], "gps_residual_m": info["gps_residual_m"],
            "breaks": len(info["breaks"])}


def roof_mask_to_file(image: str | Path, out: str | Path, settings: dict, distance_m: float | None = None,
                      camera: str | None = None) -> dict:
    """An 8-bit roof mask PNG (255 = roof) of the roof nearest ``image``'s centre, and its summary;
    with ``distance_m`` (the camera's height above the roof) and ``camera`` also its area C (D/f)^2."""
    from .segmentation import roof_segmenter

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
    mask = roof_segmenter().roof_mask_image(img, settings)
    atomic_write_bytes(out, _encode(out, mask.astype(np.uint8) * 255))
    pixels = int(mask.sum())
    summary = {"image": str(image), "out": str(out), "width_px": img.shape[1], "height_px": img.shape[0],
               "roof_pixels": pixels, "roof_fraction": round(pixels / mask.size, 6), "backend": settings["backend"],
               "tta": settings["tta"], "area_m2": None}
    if distance_m is not None:
        from .camera import load_camera

        f_px = load_camera(camera).focal_px("photo", img.shape[1])
        summary.update({"distance_m": distance_m, "f_px": round(f_px, 3),
                        "area_m2": round(pixels * (distance_m / f_px) ** 2, 3)})
    return summary


def nse_mask_to_file(image: str | Path, out: str | Path, roof: str | Path | None = None,
                     settings: dict | None = None, m_per_px: float | None = None,
                     warn: Callable[[str], None] = lambda m: None) -> dict:
    """An 8-bit NSE mask PNG (255 = NSE) of ``image``'s size, inside the roof."""
    image, out = Path(image), Path(out)
    if not image.is_file():
        raise UserError("image not found", image)
    if out.suffix.lower() != ".png":
        raise UserError("the mask is written as PNG: give --out a .png name", out)
    if m_per_px is not None and m_per_px <= 0:
        raise UserError(f"--m-per-px must be positive, got {m_per_px}")
    img = cv2.imread(str(image), cv2.IMREAD_COLOR)
    if img is None:
        raise UserError("not a readable image", image)
    stage = _stage("nse")
    settings = stage.settings_of(settings or {})  # a bad setting fails before the roof search
    roof_source = "file"
    if roof is not None:
        roof_path = Path(roof)
        if not roof_path.is_file():
            raise UserError("roof mask not found", roof_path)
        r = cv2.imread(str(roof_path), cv2.IMREAD_GRAYSCALE)
        if r is None:
            raise UserError("not a readable image", roof_path)
        if r.shape != img.shape[:2]:
            raise UserError(f"the roof mask is {r.shape[1]}x{r.shape[0]}, the image {img.shape[1]}x{img.shape[0]}",
                            roof_path)
        roof_mask = r > 127
        if not roof_mask.any():
            raise UserError("the roof mask is empty (no pixel above 127)", roof_path)
    else:
        roof_mask, roof_source = _find_roof(img, warn)
    mask = stage.detect(img, roof_mask, settings, m_per_px)
    ok, buf = cv2.imencode(".png", mask.astype(np.uint8) * 255)
    if not ok:
        raise UserError("could not encode the mask", out)
    atomic_write_bytes(out, buf.tobytes())
    n_obj = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)[0] - 1
    roof_px, nse_px = int(roof_mask.sum()), int((mask & roof_mask).sum())
    return {"image": str(image), "out": str(out), "width_px": img.shape[1], "height_px": img.shape[0],
            "roof_source": roof_source, "roof_px": roof_px, "nse_px": nse_px, "objects": n_obj,
            "occupancy_pct": round(100.0 * nse_px / roof_px, 4) if roof_px else None,
            "backend": settings.backend}


def _find_roof(img: np.ndarray, warn) -> tuple[np.ndarray, str]:
    from .segmentation import roof_segmenter

    try:
        seg = roof_segmenter()
    except UserError as exc:
        warn(f"{exc}: the whole image is taken as roof (give --roof)")
        return np.ones(img.shape[:2], bool), "whole image (no roof segmentation installed)"
    try:
        centre = seg.roof_mask_image(img)
    except UserError as exc:
        centre, why = None, exc
    around = _roof_around(seg, img, centre)
    if around is not None:
        return around, "roof segmentation (the roof around the image centre: the centre is a courtyard)"
    if centre is None:
        warn(f"{why}: the whole image is taken as roof (give --roof)")
        return np.ones(img.shape[:2], bool), "whole image (no roof found)"
    return centre, "roof segmentation"


def _roof_around(seg, img: np.ndarray, centre: np.ndarray | None, tries: int = 3) -> np.ndarray | None:
    """The roof of a U- or L-shaped building whose image centre falls on the ground between its
    wings (a whole mosaic of its roof): a large uniform region inside the image (``_regions``)
    seeds the segmentation, and its roof is taken when the centre's region lies within that
    roof's convex hull without being part of it. None when the centre's region stands alone."""
    for region in _regions(img, colours=(3, 5))[:tries]:
        if centre is not None and ((region & centre).sum() > 0.2 * centre.sum() or region.sum() < centre.sum()):
            continue
        try:
            roof = seg.roof_mask_image(img, prior=region)
        except UserError:
            continue
        if centre is None:
            return roof if roof.sum() >= 0.5 * region.sum() else None
        hull = np.zeros(img.shape[:2], np.uint8)
        contours, _ = cv2.findContours(roof.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.fillPoly(hull, [cv2.convexHull(np.vstack(contours))], 1)
        inside = (centre & (hull > 0)).sum() >= 0.5 * centre.sum()
        if inside and (roof & centre).sum() < 0.2 * centre.sum() and roof.sum() > centre.sum():
            return roof
    return None


def _regions(img: np.ndarray, work_px: int = 320, colours: tuple[int, ...] = (3, 5),
             min_frac: float = 0.02) -> list[np.ndarray]:
    """Uniform regions (k-means colour clusters of the smoothed image, for each count of
    ``colours``, split into connected parts) that do not touch the image's border or its no-data
    (black) part, largest first, one of each nearly equal pair."""
    h, w = img.shape[:2]
    scale = min(1.0, work_px / max(h, w))
    small = cv2.resize(img, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA)
    valid = small.any(axis=2)
    if valid.sum() < 100:
        return []
    lab = cv2.cvtColor(cv2.GaussianBlur(small, (0, 0), 2.0), cv2.COLOR_BGR2LAB).reshape(-1, 3).astype(np.float32)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 1.0)
    border = ~(cv2.erode(valid.astype(np.uint8), np.ones((3, 3), np.uint8), borderValue=0) > 0)
    out: list[np.ndarray] = []
    for k in colours:
        cv2.setRNGSeed(1)
        _, found, _ = cv2.kmeans(lab[valid.ravel()], k, None, criteria, 2, cv2.KMEANS_PP_CENTERS)
        labels = np.full(valid.size, -1)
        labels[valid.ravel()] = found.ravel()
        labels = labels.reshape(valid.shape)
        for c in range(k):
            part = cv2.morphologyEx((labels == c).astype(np.uint8), cv2.MORPH_OPEN, np.ones((5, 5), np.uint8))
            n, comp, stats, _ = cv2.connectedComponentsWithStats(part, connectivity=8)
            for j in range(1, n):
                region = comp == j
                if stats[j, cv2.CC_STAT_AREA] < min_frac * valid.sum() or (region & border).any():
                    continue
                if not any((region & o).sum() > 0.8 * (region | o).sum() for o in out):
                    out.append(region)
    out.sort(key=lambda r: -int(r.sum()))
    return [cv2.resize(r.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0 for r in out]
