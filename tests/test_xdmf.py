"""The XDMF beside a trajectory parses and points at the right datasets with the right shapes."""

import xml.etree.ElementTree as ET

import h5py
import numpy as np

from sphjax import scenes
from sphjax.running import io, xdmf
from sphjax.running.runner import pressure
from sphjax.running.simulation import build


def _trajectory(directory, times=(0.0, 1e-4, 2e-4)):
    scene = scenes.vessel(dx=2e-6, dt=None)
    sim = build(scene)
    state = sim.initial_state()
    for k, t in enumerate(times):
        moved = state._replace(t=np.float64(t), step=np.int32(10 * k), x=state.x + 1e-7 * k)
        io.write_snapshot(directory, moved, scene, pressure(sim, moved))
    return io.write_trajectory(directory), sim


def test_xdmf_points_at_existing_datasets(tmp_path):
    traj, sim = _trajectory(tmp_path)
    path = xdmf.write(traj)
    assert path == tmp_path / "trajectory.xdmf"
    root = ET.parse(path).getroot()
    collection = root.find("Domain/Grid")
    assert collection.get("GridType") == "Collection"
    assert collection.get("CollectionType") == "Temporal"
    grids = collection.findall("Grid")
    n = sim.n_particles
    with h5py.File(traj) as f:
        names = sorted(f["snapshots"])
        assert [g.get("Name") for g in grids] == names
        for grid, name in zip(grids, names, strict=True):
            assert float(grid.find("Time").get("Value")) == f["snapshots"][name].attrs["t"]
            topo = grid.find("Topology")
            assert topo.get("TopologyType") == "Polyvertex"
            assert int(topo.get("NumberOfElements")) == n
            assert grid.find("Geometry").get("GeometryType") == "XY"
            items = {"x": grid.find("Geometry/DataItem")}
            items |= {a.get("Name"): a.find("DataItem") for a in grid.findall("Attribute")}
            assert {"v", "rho", "p", "kind", "platelet", "activation"} <= set(items)
            for field, item in items.items():
                file, dataset = item.text.strip().split(":")
                assert (path.parent / file).exists()
                ds = f[dataset]
                assert dataset == f"/snapshots/{name}/{field}"
                assert tuple(int(d) for d in item.get("Dimensions").split()) == ds.shape
                assert ds.shape[0] == n
                kind, precision = xdmf.number_type(ds.dtype)
                assert (item.get("NumberType"), int(item.get("Precision"))) == (kind, precision)
            # the geometry is that snapshot's positions (snapshot k was shifted by k 1e-7 m)
            k = names.index(name)
            x = f[items["x"].text.strip().split(":")[1]][...]
            np.testing.assert_allclose(x - sim.layout.x, 1e-7 * k, atol=1e-18)
        vectors = {
            a.get("Name")
            for a in grids[0].findall("Attribute")
            if a.get("AttributeType") == "Vector"
        }
        assert vectors == {"v", "acc"}


def test_bool_reads_as_unsigned_char(tmp_path):
    # ParaView asks HDF5 for the declared type: the stored enum must convert to uint8
    traj, sim = _trajectory(tmp_path, times=(0.0,))
    with h5py.File(traj) as f:
        ds = f["snapshots/000000000/platelet"]
        out = np.zeros(ds.shape, np.uint8)
        ds.read_direct(out)
    assert np.array_equal(out, np.asarray(sim.layout.platelet, np.uint8))
