"""Particle snapshots as VTK XML UnstructuredGrid (.vtu, binary base64) plus a .pvd
collection that ParaView opens as a time series."""

from __future__ import annotations

import base64
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

_VTK_TYPES = {
    np.dtype(np.float64): "Float64",
    np.dtype(np.float32): "Float32",
    np.dtype(np.int64): "Int64",
    np.dtype(np.int32): "Int32",
    np.dtype(np.int8): "Int8",
    np.dtype(np.uint8): "UInt8",
}


def _encode(array: np.ndarray) -> str:
    data = np.ascontiguousarray(array).tobytes()
    header = np.array([len(data)], dtype=np.uint64).tobytes()
    return base64.b64encode(header + data).decode("ascii")


def _data_array(name: str, array: np.ndarray, components: int = 1) -> str:
    t = _VTK_TYPES[array.dtype]
    return (
        f'<DataArray type="{t}" Name={quoteattr(name)} NumberOfComponents="{components}" '
        f'format="binary">{_encode(array)}</DataArray>\n'
    )


def write_vtu(path: Path, position: np.ndarray, fields: dict[str, np.ndarray]) -> None:
    """One snapshot: points (always 3 components) with point data, one vertex cell each."""
    n, dim = position.shape
    pts = np.zeros((n, 3))
    pts[:, :dim] = position
    parts = [
        '<?xml version="1.0"?>\n',
        '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" '
        'header_type="UInt64">\n<UnstructuredGrid>\n',
        f'<Piece NumberOfPoints="{n}" NumberOfCells="{n}">\n<PointData>\n',
    ]
    for name, values in fields.items():
        values = np.asarray(values)
        if values.ndim == 2:
            vec = np.zeros((n, 3), dtype=values.dtype)
            vec[:, : values.shape[1]] = values
            parts.append(_data_array(name, vec, 3))
        else:
            parts.append(_data_array(name, values))
    parts += [
        "</PointData>\n<Points>\n",
        _data_array("Points", pts, 3),
        "</Points>\n<Cells>\n",
        _data_array("connectivity", np.arange(n, dtype=np.int64)),
        _data_array("offsets", np.arange(1, n + 1, dtype=np.int64)),
        _data_array("types", np.ones(n, dtype=np.uint8)),
        "</Cells>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n",
    ]
    tmp = Path(str(path) + ".tmp")
    tmp.write_text("".join(parts))
    tmp.replace(path)


def write_pvd(path: Path, entries: list[tuple[float, str]]) -> None:
    """The collection file listing (time, relative file name) pairs."""
    lines = ['<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n<Collection>\n']
    for t, name in entries:
        lines.append(f'<DataSet timestep="{t!r}" part="0" file={quoteattr(name)}/>\n')
    lines.append("</Collection>\n</VTKFile>\n")
    tmp = Path(str(path) + ".tmp")
    tmp.write_text("".join(lines))
    tmp.replace(path)


def read_vtu(path: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Points and point data of a file written by :func:`write_vtu` (for analysis/tests)."""
    import xml.etree.ElementTree as ET

    root = ET.parse(path).getroot()
    types = {v: k for k, v in _VTK_TYPES.items()}

    def decode(el) -> np.ndarray:
        raw = base64.b64decode(el.text.strip())
        size = int(np.frombuffer(raw[:8], dtype=np.uint64)[0])
        arr = np.frombuffer(raw[8 : 8 + size], dtype=types[el.get("type")])
        c = int(el.get("NumberOfComponents", "1"))
        return arr.reshape(-1, c) if c > 1 else arr

    piece = root.find("UnstructuredGrid/Piece")
    points = decode(piece.find("Points/DataArray"))
    fields = {el.get("Name"): decode(el) for el in piece.find("PointData")}
    return points, fields
