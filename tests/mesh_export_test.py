#!/usr/bin/python3
"""Peer oracle for `mvis export --to vtu|xdmf`: VTK (python3-vtk9) reads the
VTU, h5py and an XML parser read the XDMF pair, and both must hold exactly
the store's mesh: the same point count, positions and species, the same
tets and surface triangles (connectivity row for row), the surface vertex
normals, every store scalar, and the tet volume VTK computes must equal the
volume `mvis info` reports. Bad uses must fail with a one-line error.

Usage: mesh_export_test.py PATH/TO/mvis
Prints 'N passed, M failed' and exits non-zero on any failure.
"""
import json
import os
import sys
import tempfile
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import vtk
from vtk.util.numpy_support import vtk_to_numpy

MVIS = sys.argv[1]
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from peer_check import Checks, read_vtu  # noqa: E402

CHECKS = Checks(MVIS)
check = CHECKS.check
mvis = CHECKS.run


def present(f, path):
    """A stage's group is reachable: the store links /mvis/tetra, /mvis/surface and /mvis/defects to its stage
    files (STORE.d/), and a link dangles until its stage has run."""
    try:
        return f.get(path) is not None
    except KeyError:
        return False


def store_mesh(path):
    with h5py.File(path, "r") as f:
        return {
            "pos": f["/particles/all/position"][()],
            "species": f["/particles/all/species"][()],
            "id": f["/particles/all/id"][()],
            "tets": f["/mvis/tetra/cells"][()],
            "tris": f["/mvis/surface/triangles"][()],
            "vnormals": f["/mvis/surface/vertex_normals"][()],
            "scalars": {n: f[f"/mvis/scalars/{n}"][()] for n in f["/mvis/scalars"]} if "/mvis/scalars" in f else {},
            "names": [s.decode() if isinstance(s, bytes) else s for s in f["/mvis/species/name"][()]],
            "defects": {"defect_" + k: f[f"/mvis/defects/{k}"][()] for k in
                        ("site", "positional", "vacancy", "extra", "positional_norm", "vacancy_norm", "extra_norm",
                         "scalar")} if present(f, "/mvis/defects") else {},
        }


def tet_volumes(g, t):
    """VTK's own signed volumes of the first t cells (the tets)."""
    sizes = vtk.vtkCellSizeFilter()
    sizes.SetInputData(g)
    sizes.SetComputeVertexCount(False)
    sizes.SetComputeLength(False)
    sizes.SetComputeArea(False)
    sizes.Update()
    return vtk_to_numpy(sizes.GetOutput().GetCellData().GetArray("Volume"))[:t]


def check_vtu(tag, path, s, info):
    g = read_vtu(path)
    n, t, f = len(s["pos"]), len(s["tets"]), len(s["tris"])
    check(f"{tag} points", g.GetNumberOfPoints() == n, f"{g.GetNumberOfPoints()} != {n}")
    check(f"{tag} cells", g.GetNumberOfCells() == t + f, f"{g.GetNumberOfCells()} != {t + f}")
    types = vtk_to_numpy(g.GetCellTypesArray())
    check(f"{tag} cell types", (types[:t] == vtk.VTK_TETRA).all() and (types[t:] == vtk.VTK_TRIANGLE).all())
    conn = vtk_to_numpy(g.GetCells().GetConnectivityArray())
    # the store's tets, each reordered into VTK's orientation (issue 18 item 7)
    check(f"{tag} tets", np.array_equal(np.sort(conn[: 4 * t].reshape(-1, 4), axis=1), s["tets"]))
    check(f"{tag} triangles", np.array_equal(conn[4 * t:].reshape(-1, 3), s["tris"]))
    check(f"{tag} positions", np.array_equal(vtk_to_numpy(g.GetPoints().GetData()), s["pos"]))
    pd = g.GetPointData()
    check(f"{tag} species", np.array_equal(vtk_to_numpy(pd.GetArray("species")), s["species"]))
    check(f"{tag} id", np.array_equal(vtk_to_numpy(pd.GetArray("id")), s["id"]))
    check(f"{tag} normals", np.array_equal(vtk_to_numpy(pd.GetArray("Normals")), s["vnormals"]))
    for name, v in s["scalars"].items():
        a = pd.GetArray(name)
        check(f"{tag} scalar {name}", a is not None and np.array_equal(vtk_to_numpy(a), v))
    for name, v in s["defects"].items():
        a = pd.GetArray(name)
        check(f"{tag} {name}", a is not None and np.array_equal(vtk_to_numpy(a), v))
    names = g.GetFieldData().GetAbstractArray("species_names")
    check(f"{tag} species names", names is not None and
          [names.GetValue(i) for i in range(names.GetNumberOfValues())] == s["names"])
    surf = vtk_to_numpy(g.GetCellData().GetArray("surface"))
    check(f"{tag} surface flag", (surf[:t] == 0).all() and (surf[t:] == 1).all())
    # VTK's own measure of the tets against the volume prep reported
    vol = tet_volumes(g, t)
    check(f"{tag} volume", abs(abs(vol).sum() - info["mesh"]["volume"]) <= 1e-9 * info["mesh"]["volume"],
          f"{abs(vol).sum()} vs {info['mesh']['volume']}")
    check(f"{tag} no flat tet", (abs(vol) > 0).all())
    # VTK's orientation: points 0, 1, 2 counter-clockwise seen from point 3, so every volume is positive
    check(f"{tag} tets in VTK's orientation", (vol > 0).all(), f"{int((vol <= 0).sum())} of {t} not positive")
    q = vtk.vtkMeshQuality()
    q.SetInputData(g)
    q.SetTetQualityMeasureToVolume()
    q.Update()
    qv = vtk_to_numpy(q.GetOutput().GetCellData().GetArray("Quality"))[:t]
    check(f"{tag} mesh quality volume positive", (qv > 0).all(), f"{int((qv <= 0).sum())} of {t} not positive")


