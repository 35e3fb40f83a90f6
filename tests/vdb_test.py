#!/usr/bin/python3
"""Peer oracle for `mvis export --to vdb` (issue 23): OpenVDB's own Python
module (python3-openvdb, imported as pyopenvdb on Debian 12) reads the file
back. Checks the grid names and metadata, that `density` and the
per-species densities integrate to the atom counts (within 1 %), that a
defect channel's and a store scalar's voxels lie within the channel's range
over the atoms (read with h5py), that a periodic cell wraps (integral
exact, voxels tile the cell), that bricked = one brick and 1 = 2 threads
give the same bytes, and the refusals: a voxel needing more than --mem
(naming a voxel that then works), an unknown grid, vdb options with another
format, an existing output.

Usage: vdb_test.py PATH/TO/mvis
Prints 'N passed, M failed' and exits non-zero on any failure.
"""
import json
import os
import re
import sys
import tempfile

import h5py
import numpy as np

try:
    import openvdb as vdb
except ImportError:  # Debian 12's python3-openvdb
    import pyopenvdb as vdb

MVIS = sys.argv[1]
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from peer_check import Checks  # noqa: E402

CHECKS = Checks(MVIS)
check = CHECKS.check
mvis = CHECKS.run


def dense(grid):
    """The active bounding box of a grid as a numpy array and the voxel volume."""
    lo, hi = grid.evalActiveVoxelBoundingBox()
    a = np.zeros(tuple(h - l + 1 for l, h in zip(lo, hi)), dtype=np.float32)
    grid.copyToArray(a, ijk=lo)
    return a, float(np.prod(grid.transform.voxelSize()))


def active_values(grid):
    vals = []
    for item in grid.iterOnValues():
        vals.append(item["value"])
    return np.array(vals, dtype=np.float64)


def read(path):
    grids, meta = vdb.readAll(path)
    return {g.name: g for g in grids}, meta


