"""Photo telemetry: EXIF GPS and DJI XMP from a folder of JPEGs (an alternative to video + log).

``photo_infos`` also reads what the nominal camera needs: EXIF ``Make``/``Model``, ``FocalLength``,
``FocalLengthIn35mmFilm``, ``ExifImageWidth``/``ExifImageLength`` and ``FocalPlaneXResolution``
(with its unit), the sensor's pixel density.

Per photo: EXIF ``GPSLatitude``/``GPSLongitude``/``GPSAltitude`` (AMSL) and
``DateTimeOriginal`` (+ ``SubSecTimeOriginal``), and DJI's XMP ``drone-dji:`` attributes
``RelativeAltitude``, ``AbsoluteAltitude``, ``GimbalPitchDegree``/``GimbalYawDegree``/
``GimbalRollDegree`` and ``FlightPitchDegree``/``FlightYawDegree``/``FlightRollDegree`` (XMP
wins over EXIF where both give a value). One row per photo, ordered by capture time then name;
``names`` holds the file names. EXIF times are the camera's local clock, so ``t_s`` is relative
to the first photo and ``utc_s`` is not set.
"""

from __future__ import annotations

import datetime as dt
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import UserError
from .table import TelemetryTable, finish_table

FORMAT = "photos"
JPEG_SUFFIXES = (".jpg", ".jpeg")
_XMP_ATTR = re.compile(rb'drone-dji:(\w+)\s*=\s*"([^"]*)"')
_XMP_ELEM = re.compile(rb"<drone-dji:(\w+)>([^<]*)</drone-dji:\1>")
_XMP_MAP = {
    "RelativeAltitude": "alt_rel_m", "AbsoluteAltitude": "alt_amsl_m",
    "GimbalPitchDegree": "gimbal_pitch_deg", "GimbalYawDegree": "gimbal_yaw_deg", "GimbalRollDegree": "gimbal_roll_deg",
    "FlightPitchDegree": "pitch_deg", "FlightYawDegree": "yaw_deg", "FlightRollDegree": "roll_deg",
    "GpsLatitude": "lat", "GpsLongitude": "lon", "GpsLongtitude": "lon", "Latitude": "lat", "Longitude": "lon",
}


@dataclass
class PhotoInfo:
    """What ingest needs to know about one photo besides its pose."""

    path: Path
    width_px: int
    height_px: int
    model: str
    focal_length_mm: float | None
    make: str = ""
    focal_length_35mm_mm: float | None = None  # EXIF FocalLengthIn35mmFilm
    # EXIF ExifImageWidth/Height: the size the camera wrote (a downscaled copy keeps them)
    exif_width_px: int | None = None
    exif_height_px: int | None = None
    # EXIF FocalPlaneXResolution in pixels per millimetre of the sensor, at exif_width_px
    focal_plane_px_per_mm: float | None = None

    def sensor_width_from_focal_plane_mm(self) -> float | None:
        """The sensor's width that EXIF FocalPlaneXResolution and ExifImageWidth give, or None."""
        if not (self.focal_plane_px_per_mm and self.exif_width_px):
            return None
        return self.exif_width_px / self.focal_plane_px_per_mm


def list_photos(folder: str | Path) -> list[Path]:
    """The JPEGs in ``folder`` (not recursive), sorted by name; a single JPEG file is a list of one."""
    folder = Path(folder)
    if folder.is_file():
        return [folder]
    if not folder.is_dir():
        raise UserError("photo folder not found", folder)
    photos = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in JPEG_SUFFIXES)
    if not photos:
        raise UserError("no JPEG photos (.jpg/.jpeg) in the folder", folder)
    return photos


def _ratio(v) -> float:
    return float(v.num) / float(v.den) if getattr(v, "den", 1) else np.nan


def _dms(tag, ref) -> float:
    if tag is None:
        return np.nan
    try:
        d, m, s = (_ratio(x) for x in tag.values[:3])
    except (ValueError, TypeError, ZeroDivisionError, AttributeError):
        return np.nan
    val = d + m / 60.0 + s / 3600.0
    return -val if ref is not None and str(ref.values).strip().upper() in ("S", "W") else val