def check_xdmf(tag, path, s):
    heavy_dir = os.path.dirname(path)
    root = ET.parse(path).getroot()
    grids = {g.get("Name"): g for g in root.iter("Grid") if g.get("GridType") == "Uniform"}
    check(f"{tag} grids", set(grids) == {"volume", "surface"}, str(set(grids)))

    def data(item):
        fname, dset = item.text.strip().split(":", 1)
        with h5py.File(os.path.join(heavy_dir, fname), "r") as f:
            a = f[dset][()]
        dims = tuple(int(x) for x in item.get("Dimensions").split())
        check(f"{tag} dims {dset}", a.shape == dims, f"{a.shape} != {dims}")
        return a

    for name, want, kind in (("volume", s["tets"], "Tetrahedron"), ("surface", s["tris"], "Triangle")):
        g = grids.get(name)
        if g is None:
            continue
        topo = g.find("Topology")
        check(f"{tag} {name} topology", topo.get("TopologyType") == kind and
              int(topo.get("NumberOfElements")) == len(want))
        cells = data(topo.find("DataItem"))
        if name == "volume":
            # each tet reordered into VTK's orientation (issue 18 item 7): positive signed volume
            p = s["pos"]
            a, b, c, e = (p[cells[:, k]] for k in range(4))
            signed = np.einsum("ij,ij->i", np.cross(b - a, c - a), e - a)
            check(f"{tag} {name} orientation", (signed > 0).all(), f"{int((signed <= 0).sum())} not positive")
            cells = np.sort(cells, axis=1)
        check(f"{tag} {name} cells", np.array_equal(cells, want))
        check(f"{tag} {name} geometry", np.array_equal(data(g.find("Geometry/DataItem")), s["pos"]))
        attrs = {a.get("Name"): data(a.find("DataItem")) for a in g.findall("Attribute")}
        check(f"{tag} {name} species", np.array_equal(attrs.get("species"), s["species"]))
        check(f"{tag} {name} normals", np.array_equal(attrs.get("Normals"), s["vnormals"]))
        for sc, v in list(s["scalars"].items()) + list(s["defects"].items()):
            check(f"{tag} {name} scalar {sc}", np.array_equal(attrs.get(sc), v))


