"""PLY point clouds as plain arrays: what the sfm stage writes and the stages after it read.

``write_ply_bytes`` writes binary little-endian x, y, z (float), red, green, blue (uchar) and,
when given, ``model`` (ushort: which separately placed SfM model a point belongs to).
``read_ply_vertices`` reads any PLY vertex element (binary little-endian or ASCII) into a dict
of columns, so a reader never depends on which optional properties a writer added.
"""

from __future__ import annotations

import numpy as np

_TYPES = {"float": "<f4", "float32": "<f4", "double": "<f8", "float64": "<f8", "uchar": "u1", "uint8": "u1",
          "char": "i1", "int8": "i1", "int": "<i4", "int32": "<i4", "uint": "<u4", "uint32": "<u4",
          "short": "<i2", "int16": "<i2", "ushort": "<u2", "uint16": "<u2"}


def write_ply_bytes(xyz: np.ndarray, rgb: np.ndarray, model: np.ndarray | None = None,
                    comments: tuple[str, ...] = ()) -> bytes:
    """Binary little-endian PLY: float x, y, z, uchar red, green, blue and optionally ushort model;
    ``comments``: header comment lines (one line each)."""
    n = len(xyz)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")]
    if model is not None:
        fields.append(("model", "<u2"))
    props = "".join(f"property {'float' if t == '<f4' else 'uchar' if t == 'u1' else 'ushort'} {name}\n"
                    for name, t in fields)
    notes = "".join(f"comment {c}\n" for c in comments)
    header = f"ply\nformat binary_little_endian 1.0\n{notes}element vertex {n}\n{props}end_header\n".encode()
    rec = np.zeros(n, dtype=fields)
    if n:
        rec["x"], rec["y"], rec["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
        rec["red"], rec["green"], rec["blue"] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
        if model is not None:
            rec["model"] = model
    return header + rec.tobytes()


def read_ply_vertices(data: bytes) -> dict[str, np.ndarray]:
    """The vertex element's columns by property name. ValueError for what is not a readable PLY."""
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise ValueError("not a PLY file")
    header = data[:end].decode("ascii", "replace").splitlines()
    body = data[data.index(b"\n", end) + 1:]
    n, props, fmt, in_vertex = 0, [], "ascii", False
    for line in header:
        parts = line.split()
        if parts[:1] == ["format"]:
            fmt = parts[1]
        elif parts[:2] == ["element", "vertex"]:
            n, in_vertex = int(parts[2]), True
        elif parts[:1] == ["element"]:
            in_vertex = False
        elif parts[:1] == ["property"] and in_vertex:
            if parts[1] == "list" or parts[1] not in _TYPES:
                raise ValueError(f"unsupported vertex property {' '.join(parts[1:])!r}")
            props.append((parts[-1], _TYPES[parts[1]]))
    names = [p for p, _ in props]
    if not all(c in names for c in "xyz"):
        raise ValueError("the PLY vertices have no x, y, z")
    if fmt == "ascii":
        rows = [list(map(float, ln.split())) for ln in body.decode("ascii", "replace").splitlines()[:n]]
        arr = np.array(rows, float).reshape(len(rows), len(names)) if rows else np.zeros((0, len(names)))
        return {name: arr[:, k] for k, name in enumerate(names)}
    if fmt != "binary_little_endian":
        raise ValueError(f"unsupported PLY format {fmt!r}")
    dtype = np.dtype(props)
    if len(body) < n * dtype.itemsize:
        raise ValueError(f"the PLY file is truncated ({len(body)} bytes of vertices, {n * dtype.itemsize} expected)")
    rec = np.frombuffer(body[: n * dtype.itemsize], dtype=dtype, count=n)
    return {name: rec[name] for name in names}


def ply_comments(data: bytes) -> list[str]:
    """The header's comment lines (without ``comment``); [] for what is not a PLY header."""
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        return []
    return [ln[len("comment "):].strip() for ln in data[:end].decode("ascii", "replace").splitlines()
            if ln.startswith("comment ")]


def ply_points(vertices: dict[str, np.ndarray]) -> np.ndarray:
    """(N, 3) float ENU metres."""
    return np.column_stack([vertices["x"], vertices["y"], vertices["z"]]).astype(float)


def ply_colours(vertices: dict[str, np.ndarray]) -> np.ndarray:
    """(N, 3) RGB in [0, 1]; grey when the cloud has no colours."""
    if all(c in vertices for c in ("red", "green", "blue")):
        columns = [vertices[c] for c in ("red", "green", "blue")]
        rgb = np.column_stack(columns).astype(float)
        return rgb / 255.0 if np.issubdtype(columns[0].dtype, np.integer) else rgb
    return np.full((len(vertices["x"]), 3), 0.5)
