"""Point clouds in the flight dataset: the sfm stage's metric cloud (``sfm/points.ply``) and the
distance stage's cleaned, coloured sides (``distance/points.ply``).

One PLY reader and writer (``uvrsab_gcs.point_cloud``): binary little-endian float x, y, z (ENU
metres in the site frame), uchar red, green, blue and, in the sfm cloud, ushort ``model`` (the
separately placed SfM model a point belongs to, the ``model`` of ``sfm/cameras_enu.json``). The
schema tag is a header line ``comment schema KIND/N``; a cloud without it (written before the
clouds were typed, or by another tool) is an ``ArtefactError`` saying which stage to run again.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, TypeVar

import numpy as np

from ..point_cloud import ply_colours, ply_comments, ply_points, read_ply_vertices, write_ply_bytes
from .base import ArtefactError

T = TypeVar("T", bound="PointCloud")


@dataclass(eq=False)
class PointCloud:
    """``points`` (N, 3) float ENU metres, ``rgb`` (N, 3) uint8, ``model`` (N,) int or None."""
    FILE: ClassVar[str] = ""
    KIND: ClassVar[str] = "uvrsab.point_cloud"
    SCHEMA: ClassVar[int] = 1
    STAGE: ClassVar[str] = ""

    points: np.ndarray
    rgb: np.ndarray
    model: np.ndarray | None = None

    @classmethod
    def schema_tag(cls) -> str:
        return f"{cls.KIND}/{cls.SCHEMA}"

    @classmethod
    def from_colours(cls: type[T], points: np.ndarray, colours: np.ndarray, model: np.ndarray | None = None) -> T:
        """A cloud from RGB colours in [0, 1]."""
        rgb = np.round(np.clip(np.asarray(colours, float), 0.0, 1.0) * 255.0).astype(np.uint8)
        return cls(np.asarray(points, float), rgb, model)

    @property
    def colours(self) -> np.ndarray:
        """(N, 3) RGB in [0, 1]."""
        return np.asarray(self.rgb, float) / 255.0

    def model_ids(self) -> np.ndarray:
        """The SfM model of each point (0 when the cloud does not say)."""
        return self.model.astype(int) if self.model is not None else np.zeros(len(self.points), int)

    def __len__(self) -> int:
        return len(self.points)

    def to_bytes(self) -> bytes:
        return write_ply_bytes(self.points, self.rgb, self.model, comments=(f"schema {self.schema_tag()}",))

    @classmethod
    def exists(cls, ds) -> bool:
        return ds.has(cls.FILE)

    def save(self, ds, by: str | None = None) -> Path:
        return ds.write_bytes(self.FILE, self.to_bytes(), by=by or self.STAGE or None)

    @classmethod
    def load(cls: type[T], ds) -> T:
        if not ds.has(cls.FILE):
            raise ArtefactError(f"no {cls.FILE} in the dataset (run the {cls.STAGE} stage)", ds.root)
        return cls.from_bytes(ds.read_bytes(cls.FILE), ds.root / cls.FILE)

    @classmethod
    def from_bytes(cls: type[T], data: bytes, path: str | Path = "") -> T:
        """Check the schema tag and read the vertices of ``data`` read from ``path``."""
        rerun = f"run the {cls.STAGE} stage again" if cls.STAGE else "write it again"
        tags = [c.split(None, 1)[1] for c in ply_comments(data) if c.startswith("schema ") and " " in c]
        if not tags:
            raise ArtefactError(f"not a {cls.KIND} PLY file, or one written before its schema was versioned: "
                                f"{rerun}", path)
        if tags[0] != cls.schema_tag():
            kind, _, version = tags[0].rpartition("/")
            if kind == cls.KIND:
                raise ArtefactError(f"schema version {version} of {cls.KIND}, this uvrsab reads {cls.SCHEMA}: "
                                    f"{rerun}", path)
            raise ArtefactError(f"a {tags[0]!r} file where {cls.schema_tag()!r} was expected", path)
        try:
            v = read_ply_vertices(data)
        except ValueError as exc:
            raise ArtefactError(f"{exc}; {rerun}", path) from None
        rgb = np.round(ply_colours(v) * 255.0).astype(np.uint8)
        return cls(ply_points(v), rgb, v["model"].astype(int) if "model" in v else None)


class SfmCloud(PointCloud):
    """The sfm stage's cloud, sparse and dense, every point with its model."""
    FILE = "sfm/points.ply"
    STAGE = "sfm"


class GapCloud(PointCloud):
    """The distance stage's cleaned cloud, the two measured sides coloured (red: A, blue: B)."""
    FILE = "distance/points.ply"
    STAGE = "distance"