def read_photo_exif(path: Path) -> tuple[dict, dt.datetime | None, dict]:
    """(columns, capture time, extra) for one JPEG: EXIF GPS plus DJI XMP."""
    import exifread

    raw = path.read_bytes()
    if not raw.startswith(b"\xff\xd8"):
        raise UserError("not a JPEG file", path)
    try:
        import io

        tags = exifread.process_file(io.BytesIO(raw), details=False)
    except Exception:  # exifread raises many kinds on damaged EXIF
        tags = {}
    cols = {
        "lat": _dms(tags.get("GPS GPSLatitude"), tags.get("GPS GPSLatitudeRef")),
        "lon": _dms(tags.get("GPS GPSLongitude"), tags.get("GPS GPSLongitudeRef")),
    }
    alt = tags.get("GPS GPSAltitude")
    if alt is not None:
        try:
            a = _ratio(alt.values[0])
            ref = tags.get("GPS GPSAltitudeRef")
            if ref is not None and list(ref.values)[:1] == [1]:
                a = -a
            cols["alt_amsl_m"] = a
        except (ValueError, TypeError, ZeroDivisionError, IndexError, AttributeError):
            pass
    start, end = raw.find(b"<x:xmpmeta"), raw.find(b"</x:xmpmeta>")
    if start >= 0 and end > start:
        xmp = raw[start:end]
        for key, val in _XMP_ATTR.findall(xmp) + _XMP_ELEM.findall(xmp):
            name = _XMP_MAP.get(key.decode(errors="replace"))
            if name:
                try:
                    cols[name] = float(val.decode(errors="replace").strip())
                except ValueError:
                    pass
    when = None
    stamp = tags.get("EXIF DateTimeOriginal") or tags.get("Image DateTime")
    if stamp is not None:
        try:
            when = dt.datetime.strptime(str(stamp.values).strip(), "%Y:%m:%d %H:%M:%S")
            sub = tags.get("EXIF SubSecTimeOriginal")
            if sub is not None and str(sub.values).strip().isdigit():
                s = str(sub.values).strip()
                when += dt.timedelta(seconds=int(s) / 10 ** len(s))
        except ValueError:
            when = None
    extra = {"model": _text(tags.get("Image Model")), "make": _text(tags.get("Image Make")),
             "focal_length_mm": _positive(tags.get("EXIF FocalLength")),
             "focal_length_35mm_mm": _positive(tags.get("EXIF FocalLengthIn35mmFilm")),
             "exif_width_px": _positive_int(tags.get("EXIF ExifImageWidth")),
             "exif_height_px": _positive_int(tags.get("EXIF ExifImageLength")),
             "focal_plane_px_per_mm": _focal_plane_px_per_mm(tags)}
    return cols, when, extra


def _text(tag) -> str:
    return str(tag.values).strip() if tag is not None else ""


def _positive(tag) -> float | None:
    """A tag's first value as a positive number; None when absent, zero (EXIF's "unknown") or damaged."""
    if tag is None or not getattr(tag, "values", None):
        return None
    try:
        v = tag.values[0] if isinstance(tag.values, (list, tuple)) else tag.values
        v = _ratio(v) if hasattr(v, "den") else float(v)
    except (ValueError, TypeError, ZeroDivisionError, IndexError):
        return None
    return v if np.isfinite(v) and v > 0 else None


def _positive_int(tag) -> int | None:
    v = _positive(tag)
    return int(round(v)) if v is not None else None


# EXIF FocalPlaneResolutionUnit: 2 inch, 3 centimetre (4 mm and 5 um are written by some cameras)
_FOCAL_PLANE_UNIT_MM = {2: 25.4, 3: 10.0, 4: 1.0, 5: 0.001}


def _focal_plane_px_per_mm(tags) -> float | None:
    res = _positive(tags.get("EXIF FocalPlaneXResolution"))
    unit = _positive_int(tags.get("EXIF FocalPlaneResolutionUnit")) or 2
    if res is None or unit not in _FOCAL_PLANE_UNIT_MM:
        return None
    return res / _FOCAL_PLANE_UNIT_MM[unit]


def photo_infos(folder: str | Path) -> list[PhotoInfo]:
    """Size, camera model and focal length of every photo in ``folder``."""
    from PIL import Image

    out = []
    for p in list_photos(folder):
        try:
            with Image.open(p) as im:
                w, h = im.size
        except Exception:  # PIL raises many kinds on damaged files
            raise UserError("not a readable JPEG image", p) from None
        _, _, extra = read_photo_exif(p)
        out.append(PhotoInfo(p, int(w), int(h), **extra))
    return out


def read_photos(folder: str | Path) -> TelemetryTable:
    """One telemetry row per JPEG in ``folder`` (see the module docstring)."""
    folder = Path(folder)
    photos = list_photos(folder)
    recs = []
    warnings: list[str] = []
    for p in photos:
        cols, when, _ = read_photo_exif(p)
        if not (np.isfinite(cols.get("lat", np.nan)) and np.isfinite(cols.get("lon", np.nan))):
            warnings.append(f"{p.name}: no GPS position in EXIF or XMP")
        recs.append((p.name, cols, when))
    times = [w for _, _, w in recs]
    if all(w is not None for w in times):
        t0 = min(times)
        t = np.asarray([(w - t0).total_seconds() for w in times])
        clock0 = t0.isoformat()
    else:
        t = np.arange(len(recs), dtype=float)
        clock0 = None
        warnings.append("some photos have no capture time: photos are taken one second apart in name order")
    names = [n for n, _, _ in recs]
    keys = {k for _, c, _ in recs for k in c}
    columns = {k: np.asarray([c.get(k, np.nan) for _, c, _ in recs], float) for k in keys}
    # equal capture seconds keep name order (the sort in finish_table is stable)
    return finish_table(t, columns, FORMAT, folder, warnings, names=names, sources={k: "exif/xmp" for k in keys},
                        clock_start_local=clock0)