with tempfile.TemporaryDirectory() as d:
    j = lambda name: os.path.join(d, name)
    # a rock-salt crack and a cavity sample, several bricks each
    for sample, atoms, bricks in (("nacl-cracked", 4000, 900), ("cacuo2-spiral", 6000, 1500)):
        mvis("gen", sample, "--atoms", str(atoms), "-o", j(sample + ".dump"))
        store = j(sample + ".h5")
        # the crack with its crystal spec, so prep adds the defect channels
        spec = ["--crystal", j(sample + ".dump.crystal.toml")] if sample == "nacl-cracked" else []
        mvis("import", j(sample + ".dump"), "-o", store, "--brick-atoms", str(bricks), *spec)
        bad = mvis("export", store, "--to", "vtu", "-o", j(sample + ".vtu"), ok=False)
        check(f"{sample} no mesh yet", bad.returncode != 0 and "mvis prep" in bad.stderr and
              bad.stderr.count("\n") == 1 and not os.path.exists(j(sample + ".vtu")), bad.stderr)
        mvis("prep", store)
        info = json.loads(mvis("info", store, "--json").stdout)
        s = store_mesh(store)
        check(f"{sample} has a surface", len(s["tris"]) > 0 and len(s["tets"]) > 0)
        check(f"{sample} defect channels", bool(s["defects"]) == (sample == "nacl-cracked") and
              (not s["defects"] or (s["defects"]["defect_scalar"] > 0).any()))
        mvis("export", store, "--to", "vtu", "-o", j(sample + ".vtu"))
        check_vtu(sample + " vtu", j(sample + ".vtu"), s, info)
        mvis("export", store, "--to", "xdmf", "-o", j(sample + ".xmf"))
        check_xdmf(sample + " xdmf", j(sample + ".xmf"), s)
        again = mvis("export", store, "--to", "xdmf", "-o", j(sample + ".xmf"), ok=False)
        check(f"{sample} no overwrite", again.returncode != 0 and "--force" in again.stderr, again.stderr)
        # an XDMF whose data file would be the store itself is refused even with --force
        os.symlink(store, j("alias.xmf.h5")) if not os.path.exists(j("alias.xmf.h5")) else None
        clash = mvis("export", store, "--to", "xdmf", "-o", j("alias.xmf"), "--force", ok=False)
        check(f"{sample} store kept", clash.returncode != 0 and "store itself" in clash.stderr and
              h5py.is_hdf5(store), clash.stderr)
        os.remove(j("alias.xmf.h5"))
    # a periodic cell (issue 17): tets across the faces are written with image
    # copies of their vertices (extra points carrying the atom's id), so VTK
    # sees the cell filled: the volumes sum to the cell volume, all positive
    rng = np.random.default_rng(4)
    L, n = 18.0, 700
    pts = np.round(rng.random((n, 3)) * L, 6)
    with open(j("pbc.dump"), "w") as f:
        f.write(f"ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n{n}\nITEM: BOX BOUNDS pp pp pp\n0 {L}\n0 {L}\n0 {L}\n"
                "ITEM: ATOMS id type x y z\n")
        for i, p in enumerate(pts):
            f.write(f"{i + 1} 1 {p[0]:.6f} {p[1]:.6f} {p[2]:.6f}\n")
    mvis("import", j("pbc.dump"), "-o", j("pbc.h5"), "--brick-atoms", "150")
    mvis("prep", j("pbc.h5"), "--alpha", "none")
    mvis("export", j("pbc.h5"), "--to", "vtu", "-o", j("pbc.vtu"))
    with h5py.File(j("pbc.h5"), "r") as h:
        cells = h["/mvis/tetra/cells"][()]
        images = h["/mvis/tetra/images"][()].reshape(-1, 4, 3)
    g = read_vtu(j("pbc.vtu"))
    t = len(cells)
    extra = {(int(c), tuple(int(x) for x in im)) for cs, ims in zip(cells, images) for c, im in zip(cs, ims) if im.any()}
    check("periodic vtu points = atoms + image copies", g.GetNumberOfPoints() == n + len(extra),
          f"{g.GetNumberOfPoints()} vs {n} + {len(extra)}")
    check("periodic vtu has image copies", len(extra) > 50, str(len(extra)))
    vol = tet_volumes(g, t)
    check("periodic vtu volumes sum to the cell", abs(vol.sum() - L ** 3) <= 1e-6 * L ** 3, f"{vol.sum()} vs {L ** 3}")
    check("periodic vtu tets positive", (vol > 0).all(), f"{int((vol <= 0).sum())} of {t}")
    vid = vtk_to_numpy(g.GetPointData().GetArray("id"))
    pos = vtk_to_numpy(g.GetPoints().GetData())
    # every image point carries its atom's id, at the atom's position plus whole cells
    by_id = {int(vid[i]): pos[i] for i in range(n)}
    off = pos[n:] - np.array([by_id[int(k)] for k in vid[n:]])
    check("periodic vtu image points are whole-cell copies",
          len(off) > 0 and np.allclose(off / L, np.round(off / L), atol=1e-9) and (np.abs(np.round(off / L)).sum(axis=1) > 0).all())
    # XDMF: the same points in its data file, and the tets index them
    mvis("export", j("pbc.h5"), "--to", "xdmf", "-o", j("pbc.xmf"))
    with h5py.File(j("pbc.xmf.h5"), "r") as h:
        geo, tets, xid = h["geometry"][()], h["tets"][()], h["id"][()]
    check("periodic xdmf points = the vtu's", np.array_equal(geo, pos) and np.array_equal(xid, vid))
    a, b, c, e = (geo[tets[:, k]] for k in range(4))
    xvol = np.einsum("ij,ij->i", np.cross(b - a, c - a), e - a) / 6
    check("periodic xdmf volumes sum to the cell", abs(xvol.sum() - L ** 3) <= 1e-6 * L ** 3 and (xvol > 0).all(),
          f"{xvol.sum()} vs {L ** 3}")
    unknown = mvis("export", j("nacl-cracked.h5"), "--to", "stl", "-o", j("x.stl"), ok=False)
    check("unknown format", unknown.returncode != 0 and "vtu" in unknown.stderr, unknown.stderr)

CHECKS.finish()
