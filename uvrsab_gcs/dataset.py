"""The flight dataset: one folder per processed flight, where ingest and the stages meet.

Layout (every name below is an *artefact*: a path relative to the dataset root)::

    DATASET/
      manifest.json       what the folder holds: capture info and each artefact's fingerprint
      frames/             sampled video frames (written by ingest)
      poses.json          per-frame time-synced pose (written by ingest)
      camera.json         the camera model used
      ...                 whatever stages write (masks/..., sfm/..., figures/...)
      results.json        per stage: figures, settings, inputs, wall time, versions

Every write is atomic: data goes to a hidden temporary file or folder beside the target, which
is renamed into place only when complete, and then the manifest (itself written atomically)
records the artefact's content fingerprint. A process killed at any moment leaves either the
old artefact or the new one, never a partial one; leftover temporaries are removed on open.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as dt
import hashlib
import json
import os
import secrets
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from .errors import UserError
from .files import read_json_file  # noqa: F401 (read here by missions and simlogs)

MANIFEST = "manifest.json"
RESULTS = "results.json"
FORMAT_VERSION = 1
_TMP_MARK = ".tmp-"


def _now() -> str:
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def dumps(obj: Any) -> str:
    """JSON text as uvrsab writes it (numpy values and paths allowed)."""
    return json.dumps(obj, indent=2, default=_json_default, allow_nan=False)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see the old file or the whole new one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}{_TMP_MARK}{secrets.token_hex(4)}"
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write_bytes(Path(path), dumps(obj).encode())


def fingerprint_path(path: Path) -> str:
    """sha256 of a file's bytes, or of a folder's sorted (relative name, file hash) list."""
    path = Path(path)
    if path.is_file():
        return _sha256_file(path)
    h = hashlib.sha256()
    for p in sorted(q for q in path.rglob("*") if q.is_file() and _TMP_MARK not in q.name):
        h.update(p.relative_to(path).as_posix().encode() + b"\0" + _sha256_file(p).encode())
    return h.hexdigest()


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


FRAMES_DIR = "frames"
FRAMES_JSON = "frames.json"
POSES_JSON = "poses.json"
CAMERA_JSON = "camera.json"
SYNC_JSON = "sync.json"
TELEMETRY_NPZ = "telemetry.npz"
MASKS_DIR = "masks"
FIGURES_DIR = "figures"


@dataclass(frozen=True)
class FramePose:
    """A frame's time-synced pose from the flight log, in the site's ENU frame (metres, degrees).

    ``None`` where the log lacks the value (no attitude, no gimbal, no position)."""

    east_m: float | None
    north_m: float | None
    up_m: float | None
    lat: float | None = None
    lon: float | None = None
    alt_amsl_m: float | None = None
    alt_rel_m: float | None = None
    roll_deg: float | None = None
    pitch_deg: float | None = None
    yaw_deg: float | None = None
    gimbal_pitch_deg: float | None = None
    gimbal_yaw_deg: float | None = None
    has_position: bool = False

    @property
    def enu_m(self) -> np.ndarray | None:
        """(east, north, up) in metres, or None without a position."""
        if not self.has_position or self.east_m is None or self.north_m is None or self.up_m is None:
            return None
        return np.array([self.east_m, self.north_m, self.up_m], dtype=float)


@dataclass(frozen=True)
class Frame:
    """One kept frame: ``file`` is its artefact name (``frames/...``), ``stem`` the name that a
    stage's per-frame artefacts (masks) use, ``index`` the video frame index (photos: the
    photo's position), ``t_video_s`` the video time (None for photos), ``t_s`` the log time."""

    index: int
    file: str
    t_video_s: float | None
    t_s: float | None
    pose: FramePose | None

    @property
    def stem(self) -> str:
        return Path(self.file).stem


def _frame_pose(p: dict | None) -> FramePose | None:
    if p is None:
        return None
    names = {f.name for f in dataclasses.fields(FramePose)}
    return FramePose(**{k: v for k, v in p.items() if k in names and k != "has_position"},
                     has_position=bool(p.get("has_position")))


def _mask_name(stage: str, frame: Frame | str) -> str:
    stem = frame.stem if isinstance(frame, Frame) else Path(frame).stem
    return f"{MASKS_DIR}/{stage}/{stem}.png"


class MaskWriter:
    """Writes boolean masks as 8-bit PNGs (255 = in the mask) into a stage's mask folder."""

    def __init__(self, folder: Path):
        self.folder = folder

    def write(self, frame: Frame | str, mask: np.ndarray) -> None:
        import cv2

        stem = frame.stem if isinstance(frame, Frame) else Path(frame).stem
        if not cv2.imwrite(str(self.folder / f"{stem}.png"), (np.asarray(mask) > 0).astype(np.uint8) * 255):
            raise RuntimeError(f"could not write the mask of {stem}")


