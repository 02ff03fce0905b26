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
import datetime as dt
import hashlib
import json
import os
import secrets
import shutil
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from .errors import UserError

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


def read_json_file(path: str | Path, what: str) -> Any:
    """The JSON in ``path``; a ``UserError`` naming ``what`` (e.g. "mission file") and the file
    when it is missing or not valid JSON."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{what} not found", path)
    try:
        return json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"{what} is not valid JSON ({exc})", path) from None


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
