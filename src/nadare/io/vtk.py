"""Particle snapshots as VTK XML UnstructuredGrid (.vtu, binary base64, zlib-compressed)
plus a .pvd collection that ParaView opens as a time series.

Compression follows the VTK XML format (``compressor="vtkZLibDataCompressor"``): each
array is cut into blocks of 32 KiB that are compressed one by one, and its base64 text
is the encoded header [number of blocks, block size, size of the last block,
compressed size of each block] (UInt64) followed by the separately encoded compressed
blocks. zlib level 1: a 40k-particle snapshot of the piles case (positions, velocity,
speed, pressure, kind, id) is 0.78 MB against 4.76 MB uncompressed, written in 56 ms;
level 6 gains 7 % more for 4× the time (measured 2026-12-21).
"""

from __future__ import annotations

import base64
import zlib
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


#: Uncompressed bytes per compressed block (VTK's default).
BLOCK_BYTES = 32768
#: zlib level of the snapshots: 1 is fast, and higher levels gain little on float data.
ZLIB_LEVEL = 1


def _encode(array: np.ndarray) -> str:
    """The base64 text of an array, zlib-compressed in blocks (module docstring)."""
    data = np.ascontiguousarray(array).tobytes()
    blocks = [
        zlib.compress(data[a : a + BLOCK_BYTES], ZLIB_LEVEL)
        for a in range(0, len(data), BLOCK_BYTES)
    ]
    last = len(data) - (len(blocks) - 1) * BLOCK_BYTES if blocks else 0
    header = np.array([len(blocks), BLOCK_BYTES, last, *map(len, blocks)], dtype=np.uint64)
    encoded = base64.b64encode(header.tobytes()) + base64.b64encode(b"".join(blocks))
    return encoded.decode("ascii")


def _decode(text: str, compressed: bool) -> bytes:
    """The raw bytes of a DataArray's base64 text (written by _encode, or uncompressed
    with one UInt64 size header, as nadare wrote before 2026-12-21)."""
    text = text.strip()
    if not compressed:
        raw = base64.b64decode(text)
        size = int(np.frombuffer(raw[:8], dtype=np.uint64)[0])
        return raw[8 : 8 + size]
    count = int(np.frombuffer(base64.b64decode(text[:32])[:8], dtype=np.uint64)[0])
    header_chars = 4 * -(-(3 + count) * 8 // 3)
    header = np.frombuffer(base64.b64decode(text[:header_chars]), dtype=np.uint64)
    body = base64.b64decode(text[header_chars:])
    out, a = [], 0
    for size in header[3 : 3 + count].astype(np.int64):
        out.append(zlib.decompress(body[a : a + size]))
        a += size
    return b"".join(out)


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
        'header_type="UInt64" compressor="vtkZLibDataCompressor">\n<UnstructuredGrid>\n',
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

    compressed = root.get("compressor") is not None

    def decode(el) -> np.ndarray:
        raw = _decode(el.text or "", compressed)
        arr = np.frombuffer(raw, dtype=types[el.get("type")])
        c = int(el.get("NumberOfComponents", "1"))
        return arr.reshape(-1, c) if c > 1 else arr

    piece = root.find("UnstructuredGrid/Piece")
    points = decode(piece.find("Points/DataArray"))
    fields = {el.get("Name"): decode(el) for el in piece.find("PointData")}
    return points, fields