class FlightDataset:
    """A flight dataset folder. Open an existing one with ``FlightDataset(root)``; make one with
    ``FlightDataset.create(root, capture=...)``.

    ``capture`` (in the manifest) says how the flight was captured: ``mode`` (``roof``,
    ``frontal``, ``in-between``), ``site`` (the site GeoJSON, embedded), ``buildings`` (names),
    ``camera`` and anything ingest adds; stages read it with ``dataset.capture``.
    """

    def __init__(self, root: str | Path):
        self.root = Path(root)
        if not (self.root / MANIFEST).is_file():
            raise UserError("not a flight dataset (no manifest.json); make one with 'uvrsab ingest'", self.root)
        try:
            self._manifest = json.loads((self.root / MANIFEST).read_text())
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise UserError(f"manifest.json is unreadable ({exc})", self.root) from None
        self._remove_temporaries()

    @classmethod
    def create(cls, root: str | Path, capture: dict | None = None, exist_ok: bool = False) -> "FlightDataset":
        root = Path(root)
        if (root / MANIFEST).exists():
            if not exist_ok:
                raise UserError("a flight dataset already exists here (choose another --out or remove it)", root)
            ds = cls(root)
            if capture:
                ds.update_capture(capture)
            return ds
        if root.exists() and any(root.iterdir()):
            raise UserError("folder exists and is not empty; refusing to write a dataset into it", root)
        root.mkdir(parents=True, exist_ok=True)
        manifest = {"format_version": FORMAT_VERSION, "created": _now(), "capture": capture or {},
                    "artefacts": {}}
        atomic_write_json(root / MANIFEST, manifest)
        return cls(root)

    # -- manifest ------------------------------------------------------------------------------

    @property
    def capture(self) -> dict:
        return self._manifest.get("capture", {})

    def update_capture(self, values: dict) -> None:
        self._manifest.setdefault("capture", {}).update(values)
        self._save_manifest()

    def artefacts(self) -> dict[str, dict]:
        """Registered artefacts: name -> {"fingerprint", "written", "by"}."""
        return dict(self._manifest.get("artefacts", {}))

    def _save_manifest(self) -> None:
        atomic_write_json(self.root / MANIFEST, self._manifest)

    def _register(self, name: str, by: str | None) -> None:
        self._manifest.setdefault("artefacts", {})[name] = {
            "fingerprint": fingerprint_path(self.path(name)), "written": _now(), "by": by,
        }
        self._save_manifest()

    def _remove_temporaries(self) -> None:
        for p in list(self.root.rglob(f"*{_TMP_MARK}*")):
            if p.name.startswith(".") and _TMP_MARK in p.name:
                shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)

    # -- artefacts -----------------------------------------------------------------------------

    def path(self, name: str) -> Path:
        """Absolute path of an artefact; names are relative POSIX paths inside the dataset."""
        rel = Path(name)
        if rel.is_absolute() or ".." in rel.parts or not rel.parts:
            raise ValueError(f"artefact names are relative paths inside the dataset, not {name!r}")
        if name in (MANIFEST, RESULTS):
            raise ValueError(f"{name} is managed by the dataset itself")
        return self.root / rel

    def has(self, name: str) -> bool:
        """True when the artefact (or a file inside a folder artefact, e.g. ``frames/f_01.jpg``)
        was written through the dataset and is still on disk."""
        if not self.path(name).exists():
            return False
        registered = self._manifest.get("artefacts", {})
        parts = Path(name).parts
        return any("/".join(parts[:k]) in registered for k in range(len(parts), 0, -1))

    def fingerprint(self, name: str) -> str | None:
        entry = self._manifest.get("artefacts", {}).get(name)
        return entry["fingerprint"] if entry and self.path(name).exists() else None

    @contextlib.contextmanager
    def writing(self, name: str, folder: bool = False, by: str | None = None) -> Iterator[Path]:
        """Yield a temporary path to fill; on success it replaces the artefact atomically.

        With ``folder=True`` the temporary path is an empty directory. If the block raises,
        the temporary is removed and the old artefact (if any) stays as it was.
        """
        target = self.path(name)
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = target.parent / f".{target.name}{_TMP_MARK}{secrets.token_hex(4)}"
        if folder:
            tmp.mkdir()
        try:
            yield tmp
            if not tmp.exists():
                raise RuntimeError(f"nothing was written for artefact {name!r}")
            if tmp.is_dir():
                old = None
                if target.exists():
                    old = target.parent / f".{target.name}{_TMP_MARK}old-{secrets.token_hex(4)}"
                    os.replace(target, old)
                os.replace(tmp, target)
                if old is not None:
                    shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(tmp, target)
        except BaseException:
            if tmp.is_dir():
                shutil.rmtree(tmp, ignore_errors=True)
            else:
                tmp.unlink(missing_ok=True)
            raise
        self._register(name, by)

    def write_bytes(self, name: str, data: bytes, by: str | None = None) -> Path:
        with self.writing(name, by=by) as tmp:
            tmp.write_bytes(data)
        return self.path(name)

    def write_text(self, name: str, text: str, by: str | None = None) -> Path:
        return self.write_bytes(name, text.encode(), by=by)

    def write_json(self, name: str, obj: Any, by: str | None = None) -> Path:
        return self.write_bytes(name, dumps(obj).encode(), by=by)

    def write_arrays(self, name: str, by: str | None = None, **arrays: np.ndarray) -> Path:
        """Numpy arrays in one ``.npz`` file."""
        with self.writing(name, by=by) as tmp:
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, **arrays)
        return self.path(name)

    def write_image(self, name: str, image: np.ndarray, by: str | None = None) -> Path:
        """An image (format from the name's extension: .png, .jpg) written with OpenCV."""
        import cv2

        ok, buf = cv2.imencode(Path(name).suffix or ".png", image)
        if not ok:
            raise RuntimeError(f"could not encode image {name}")
        return self.write_bytes(name, buf.tobytes(), by=by)

    def register(self, name: str, by: str | None = None) -> None:
        """Record an artefact that was put in place by other means (already complete on disk)."""
        if not self.path(name).exists():
            raise FileNotFoundError(self.path(name))
        self._register(name, by)

    def _need(self, name: str) -> Path:
        if not self.has(name):
            raise UserError(f"the dataset has no {name!r} (run the stage or ingest step that makes it)", self.root)
        return self.path(name)

    def read_bytes(self, name: str) -> bytes:
        return self._need(name).read_bytes()

    def read_json(self, name: str) -> Any:
        return json.loads(self._need(name).read_text())

    def read_arrays(self, name: str) -> dict[str, np.ndarray]:
        with np.load(self._need(name)) as data:
            return {k: data[k] for k in data.files}

    def read_image(self, name: str, flags: int | None = None) -> np.ndarray:
        import cv2

        img = cv2.imread(str(self._need(name)), cv2.IMREAD_UNCHANGED if flags is None else flags)
        if img is None:
            raise UserError(f"artefact {name!r} is not a readable image", self.root)
        return img

    # -- domain accessors: what stages read and write ------------------------------------------

    @property
    def mode(self) -> str | None:
        """The capture mode (roof, frontal, in-between) or None."""
        return self.capture.get("mode")

    def frames(self) -> list[Frame]:
        """The kept frames in capture order, each with its synced pose (from frames.json and poses.json)."""
        entries = self.read_json(FRAMES_JSON)["frames"]
        poses = {p["file"]: p for p in self.read_json(POSES_JSON).get("poses", [])} if self.has(POSES_JSON) else {}
        out = []
        for e in entries:
            if not e.get("kept") or not e.get("file"):
                continue
            out.append(Frame(index=int(e["index"]), file=e["file"], t_video_s=e.get("t_video_s"),
                             t_s=e.get("t_s"), pose=_frame_pose(poses.get(e["file"]))))
        return out


    def frame_image(self, frame: Frame | str, flags: int | None = None) -> np.ndarray:
        """A frame's image (BGR, 8-bit, as written by ingest)."""
        import cv2

        name = frame.file if isinstance(frame, Frame) else frame
        return self.read_image(name, cv2.IMREAD_COLOR if flags is None else flags)


    def camera(self, nominal: bool = False):
        """The camera of the frames as written: ``(camera, K, (width_px, height_px))`` with ``K`` at
        the frames' size and ``camera.distortion`` the lens distortion of their pixels (zeros when
        ingest undistorted them). The camera the sfm stage settled on (``sfm/camera_refined.json``:
        refined from the flight, or the nominal or calibrated one it kept) when that file exists,
        else ``camera.json``'s; ``nominal=True``: always ``camera.json``'s (what sfm starts from).
        Every stage reads the camera here, none reads camera.json itself."""
        from dataclasses import replace

        from .camera import Camera

        d = self.read_json(CAMERA_JSON)
        cam = Camera.from_dict({k: v for k, v in d.items() if k in Camera.__dataclass_fields__}, source=str(self.root))
        K, size = np.asarray(d["K"], dtype=float), (int(d["frame_width_px"]), int(d["frame_height_px"]))
        if d.get("undistorted"):
            cam = replace(cam, distortion=(0.0,) * 5)
        if nominal:
            return cam, K, size
        from .artefacts.camera_refined import CameraRefined

        if not CameraRefined.exists(self):
            return cam, K, size
        refined = CameraRefined.load(self)
        if (refined.frame_width_px, refined.frame_height_px) != size:
            raise UserError(f"{CameraRefined.FILE} is for {refined.frame_width_px} x {refined.frame_height_px} px "
                            f"frames, the frames are {size[0]} x {size[1]} px: run the sfm stage again", self.root)
        return refined.camera_of(cam, size), refined.K, size


    def sync(self) -> dict:
        """``sync.json``: ``offset_s``, ``method``, ``confidence`` and details."""
        return self.read_json(SYNC_JSON)


    def site(self):
        """The site (``uvrsab_gcs.site.Site``, footprints as a rough map) or None when the capture has none."""
        from .site import site_from_geojson

        geo = self.capture.get("site")
        return site_from_geojson(geo, name=self.root.name, source=str(self.root / MANIFEST)) if geo else None


    def telemetry(self):
        """The whole flight log as a ``TelemetryTable``."""
        from .telemetry.table import TelemetryTable

        return TelemetryTable.from_arrays(self.read_arrays(TELEMETRY_NPZ))


    def read_mask(self, stage: str, frame: Frame | str) -> np.ndarray:
        """A stage's boolean mask for a frame (``masks/STAGE/STEM.png``, 255 = in the mask)."""
        import cv2

        return self.read_image(_mask_name(stage, frame), cv2.IMREAD_GRAYSCALE) > 127


    def has_mask(self, stage: str, frame: Frame | str) -> bool:
        return self.has(_mask_name(stage, frame))


    @contextlib.contextmanager
    def writing_masks(self, stage: str) -> Iterator["MaskWriter"]:
        """Write one stage's per-frame masks as one folder artefact ``masks/STAGE`` (atomic as a whole)::

            with ds.writing_masks("vegetation") as masks:
                for frame in ds.frames():
                    masks.write(frame, mask)
        """
        with self.writing(f"{MASKS_DIR}/{stage}", folder=True, by=stage) as folder:
            yield MaskWriter(folder)


    def write_picture(self, stage: str, name: str, image: np.ndarray) -> str:
        """A picture for the report (``figures/NAME``); returns its artefact name."""
        artefact = f"{FIGURES_DIR}/{name}"
        self.write_image(artefact, image, by=stage)
        return artefact

    def write_frames(self, images: list[tuple[str, np.ndarray]], poses: list[dict] | None = None,
                     times_s: list[float] | None = None, by: str = "ingest") -> list[Frame]:
        """Write ``frames/``, ``frames.json`` (and ``poses.json`` when ``poses`` are given: one dict
        of ``FramePose`` fields per image) from (file name, BGR image) pairs. Ingest-shaped, for
        datasets made from other sources (tests, synthetic flights)."""
        import cv2

        with self.writing(FRAMES_DIR, folder=True, by=by) as folder:
            for name, img in images:
                if not cv2.imwrite(str(folder / name), img):
                    raise RuntimeError(f"could not write frame {name}")
        times = list(times_s) if times_s is not None else [float(i) for i in range(len(images))]
        entries = [{"file": f"{FRAMES_DIR}/{name}", "index": i, "target_s": t, "t_video_s": t, "t_s": t,
                    "sharpness": None, "kept": True, "reason": None}
                   for i, ((name, _), t) in enumerate(zip(images, times))]
        self.write_json(FRAMES_JSON, {"source": None, "video_fps": None, "sample_rate_hz": None,
                                      "frames": entries}, by=by)
        if poses is not None:
            rows = [{**p, "file": e["file"], "t_s": e["t_s"], "t_video_s": e["t_video_s"]}
                    for p, e in zip(poses, entries)]
            self.write_json(POSES_JSON, {"frame": None, "vertical_reference": None, "offset_s": 0.0,
                                         "poses": rows}, by=by)
        return self.frames()

    # -- results -------------------------------------------------------------------------------

    def read_results(self) -> dict:
        p = self.root / RESULTS
        if not p.exists():
            return {"stages": {}}
        try:
            return json.loads(p.read_text())
        except json.JSONDecodeError as exc:
            raise UserError(f"results.json is unreadable ({exc})", self.root) from None

    def record_stage(self, stage_name: str, entry: dict) -> None:
        """Store one stage's entry in ``results.json`` (atomically, other stages kept)."""
        results = self.read_results()
        results.setdefault("stages", {})[stage_name] = entry
        results["capture"] = {k: v for k, v in self.capture.items() if k != "site"}
        results["updated"] = _now()
        atomic_write_json(self.root / RESULTS, results)
