"""XDMF beside a trajectory, so ParaView and VisIt open a run as particles over time.

``trajectory.xdmf`` is a small XML file (XDMF 3) that points into ``trajectory.h5``
without copying it: one temporal collection with a grid per snapshot; each grid is the
particles as a Polyvertex topology (one point per particle) with their positions as XY
geometry, and every per-particle field of the snapshot as a node attribute: scalars
(density, pressure, kind, platelet flag, activation, ...) and 2-vectors (velocity,
acceleration). Pair sums kept only for the next step (``bsum``, ``moment``) are left out.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np

from sphjax.running import atomic

INTERNAL = ("x", "bsum", "moment", "grad_rho")  # x is the geometry; the others are lagged pass sums


def number_type(dtype: np.dtype) -> tuple[str, int]:
    """XDMF NumberType and Precision (bytes) for a dataset's dtype (bool: unsigned char)."""
    dtype = np.dtype(dtype)
    if dtype == np.bool_:
        return "UChar", 1
    kinds = {"f": "Float", "i": "Int", "u": "UInt"}
    if dtype.kind not in kinds:
        raise TypeError(f"no XDMF number type for {dtype}")
    return kinds[dtype.kind], dtype.itemsize


def _data_item(parent, h5_name: str, dataset: h5py.Dataset) -> ET.Element:
    kind, precision = number_type(dataset.dtype)
    item = ET.SubElement(
        parent,
        "DataItem",
        Dimensions=" ".join(str(n) for n in dataset.shape),
        NumberType=kind,
        Precision=str(precision),
        Format="HDF",
    )
    item.text = f"{h5_name}:{dataset.name}"
    return item


def write(trajectory, path=None) -> Path:
    """Write the XDMF description of ``trajectory`` (an h5 file with /snapshots/NNN groups)
    to ``path`` (default: beside it, same name, ``.xdmf``); returns the path."""
    trajectory = Path(trajectory)
    path = trajectory.with_suffix(".xdmf") if path is None else Path(path)
    root = ET.Element("Xdmf", Version="3.0")
    domain = ET.SubElement(root, "Domain")
    series = ET.SubElement(
        domain, "Grid", Name="particles", GridType="Collection", CollectionType="Temporal"
    )
    h5_name = trajectory.name if trajectory.parent == path.parent else str(trajectory.resolve())
    with h5py.File(trajectory, "r") as f:
        for name in sorted(f["snapshots"]):
            g = f["snapshots"][name]
            n, dim = g["x"].shape
            grid = ET.SubElement(series, "Grid", Name=name, GridType="Uniform")
            ET.SubElement(grid, "Time", Value=repr(float(g.attrs["t"])))
            ET.SubElement(
                grid,
                "Topology",
                TopologyType="Polyvertex",
                NumberOfElements=str(n),
                NodesPerElement="1",
            )
            geometry = ET.SubElement(grid, "Geometry", GeometryType="XY" if dim == 2 else "XYZ")
            _data_item(geometry, h5_name, g["x"])
            for field in sorted(g):
                ds = g[field]
                if field in INTERNAL or ds.shape[0] != n:
                    continue
                if ds.ndim == 1:
                    kind = "Scalar"
                elif ds.shape == (n, dim):
                    kind = "Vector"
                else:
                    continue
                attr = ET.SubElement(
                    grid, "Attribute", Name=field, AttributeType=kind, Center="Node"
                )
                _data_item(attr, h5_name, ds)
    ET.indent(root)
    return atomic.write_text(
        path, '<?xml version="1.0" ?>\n' + ET.tostring(root, encoding="unicode") + "\n"
    )
