#!/usr/bin/python3
"""VTK oracle for a `prep --tetra pattern` mesh (issue 19): the tets and
surface triangles `mvis export --to vtu` writes (pattern tets expanded) are
one valid tetrahedralization whose boundary is the surface. On crystals
with defects (diamond with vacancies, CaCuO2 with its spiral cavity), in
bricks: no flat tet; every face held by one or two tets, the two on
opposite sides; the faces held once are exactly the surface triangles,
each oriented away from its tet; VTK's vtkFeatureEdges finds the surface
closed and manifold, vtkMassProperties' enclosed volume equals the sum of
vtkCellSizeFilter's tet volumes, which equals the volume `mvis info`
reports.

Usage: pattern_vtk_test.py PATH/TO/mvis
Prints 'N passed, M failed' and exits non-zero on any failure.
"""
import json
import os
import sys
import tempfile

import numpy as np
import vtk
from vtk.util.numpy_support import vtk_to_numpy

MVIS = sys.argv[1]
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from peer_check import Checks, read_vtu  # noqa: E402

CHECKS = Checks(MVIS)
check = CHECKS.check
mvis = CHECKS.run


def split_cells(g):
    conn = vtk_to_numpy(g.GetCells().GetConnectivityArray())
    off = vtk_to_numpy(g.GetCells().GetOffsetsArray())
    types = vtk_to_numpy(g.GetCellTypesArray())
    tets = np.array([conn[off[i]:off[i + 1]] for i in np.flatnonzero(types == vtk.VTK_TETRA)], dtype=np.int64)
    tris = np.array([conn[off[i]:off[i + 1]] for i in np.flatnonzero(types == vtk.VTK_TRIANGLE)], dtype=np.int64)
    return tets.reshape(-1, 4), tris.reshape(-1, 3), np.flatnonzero(types == vtk.VTK_TETRA)


def check_sample(tmp, gen, atoms, bricks):
    name = gen.split()[0]
    dump = os.path.join(tmp, name + ".dump")
    store = os.path.join(tmp, name + ".h5")
    vtu = os.path.join(tmp, name + ".vtu")
    mvis("gen", *gen.split(), "--atoms", str(atoms), "-o", dump, "--force")
    with open(dump) as f:
        text = f.read()
    with open(dump, "w") as f:  # free faces: the generators write a periodic box
        head, tail = text.split("ITEM: BOX BOUNDS", 1)
        line, rest = tail.split("\n", 1)
        f.write(head + "ITEM: BOX BOUNDS" + line.replace("pp", "ff") + "\n" + rest)
    mvis("import", dump, "-o", store, "--crystal", dump + ".crystal.toml", "--brick-atoms", str(bricks), "--force")
    mvis("prep", store, "--tetra", "pattern", "--no-defects")
    info = json.loads(mvis("info", store, "--json").stdout)["mesh"]
    check(f"{name}: a pattern mesh with implied tets", info["method"] == "pattern" and info["pattern_tets"] > 0,
          str(info))
    mvis("export", store, "--to", "vtu", "-o", vtu, "--force")
    g = read_vtu(vtu)
    pts = vtk_to_numpy(g.GetPoints().GetData()).astype(np.float64)
    tets, tris, tet_cells = split_cells(g)
    check(f"{name}: every tet and triangle exported", len(tets) == info["tets"] and
          len(tris) == info["surface_triangles"], f"{len(tets)} tets, {len(tris)} triangles; info {info}")
    # signed volumes from the points (rows ascending, so either sign), and VTK's own
    a, b, c, d = (pts[tets[:, k]] for k in range(4))
    signed = np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a)) / 6
    check(f"{name}: no flat tet", np.all(np.abs(signed) > 1e-9), f"smallest |volume| {np.abs(signed).min()}")
    sizes = vtk.vtkCellSizeFilter()
    sizes.SetInputData(g)
    sizes.SetComputeVolume(True)
    sizes.Update()
    vtk_vol = vtk_to_numpy(sizes.GetOutput().GetCellData().GetArray("Volume"))[tet_cells]
    total = float(np.abs(vtk_vol).sum())
    check(f"{name}: VTK's tet volumes sum to info's volume", abs(total - info["volume"]) <= 1e-9 * total,
          f"{total} vs {info['volume']}")
    # faces: held by one or two tets; two on opposite sides
    faces = {}
    for t, q in enumerate(tets):
        for i in range(4):
            f = tuple(sorted(int(q[j]) for j in range(4) if j != i))
            faces.setdefault(f, []).append(int(q[i]))
    over = [f for f, o in faces.items() if len(o) > 2]
    check(f"{name}: no face held by more than two tets", not over, f"{len(over)} faces, e.g. {over[:3]}")
    folded = 0
    for f, o in faces.items():
        if len(o) != 2:
            continue
        n = np.cross(pts[f[1]] - pts[f[0]], pts[f[2]] - pts[f[0]])
        s0, s1 = np.dot(n, pts[o[0]] - pts[f[0]]), np.dot(n, pts[o[1]] - pts[f[0]])
        folded += not (s0 * s1 < 0)
    check(f"{name}: the two tets of every interior face lie on opposite sides", folded == 0, f"{folded} faces")
    boundary = {f: o[0] for f, o in faces.items() if len(o) == 1}
    surface = {tuple(sorted(int(v) for v in t)) for t in tris}
    check(f"{name}: the faces held once are the surface triangles", set(boundary) == surface,
          f"{len(set(boundary) - surface)} boundary faces not surface, {len(surface - set(boundary))} the reverse")
    outward = sum(1 for t in tris if tuple(sorted(int(v) for v in t)) in boundary and
                  np.dot(np.cross(pts[t[1]] - pts[t[0]], pts[t[2]] - pts[t[0]]),
                         pts[boundary[tuple(sorted(int(v) for v in t))]] - pts[t[0]]) < 0)
    check(f"{name}: every surface triangle faces away from its tet", outward == len(tris), f"{outward} of {len(tris)}")
    # the surface alone, through VTK's filters
    poly = vtk.vtkPolyData()
    poly.SetPoints(g.GetPoints())
    cells = vtk.vtkCellArray()
    for t in tris:
        cells.InsertNextCell(3, [int(v) for v in t])
    poly.SetPolys(cells)
    edges = vtk.vtkFeatureEdges()
    edges.SetInputData(poly)
    edges.BoundaryEdgesOn()
    edges.NonManifoldEdgesOn()
    edges.FeatureEdgesOff()
    edges.ManifoldEdgesOff()
    edges.Update()
    check(f"{name}: the surface is closed and manifold (vtkFeatureEdges)", edges.GetOutput().GetNumberOfCells() == 0,
          f"{edges.GetOutput().GetNumberOfCells()} boundary or non-manifold edges")
    mass = vtk.vtkMassProperties()
    mass.SetInputData(poly)
    mass.Update()
    check(f"{name}: the surface encloses the tets' volume (vtkMassProperties)",
          abs(mass.GetVolume() - total) <= 1e-6 * total, f"{mass.GetVolume()} vs {total}")


with tempfile.TemporaryDirectory() as tmp:
    check_sample(tmp, "diamond-vacancy", 5000, 1500)
    check_sample(tmp, "cacuo2-spiral", 6000, 2000)
CHECKS.finish()
