"""Typed artefacts: what stages, the report, the TUI, batch and the demo pass through the flight
dataset, one small module per kind (see ``base``)."""

from .base import ArtefactError, JsonArtefact

__all__ = ["ArtefactError", "JsonArtefact"]
