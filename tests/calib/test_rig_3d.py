"""3D export of the rig: frusta written as a binary PLY line set and read back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cdpr_calib.rig_3d import ROLE_COLOURS, frustum_points_base, write_rig_ply
from cdpr_datasets.site_presets import load_site_preset

_PLY_TYPES = {"double": "<f8", "int": "<i4", "uchar": "u1"}


def read_ply(path: Path) -> dict[str, np.ndarray]:
    """A PLY reader from the format's definition: the header's elements and properties, then
    the binary little-endian records, one structured array per element."""
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    lines = data[:end].decode("ascii").splitlines()
    assert lines[:2] == ["ply", "format binary_little_endian 1.0"], lines[:2]
    elements: list[tuple[str, int, list[tuple[str, str]]]] = []
    for line in lines[2:]:
        words = line.split()
        if words[0] == "element":
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property":
            elements[-1][2].append((words[2], _PLY_TYPES[words[1]]))
    out, offset = {}, end
    for name, count, props in elements:
        dt = np.dtype(props)
        out[name] = np.frombuffer(data, dtype=dt, count=count, offset=offset)
        offset += count * dt.itemsize
    assert offset == len(data), "trailing bytes after the last element"
    return out


def test_frusta_round_trip_through_ply(tmp_path: Path) -> None:
    rig, _, _ = load_site_preset()
    A = np.array([[7.0, 5.0, 5.4], [-7.0, 5.0, 5.4]])
    path = write_rig_ply(tmp_path / "rig.ply", rig.cameras, depth_m=0.4, extra_points_base=A)
    ply = read_ply(path)
    v, e = ply["vertex"], ply["edge"]
    pts = np.column_stack([v["x"], v["y"], v["z"]])
    n = len(rig.cameras)
    assert pts.shape == (5 * n + 2, 3)
    assert e.shape == (8 * n,)
    for j, cam in enumerate(rig.cameras):
        np.testing.assert_allclose(pts[5 * j], np.asarray(cam.T_base_cam)[:3, 3], atol=1e-12)
        # the image corners lie on rays through the centre at the given depth along z_cam
        p = frustum_points_base(cam, 0.4)
        np.testing.assert_allclose(pts[5 * j : 5 * j + 5], p, atol=1e-12)
        z_cam = np.asarray(cam.T_base_cam)[:3, 2]
        np.testing.assert_allclose((p[1:] - p[0]) @ z_cam, 0.4, atol=1e-9)
        # each frustum's 8 edges join its own 5 vertices, coloured by role
        ej = e[8 * j : 8 * j + 8]
        assert set(np.unique(np.column_stack([ej["vertex1"], ej["vertex2"]]))) == set(
            range(5 * j, 5 * j + 5)
        )
        rgb = np.round(255 * np.array(ROLE_COLOURS.get(cam.role, (0.3, 0.3, 0.3))))
        np.testing.assert_array_equal(ej["red"], rgb[0])
    np.testing.assert_allclose(pts[-2:], A, atol=0)


def test_open3d_reads_the_file_when_installed(tmp_path: Path) -> None:
    """The file is the line-set layout 3D viewers read (checked with Open3D when present; it
    is no longer a dependency of the project)."""
    o3d = pytest.importorskip("open3d", reason="open3d is not installed (optional viewer)")
    rig, _, _ = load_site_preset()
    path = write_rig_ply(tmp_path / "rig.ply", rig.cameras, depth_m=0.4)
    ls = o3d.io.read_line_set(str(path))
    ply = read_ply(path)
    np.testing.assert_allclose(np.asarray(ls.points)[:, 0], ply["vertex"]["x"], atol=0)
    np.testing.assert_array_equal(np.asarray(ls.lines)[:, 1], ply["edge"]["vertex2"])
    np.testing.assert_allclose(np.asarray(ls.colors)[:, 2], ply["edge"]["blue"] / 255.0, atol=0)


def test_an_edge_outside_the_vertices_is_refused() -> None:
    from cdpr_calib.rig_3d import LineSet, line_set_ply_bytes

    ls = LineSet(points=np.zeros((2, 3)), lines=np.array([[0, 2]]), colors=np.zeros((1, 3)))
    with pytest.raises(ValueError, match="outside the 2 vertices"):
        line_set_ply_bytes(ls)
