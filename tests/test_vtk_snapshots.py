"""Particle snapshots (.vtu): zlib-compressed in blocks as the VTK XML format specifies,
read back exactly by our reader and by an independent one (meshio, Schlömer et al.,
https://github.com/nschloe/meshio), smaller than raw, and snapshots of older runs
(uncompressed) still readable."""

import base64

import meshio
import numpy as np

from nadare.io.vtk import BLOCK_BYTES, read_vtu, write_vtu


def _fields(n: int, rng) -> dict[str, np.ndarray]:
    return {
        "velocity": rng.normal(size=(n, 3)),
        "pressure": np.round(rng.random(n) * 3e4, 1),
        "kind": rng.integers(0, 4, n).astype(np.int8),
        "id": np.arange(n, dtype=np.int64) * 7,
    }


def test_compressed_snapshot_reads_back_exactly_here_and_in_meshio(tmp_path):
    rng = np.random.default_rng(0)
    n = 5000  # 120 kB of positions: several compressed blocks
    assert n * 24 > 3 * BLOCK_BYTES
    pos = np.round(rng.random((n, 3)) * 50.0, 3) + [1.0e6, 5.0e6, 2.0e3]  # UTM-like
    fields = _fields(n, rng)
    path = tmp_path / "p.vtu"
    write_vtu(path, pos, fields)
    pts, got = read_vtu(path)
    assert np.array_equal(pts, pos)
    for name, value in fields.items():
        assert got[name].dtype == value.dtype and np.array_equal(got[name], value)
    mesh = meshio.read(path)
    assert np.array_equal(mesh.points, pos)
    assert np.array_equal(mesh.point_data["velocity"], fields["velocity"])
    assert np.array_equal(mesh.point_data["pressure"].ravel(), fields["pressure"])
    assert np.array_equal(mesh.point_data["id"].ravel(), fields["id"])
    raw = sum(v.nbytes for v in fields.values()) + pos.nbytes + n * (8 + 8 + 1)
    assert path.stat().st_size < 0.75 * raw * 4 / 3  # below the uncompressed base64


def test_empty_and_two_dimensional_snapshots(tmp_path):
    write_vtu(tmp_path / "e.vtu", np.zeros((0, 2)), {"pressure": np.zeros(0)})
    pts, got = read_vtu(tmp_path / "e.vtu")
    assert pts.shape == (0, 3) and got["pressure"].shape == (0,)
    pos = np.array([[0.5, 1.5], [2.0, -1.0]])
    write_vtu(tmp_path / "d2.vtu", pos, {"velocity": np.ones((2, 2))})
    pts, got = read_vtu(tmp_path / "d2.vtu")
    assert np.array_equal(pts[:, :2], pos) and np.all(pts[:, 2] == 0)
    assert np.array_equal(got["velocity"], [[1, 1, 0], [1, 1, 0]])
    assert np.array_equal(meshio.read(tmp_path / "d2.vtu").points[:, :2], pos)


def test_uncompressed_snapshot_of_an_older_run_is_still_read(tmp_path):
    """The format nadare wrote before the compression: one UInt64 size, then the data."""

    def array(name: str, a: np.ndarray, t: str, c: int) -> str:
        data = a.tobytes()
        text = base64.b64encode(np.array([len(data)], np.uint64).tobytes() + data).decode()
        return (
            f'<DataArray type="{t}" Name="{name}" NumberOfComponents="{c}" '
            f'format="binary">{text}</DataArray>'
        )

    pos = np.array([[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]])
    p = np.array([10.0, 20.0])
    xml = (
        '<?xml version="1.0"?><VTKFile type="UnstructuredGrid" version="1.0" '
        'byte_order="LittleEndian" header_type="UInt64"><UnstructuredGrid>'
        '<Piece NumberOfPoints="2" NumberOfCells="2"><PointData>'
        + array("pressure", p, "Float64", 1)
        + "</PointData><Points>"
        + array("Points", pos, "Float64", 3)
        + "</Points></Piece></UnstructuredGrid></VTKFile>"
    )
    (tmp_path / "old.vtu").write_text(xml)
    pts, got = read_vtu(tmp_path / "old.vtu")
    assert np.array_equal(pts, pos) and np.array_equal(got["pressure"], p)