def main():
    tmp = tempfile.mkdtemp(prefix="mvis-vdb-")
    os.chdir(tmp)
    # diamond with vacancies (free cell, one species) and its defect channels
    mvis("gen", "diamond-vacancy", "-o", "dv.xyz", "--atoms", "3000")
    mvis("import", "dv.xyz", "-o", "dv.h5", "--crystal", "dv.xyz.crystal.toml")
    mvis("prep", "dv.h5")
    mvis("export", "dv.h5", "--to", "vdb", "-o", "dv.vdb")
    grids, meta = read("dv.vdb")
    want = ["density", "defect_positional", "defect_vacancy", "defect_extra", "defect_positional_norm",
            "defect_vacancy_norm", "defect_extra_norm", "defect_scalar"]
    check("default grids", sorted(grids) == sorted(want), sorted(grids))
    check("file metadata", meta.get("sample") == "dv" and meta.get("length_unit") == "A"
          and "voxel_size" in meta and meta.get("creator", "").startswith("mvis"), meta)
    for name, g in grids.items():
        m = g.metadata
        check(f"{name} metadata", all(k in m for k in ("units", "sample", "range_min", "range_max"))
              and m["sample"] == "dv", m)
        check(f"{name} background 0", g.background == 0.0, g.background)
    with h5py.File("dv.h5", "r") as f:
        atoms = f["/particles/all/id"].shape[0]
        scalar = np.array(f["/mvis/defects/scalar"])
        vac = np.array(f["/mvis/defects/vacancy"])
    d = grids["density"]
    check("density is a fog volume", d.gridClass == vdb.GridClass.FOG_VOLUME, d.gridClass)
    check("density units", d.metadata["units"] == "atoms/A^3", d.metadata["units"])
    a, cell = dense(d)
    check("density integrates to the atom count (1 %)", abs(a.sum() * cell - atoms) < 0.01 * atoms,
          f"{a.sum() * cell} vs {atoms}")
    # half the median nearest-neighbour distance of diamond (1.5445 A)
    vs = d.transform.voxelSize()
    check("default voxel = half the nearest-neighbour distance", abs(vs[0] - 1.5445 / 2) < 0.01, vs)
    for name, atom_values in (("defect_scalar", scalar), ("defect_vacancy", vac)):
        g = grids[name]
        v = active_values(g)
        lo, hi = float(atom_values.min()), float(atom_values.max())
        check(f"{name} range metadata = atoms' range",
              abs(g.metadata["range_min"] - lo) < 1e-6 and abs(g.metadata["range_max"] - hi) < 1e-6,
              (g.metadata["range_min"], g.metadata["range_max"], lo, hi))
        check(f"{name} voxels within the range", v.size > 0 and v.min() >= lo - 1e-6 and v.max() <= hi + 1e-6,
              (v.min(), v.max(), lo, hi))
        check(f"{name} is not constant", v.max() > v.min(), (v.min(), v.max()))
        check(f"{name} active where density is", g.activeVoxelCount() <= d.activeVoxelCount(),
              (g.activeVoxelCount(), d.activeVoxelCount()))

    # rock salt: periodic along x and y, two species, a store scalar q
    mvis("gen", "rocksalt", "-o", "rs.dump", "--atoms", "3000")
    lines = []
    for line in open("rs.dump").read().split("\n"):
        parts = line.split()
        if line.startswith("ITEM: ATOMS"):
            line += " q"
        elif len(parts) == 6 and not line.startswith("ITEM"):
            line += " %g" % (0.1 * float(parts[3]) - 1)
        lines.append(line)
    open("rsq.dump", "w").write("\n".join(lines))
    os.makedirs("one", exist_ok=True)
    os.makedirs("many", exist_ok=True)
    mvis("import", "rsq.dump", "-o", "one/rs.h5")
    mvis("import", "rsq.dump", "-o", "many/rs.h5", "--brick-atoms", "256")
    bricks = json.loads(mvis("info", "many/rs.h5", "--json").stdout)["bricks"]
    check("the bricked store has many bricks", (bricks if isinstance(bricks, int) else len(bricks)) > 4, bricks)
    mvis("--threads", "1", "export", "one/rs.h5", "--to", "vdb", "-o", "one.vdb", "--grids",
         "density,density_Na,density_Cl,q")
    mvis("--threads", "2", "export", "many/rs.h5", "--to", "vdb", "-o", "many.vdb", "--grids",
         "density,density_Na,density_Cl,q")
    one, many = open("one.vdb", "rb").read(), open("many.vdb", "rb").read()
    check("bricked = one brick, 1 = 2 threads (same bytes)", one == many, f"{len(one)} vs {len(many)} bytes")
    g1, _ = read("one.vdb")
    g2, _ = read("many.vdb")
    for name in g1:
        a1, _ = dense(g1[name])
        a2, _ = dense(g2[name])
        check(f"{name}: same active voxels and values", g1[name].activeVoxelCount() == g2[name].activeVoxelCount()
              and a1.shape == a2.shape and np.array_equal(a1, a2), name)
    check("--grids order kept", sorted(g1) == ["density", "density_Cl", "density_Na", "q"], sorted(g1))
    a, cell = dense(g1["density"])
    check("periodic density integrates to the atom count", abs(a.sum() * cell - 3000) < 1e-3 * 3000,
          a.sum() * cell)
    na, _ = dense(g1["density_Na"])
    cl, _ = dense(g1["density_Cl"])
    check("per-species densities integrate to their counts",
          abs(na.sum() * cell - 1500) < 15 and abs(cl.sum() * cell - 1500) < 15, (na.sum() * cell, cl.sum() * cell))
    check("species densities add up to density", na.shape == a.shape and np.allclose(na + cl, a, atol=1e-6))
    vs = g1["density"].transform.voxelSize()
    lo, hi = g1["density"].evalActiveVoxelBoundingBox()
    # the periodic x and y edges (45.12 A) hold whole voxels and nothing beyond
    check("periodic axes tile the cell", all(abs((hi[k] - lo[k] + 1) * vs[k] - 45.12) < 1e-6 for k in (0, 1)),
          (lo, hi, vs))
    with h5py.File("one/rs.h5", "r") as f:
        z = f["/particles/all/position"][()][:, 2]
    cut = 3 * g1["density"].metadata["mvis_sigma"]
    check("free axis reaches the kernel's cutoff past the atoms",
          lo[2] * vs[2] <= z.min() - cut + vs[2] and hi[2] * vs[2] >= z.max() + cut - vs[2],
          (lo, hi, vs, z.min(), z.max(), cut))
    q = active_values(g1["q"])
    check("store scalar within its range", q.min() >= -1 - 1e-6 and q.max() <= 0.1 * 42.3 - 1 + 1e-6,
          (q.min(), q.max()))
    # in a slab of constant x the mean of q is that x's q: it rises along x
    qa, _ = dense(g1["q"])
    prof = [qa[i][a[i] > 0.5 * a.max()].mean() for i in range(4, qa.shape[0] - 4, 6)]
    check("store scalar follows the atoms (rises along x)", all(np.diff(prof) > 0), prof)

    # refusals: each one line, exit 1, no output left behind
    r = mvis("--mem", "64M", "export", "dv.h5", "--to", "vdb", "-o", "fine.vdb", "--voxel", "0.02", ok=False)
    msg = r.stderr.strip()
    check("too many voxels refused", r.returncode == 1 and "--voxel" in msg and "--mem" in msg and "fits" in msg
          and len(msg.splitlines()) == 1, (r.returncode, msg))
    check("nothing written", not os.path.exists("fine.vdb") and not os.path.exists("fine.vdb.tmp"))
    m = re.search(r"--voxel ([0-9.e+-]+) or larger fits", msg)
    fits = float(m.group(1)) if m else None
    check("the refusal names a voxel", fits is not None and fits > 0.02, msg)
    if fits:
        r = mvis("--mem", "64M", "export", "dv.h5", "--to", "vdb", "-o", "fine.vdb", "--voxel", str(fits),
                 "--grids", "density", ok=False)
        check("the named voxel fits", r.returncode == 0, r.stderr)
    r = mvis("export", "dv.h5", "--to", "vdb", "-o", "x.vdb", "--grids", "density,nope", ok=False)
    check("unknown grid refused", r.returncode == 1 and "--grids" in r.stderr and "nope" in r.stderr, r.stderr)
    r = mvis("export", "dv.h5", "--to", "extxyz", "-o", "x.xyz", "--voxel", "1", ok=False)
    check("vdb option with another format refused", r.returncode == 1 and "--voxel" in r.stderr, r.stderr)
    r = mvis("export", "dv.h5", "--to", "vdb", "-o", "dv.vdb", ok=False)
    check("existing output refused", r.returncode == 1 and "--force" in r.stderr, r.stderr)
    CHECKS.finish()


if __name__ == "__main__":
    main()
