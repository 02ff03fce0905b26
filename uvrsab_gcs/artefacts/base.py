"""What every typed artefact shares: its file in the flight dataset, its kind and schema version,
and a clear error when the file is missing, older, or of another kind.

A JSON artefact is a dataclass whose fields are the file's keys (the JSON names are a contract:
outside tools read them). ``save(ds)`` writes the fields plus ``"schema": "KIND/N"`` atomically
through the dataset; ``load(ds)`` checks that tag and the required keys before it builds the
dataclass. A file without the tag was written before the artefacts were typed: the error says
which stage to run again. (OpenSfM's ``DataSet.load_reconstruction`` is the model.)
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, ClassVar, TypeVar

from ..errors import UserError

T = TypeVar("T", bound="JsonArtefact")


class ArtefactError(UserError):
    """An artefact file that cannot be read as its type: missing, foreign, older or incomplete."""


@dataclasses.dataclass
class JsonArtefact:
    FILE: ClassVar[str] = ""    # its name inside the dataset, the one place it is spelt
    KIND: ClassVar[str] = ""    # e.g. "uvrsab.mosaic"
    SCHEMA: ClassVar[int] = 1   # bump when a key changes meaning or goes away
    STAGE: ClassVar[str] = ""   # the stage that writes it (named in errors)

    @classmethod
    def schema_tag(cls) -> str:
        return f"{cls.KIND}/{cls.SCHEMA}"

    def to_json(self) -> dict[str, Any]:
        """The file's keys (override for nested types)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls: type[T], data: dict[str, Any]) -> T:
        """The dataclass from the file's keys (override for nested types); unknown keys are kept
        out, a missing required key is the caller's ``ArtefactError``."""
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})

    @classmethod
    def exists(cls, ds) -> bool:
        return ds.has(cls.FILE)

    def save(self, ds, by: str | None = None) -> Path:
        return ds.write_json(self.FILE, {"schema": self.schema_tag(), **self.to_json()}, by=by or self.STAGE or None)

    @classmethod
    def load(cls: type[T], ds) -> T:
        path = ds.root / cls.FILE
        if not ds.has(cls.FILE):
            raise ArtefactError(f"no {cls.FILE} in the dataset (run the {cls.STAGE or 'stage that writes it'} stage)", ds.root)
        try:
            data = ds.read_json(cls.FILE)
        except ValueError as exc:
            raise ArtefactError(f"not valid JSON ({exc}); run the {cls.STAGE} stage again", path) from None
        return cls.from_file_data(data, path)

    @classmethod
    def read_keys(cls, ds) -> tuple[dict[str, Any] | None, str | None]:
        """For a reader that only shows the file (the report): its keys read through the type, and
        what to tell the reader about it (None: nothing). A stage reads with ``load``; this one
        forgives a file from before the schema tags (no ``schema``: the keys were the same), shown
        as it is with a note saying which stage to run again; a foreign, newer, broken or
        incomplete file is None with the ``ArtefactError``'s text."""
        try:
            return {"schema": cls.schema_tag(), **cls.load(ds).to_json()}, None
        except ArtefactError as exc:
            try:
                data = ds.read_json(cls.FILE)
            except (ValueError, UserError):
                data = None
            if isinstance(data, dict) and "schema" not in data:
                return data, (f"{cls.FILE} was written before artefacts carried a schema tag: shown as it is; "
                              f"run the {cls.STAGE or 'stage that writes it'} stage again to refresh it")
            return None, f"left out of the report: {exc}"

    @classmethod
    def from_file_data(cls: type[T], data: Any, path: str | Path = "") -> T:
        """Check the schema tag and the required keys of ``data`` read from ``path``."""
        rerun = f"run the {cls.STAGE} stage again" if cls.STAGE else "write it again"
        tag = data.get("schema") if isinstance(data, dict) else None
        if tag is None:
            raise ArtefactError(f"not a {cls.KIND} file, or one written before its schema was versioned: {rerun}", path)
        if tag != cls.schema_tag():
            kind, _, version = str(tag).rpartition("/")
            if kind == cls.KIND:
                raise ArtefactError(f"schema version {version} of {cls.KIND}, this uvrsab reads {cls.SCHEMA}: {rerun}", path)
            raise ArtefactError(f"a {tag!r} file where {cls.schema_tag()!r} was expected", path)
        required = [f.name for f in dataclasses.fields(cls)
                    if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
        missing = [name for name in required if name not in data]
        if missing:
            raise ArtefactError(f"{cls.KIND} file lacks {', '.join(missing)}: {rerun}", path)
        return cls.from_json({k: v for k, v in data.items() if k != "schema"})
