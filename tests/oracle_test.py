#!/usr/bin/python3
"""Peer oracles for import: ASE reads the same LAMMPS dumps (orthogonal and
triclinic, scaled and Cartesian, several frames); ASE writes extended XYZ,
POSCAR and LAMMPS data files that mvis imports; h5py reads the store as
H5MD. Positions, species, cell, pbc and scalars must agree (1e-9 relative).

Usage: oracle_test.py PATH/TO/mvis
Prints 'N passed, M failed' and exits non-zero on any failure.
"""
import os
import subprocess
import sys
import tempfile

import h5py
import numpy as np
from ase.io import read

MVIS = sys.argv[1]
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from peer_check import Checks  # noqa: E402

CHECKS = Checks(MVIS)
check = CHECKS.check


def mvis(*args):
    return CHECKS.run(*args).stdout


def store_atoms(path):
    with h5py.File(path, "r") as f:
        assert list(f["h5md"].attrs["version"]) == [1, 1]
        pos = f["particles/all/position"][:]
        ids = f["particles/all/id"][:]
        sp = f["particles/all/species"][:]
        edges = f["particles/all/box/edges"][:]
        names = [n.decode() for n in f["mvis/species/name"][:]]
        boundary = [b.decode() for b in f["particles/all/box"].attrs["boundary"]]
    order = np.argsort(ids)
    return pos[order], ids[order], [names[s] for s in sp[order]], edges, boundary


def compare(name, dump, frame_args=(), ase_index=0, types=None, scaled=False):
    with tempfile.TemporaryDirectory() as d:
        store = os.path.join(d, "s.h5")
        args = ["import", dump, "-o", store, "--brick-atoms", "500", *frame_args]
        if types:
            args += ["--types", ",".join(types)]
        mvis(*args)
        pos, ids, species, edges, boundary = store_atoms(store)
    atoms = read(dump, format="lammps-dump-text", index=ase_index)
    # ASE builds positions from scaled coordinates without the cell origin
    # (it keeps that as celldisp); mvis stores absolute positions.
    apos = atoms.get_positions() + (np.asarray(atoms.get_celldisp()).reshape(3) if scaled else 0.0)
    # ASE sorts by id (order=True) and numbers types 1..n; map to our names
    scale = max(1.0, float(np.abs(apos).max()))
    err = float(np.abs(apos - pos).max()) / scale
    check(f"{name}: positions", err < 1e-9, f"max relative error {err}")
    cell_err = float(np.abs(atoms.get_cell()[:] - edges).max())
    check(f"{name}: cell", cell_err < 1e-9 * scale, f"cell {atoms.get_cell()[:]} vs {edges}")
    check(f"{name}: count", len(atoms) == len(ids), f"{len(atoms)} vs {len(ids)}")
    if types:
        # ASE turns LAMMPS type t into atomic number t
        ase_species = [types[t - 1] for t in atoms.get_atomic_numbers()]
        check(f"{name}: species", ase_species == species, "species differ")
    pbc = [b == "periodic" for b in boundary]
    check(f"{name}: pbc", list(atoms.get_pbc()) == pbc, f"{atoms.get_pbc()} vs {pbc}")


def write_triclinic(path, frames=2, n=700, seed=4):
    rng = np.random.default_rng(seed)
    with open(path, "w") as f:
        for fr in range(frames):
            xy, xz, yz = 3.0 + fr, -2.0, 1.5
            lo = np.array([1.0, -2.0, 0.5])
            hi = lo + np.array([20.0, 15.0, 12.0])
            xlob = lo[0] + min(0.0, xy, xz, xy + xz)
            xhib = hi[0] + max(0.0, xy, xz, xy + xz)
            ylob = lo[1] + min(0.0, yz)
            yhib = hi[1] + max(0.0, yz)
            f.write(f"ITEM: TIMESTEP\n{fr * 100}\nITEM: NUMBER OF ATOMS\n{n}\n")
            f.write("ITEM: BOX BOUNDS xy xz yz pp ff pp\n")
            f.write(f"{xlob:.16e} {xhib:.16e} {xy:.16e}\n{ylob:.16e} {yhib:.16e} {xz:.16e}\n")
            f.write(f"{lo[2]:.16e} {hi[2]:.16e} {yz:.16e}\n")
            f.write("ITEM: ATOMS id type xs ys zs vx\n")
            ids = rng.permutation(n) + 1
            for i in range(n):
                s = rng.random(3)
                f.write(f"{ids[i]} {1 + i % 3} {s[0]:.10f} {s[1]:.10f} {s[2]:.10f} {rng.normal():.5f}\n")


def store_scalar(path, name):
    with h5py.File(path, "r") as f:
        ids = f["particles/all/id"][:]
        v = f[f"mvis/scalars/{name}"][:]
    return v[np.argsort(ids)]


def unwrapped_difference(apos, pos, cell, pbc):
    """Largest |pos - apos| once whole cell vectors along the periodic axes
    are taken out: mvis wraps atoms into the periodic cell (as LAMMPS does),
    ASE reads them as written (a rattled atom at a face may lie outside)."""
    shift = np.linalg.solve(np.asarray(cell).T, (pos - apos).T).T
    k = np.where(np.asarray(pbc)[None, :], np.rint(shift), 0.0)
    return float(np.abs(pos - apos - k @ np.asarray(cell)).max())


def compare_peer_file(name, path, fmt, extra=(), types=None, scalars=(), read_kw=None):
    """ASE wrote `path`; mvis imports it; both readings must agree (positions
    up to whole cell vectors along periodic axes: mvis wraps)."""
    with tempfile.TemporaryDirectory() as d:
        store = os.path.join(d, "s.h5")
        args = ["import", path, "-o", store, "--brick-atoms", "100", *extra]
        if types:
            args += ["--types", ",".join(types)]
        mvis(*args)
        pos, ids, species, edges, boundary = store_atoms(store)
        got_scalars = {k: store_scalar(store, k) for k, _ in scalars}
    atoms = read(path, format=fmt, **(read_kw or {}))
    apos = atoms.get_positions()
    scale = max(1.0, float(np.abs(apos).max()))
    check(f"{name}: count", len(atoms) == len(ids), f"{len(atoms)} vs {len(ids)}")
    if len(atoms) != len(ids):
        return
    err = unwrapped_difference(apos, pos, edges, [b == "periodic" for b in boundary]) / scale
    check(f"{name}: positions", err < 1e-9, f"max relative error {err}")
    cell_err = float(np.abs(atoms.get_cell()[:] - edges).max())
    check(f"{name}: cell", cell_err < 1e-9 * scale, f"{atoms.get_cell()[:]} vs {edges}")
    if types:
        ase_species = [types[z - 1] for z in atoms.get_atomic_numbers()]
    else:
        ase_species = list(atoms.get_chemical_symbols())
    check(f"{name}: species", ase_species == species, f"{ase_species[:5]} vs {species[:5]}")
    pbc = [b == "periodic" for b in boundary]
    check(f"{name}: pbc", list(atoms.get_pbc()) == pbc, f"{atoms.get_pbc()} vs {pbc}")
    for ours, theirs in scalars:
        ref = theirs(atoms)
        e = float(np.abs(ref - got_scalars[ours]).max())
        check(f"{name}: scalar {ours}", e < 1e-9, f"max error {e}")


def peer_files(d):
    from ase.build import bulk
    from ase.io import write
    rng = np.random.default_rng(7)
    # extended XYZ: triclinic lattice, partial pbc, extra per-atom arrays
    a = bulk("Cu", "fcc", a=3.61).repeat((5, 4, 3))
    a.rattle(0.02, seed=3)
    a.set_pbc([True, False, True])
    a.set_array("charge", rng.normal(size=len(a)))
    a.set_array("vel", rng.normal(size=(len(a), 3)))
    xyz = os.path.join(d, "a.extxyz")
    write(xyz, a, format="extxyz")
    compare_peer_file("extxyz (ASE)", xyz, "extxyz",
                      scalars=[("charge", lambda at: at.get_initial_charges()),  # ASE maps "charge" to initial charges
                               ("vel_y", lambda at: at.get_array("vel")[:, 1])])
    # POSCAR, direct and Cartesian, VASP 5 names
    b = bulk("GaAs", "zincblende", a=5.65, cubic=True).repeat((2, 2, 3))
    b.rattle(0.01, seed=4)
    for direct in (True, False):
        p = os.path.join(d, f"POSCAR_{'direct' if direct else 'cart'}")
        write(p, b, format="vasp", direct=direct, vasp5=True)
        compare_peer_file(f"POSCAR {'direct' if direct else 'Cartesian'} (ASE)", p, "vasp")
    # LAMMPS data: a triclinic primitive cell (ASE rotates it into the LAMMPS
    # convention) and a charge-style rock salt
    c = bulk("Ni", "fcc", a=3.52).repeat((4, 4, 4))
    c.rattle(0.01, seed=5)
    ld = os.path.join(d, "tri.data")
    write(ld, c, format="lammps-data", atom_style="atomic")
    compare_peer_file("LAMMPS data atomic triclinic (ASE)", ld, "lammps-data", types=["Ni"],
                      read_kw={"style": "atomic"})
    e = bulk("NaCl", "rocksalt", a=5.64, cubic=True).repeat((3, 3, 3))
    e.set_initial_charges([1.0 if s == "Na" else -1.0 for s in e.get_chemical_symbols()])
    lc = os.path.join(d, "charge.data")
    write(lc, e, format="lammps-data", atom_style="charge", specorder=["Na", "Cl"])
    compare_peer_file("LAMMPS data charge (ASE)", lc, "lammps-data", types=["Na", "Cl"],
                      scalars=[("q", lambda at: at.get_initial_charges())], read_kw={"style": "charge"})


def lammps_style_h5md(d):
    """An H5MD file laid out as LAMMPS `dump h5md` writes it: time-dependent
    position/species/image groups (step, time, value[T, N, ...])."""
    rng = np.random.default_rng(11)
    n, frames = 2500, 3
    path = os.path.join(d, "traj.h5")
    pos = rng.random((frames, n, 3)) * [30.0, 20.0, 10.0]
    typ = rng.integers(1, 3, size=(frames, n))
    with h5py.File(path, "w") as f:
        f.create_group("h5md").attrs["version"] = np.array([1, 0])
        g = f.create_group("particles/all")
        box = g.create_group("box")
        box.attrs["dimension"] = 3
        box.attrs["boundary"] = np.array([b"periodic", b"periodic", b"none"])
        e = box.create_group("edges")
        e["step"] = np.arange(frames) * 50
        e["value"] = np.tile([30.0, 20.0, 10.0], (frames, 1))
        for name, data in (("position", pos), ("species", typ)):
            h = g.create_group(name)
            h["step"] = np.arange(frames) * 50
            h["time"] = np.arange(frames) * 0.25
            h.create_dataset("value", data=data, chunks=True)
        img = g.create_group("image")
        img["step"] = np.arange(frames) * 50
        img["value"] = rng.integers(-1, 2, size=(frames, n, 3))
    with tempfile.TemporaryDirectory() as t:
        store = os.path.join(t, "s.h5")
        mvis("import", path, "-o", store, "--frame", "last", "--types", "Cu,Zr", "--brick-atoms", "400")
        got, ids, species, edges, boundary = store_atoms(store)
        img_y = store_scalar(store, "image_y")
        with h5py.File(store, "r") as f:
            step = int(f["mvis"].attrs["timestep"])
    ref = pos[-1][ids - 1]
    check("h5md (LAMMPS layout): positions", np.array_equal(ref, got), "differ")
    names = np.array(["Cu", "Zr"])[typ[-1][ids - 1] - 1]
    check("h5md (LAMMPS layout): species", list(names) == species, "differ")
    check("h5md (LAMMPS layout): step", step == 100, f"{step}")
    check("h5md (LAMMPS layout): pbc", boundary == ["periodic", "periodic", "none"], f"{boundary}")
    check("h5md (LAMMPS layout): cell", np.allclose(np.diag(edges), [30, 20, 10]), f"{edges}")
    check("h5md (LAMMPS layout): image flags", np.array_equal(img_y, rng_img_y(path, ids)), "differ")


def rng_img_y(path, ids):
    with h5py.File(path, "r") as f:
        return f["particles/all/image/value"][-1][ids - 1][:, 1].astype(float)


def cif_files(d):
    """CIFs with symmetry: mvis (gemmi) and ASE expand them to the same cell."""
    cifs = {
        "NaCl Fm-3m": ("F m -3 m", (5.64, 5.64, 5.64, 90, 90, 90), [("Na1", "Na", (0, 0, 0)), ("Cl1", "Cl", (0.5, 0.5, 0.5))]),
        "ZnO P6_3mc": ("P 63 m c", (3.25, 3.25, 5.207, 90, 90, 120),
                       [("Zn1", "Zn", (1 / 3, 2 / 3, 0)), ("O1", "O", (1 / 3, 2 / 3, 0.3825))]),
        "rutile P4_2/mnm": ("P 42/m n m", (4.594, 4.594, 2.959, 90, 90, 90),
                            [("Ti1", "Ti", (0, 0, 0)), ("O1", "O", (0.3049, 0.3049, 0))]),
    }
    for name, (sg, cell, sites) in cifs.items():
        path = os.path.join(d, name.split()[0] + ".cif")
        with open(path, "w") as f:
            f.write(f"data_{name.split()[0]}\n")
            for k, v in zip(["a", "b", "c"], cell[:3]):
                f.write(f"_cell_length_{k} {v}\n")
            for k, v in zip(["alpha", "beta", "gamma"], cell[3:]):
                f.write(f"_cell_angle_{k} {v}\n")
            f.write(f"_symmetry_space_group_name_H-M '{sg}'\nloop_\n_atom_site_label\n_atom_site_type_symbol\n"
                    "_atom_site_fract_x\n_atom_site_fract_y\n_atom_site_fract_z\n")
            for lab, el, (x, y, z) in sites:
                f.write(f"{lab} {el} {x:.10f} {y:.10f} {z:.10f}\n")
        with tempfile.TemporaryDirectory() as t:
            store = os.path.join(t, "s.h5")
            mvis("import", path, "-o", store)
            pos, ids, species, edges, boundary = store_atoms(store)
        atoms = read(path)
        check(f"CIF {name}: count", len(atoms) == len(pos), f"{len(atoms)} vs {len(pos)}")
        cell_err = float(np.abs(atoms.get_cell()[:] - edges).max())
        check(f"CIF {name}: cell", cell_err < 1e-6, f"{atoms.get_cell()[:]} vs {edges}")
        if len(atoms) != len(pos):
            continue
        # same set of (species, fractional position mod 1)
        def key(ps, names, cellm):
            f = np.linalg.solve(np.asarray(cellm).T, np.asarray(ps).T).T % 1.0
            f[np.abs(f - 1.0) < 1e-6] = 0.0
            return sorted((n, *np.round(v, 5)) for n, v in zip(names, f))
        ours = key(pos, species, edges)
        theirs = key(atoms.get_positions(), atoms.get_chemical_symbols(), atoms.get_cell()[:])
        check(f"CIF {name}: sites", ours == theirs, f"{ours[:3]} vs {theirs[:3]}")


LAMMPS_INPUT = """units metal
boundary p p s
lattice fcc 3.615
region box prism 0 6 0 5 0 4 1.5 -0.8 0.6
create_box 2 box
create_atoms 1 box
set type 1 type/fraction 2 0.3 12345
mass 1 63.546
mass 2 58.693
displace_atoms all random 0.05 0.05 0.05 777
write_data lmp.data
write_dump all custom lmp.dump id type x y z ix iy iz modify format float %20.15g
write_dump all custom lmp_scaled.dump id type xs ys zs modify format float %20.15g
"""


def lammps_files(d):
    """LAMMPS itself writes a triclinic, partly shrink-wrapped sample as a
    data file and as dumps (Cartesian and scaled); mvis must read all three
    the way ASE does, and the three must agree with each other."""
    import shutil
    lmp = shutil.which("lmp")
    if lmp is None:
        check("LAMMPS (lmp) installed by tools/setup-deps.sh", False, "lmp not found")
        return
    work = os.path.join(d, "lmp")
    os.makedirs(work)
    with open(os.path.join(work, "in.test"), "w") as f:
        f.write(LAMMPS_INPUT)
    r = subprocess.run([lmp, "-in", "in.test", "-log", "none", "-screen", "none"], cwd=work, capture_output=True, text=True)
    check("lmp ran", r.returncode == 0, r.stderr[-500:])
    if r.returncode != 0:
        return
    data, dump, scaled = (os.path.join(work, n) for n in ("lmp.data", "lmp.dump", "lmp_scaled.dump"))
    # masses name the types in the data file (63.546 -> Cu, 58.693 -> Ni)
    compare_peer_file("LAMMPS write_data (lmp)", data, "lammps-data", read_kw={"style": "atomic"},
                      types=["Cu", "Ni"])
    compare("LAMMPS write_dump x y z (lmp)", dump, [], 0, types=["Cu", "Ni"])
    compare("LAMMPS write_dump xs ys zs (lmp)", scaled, [], 0, types=["Cu", "Ni"], scaled=True)
    stores = []
    with tempfile.TemporaryDirectory() as t:
        for i, (path, extra) in enumerate(((data, []), (dump, ["--types", "Cu,Ni"]), (scaled, ["--types", "Cu,Ni"]))):
            st = os.path.join(t, f"{i}.h5")
            mvis("import", path, "-o", st, *extra)
            stores.append(store_atoms(st))
    (p0, i0, s0, e0, b0), (p1, i1, s1, e1, b1), (p2, i2, s2, e2, b2) = stores
    check("LAMMPS data vs dump: species", s0 == s1 == s2, "differ")
    check("LAMMPS data vs dump: positions", np.abs(p0 - p1).max() < 1e-9 and np.abs(p0 - p2).max() < 1e-9,
          f"{np.abs(p0 - p1).max()} {np.abs(p0 - p2).max()}")
    check("LAMMPS data vs dump: cell", np.abs(e0 - e1).max() < 1e-9 and np.abs(e0 - e2).max() < 1e-9, f"{e0} {e1} {e2}")
    check("LAMMPS dump: boundary pp pp ss", b1 == ["periodic", "periodic", "none"], f"{b1}")


def periodic_gen(d):
    """ASE reads what `mvis gen --periodic` writes: pbc set, the cell a whole
    number of lattice cells, as many atoms as those cells hold, every atom
    inside the cell (scaled positions in [0, 1)), one at 0."""
    for kind, a, nb in [("fcc", 3.615, 4), ("diamond", 3.5668, 8), ("rocksalt", 5.640, 8)]:
        path = os.path.join(d, f"{kind}-periodic.xyz")
        mvis("gen", kind, "-o", path, "--atoms", "2100", "--periodic")
        atoms = read(path, format="extxyz")
        name = f"gen {kind} --periodic (ASE)"
        check(f"{name}: pbc", list(atoms.get_pbc()) == [True, True, True], f"{atoms.get_pbc()}")
        cell = atoms.get_cell()[:]
        n = np.rint(np.diag(cell) / a)
        check(f"{name}: cell is whole cells", np.allclose(cell, np.diag(n * a), rtol=0, atol=1e-9), f"{cell}")
        check(f"{name}: count", len(atoms) == int(np.prod(n)) * nb, f"{len(atoms)} vs {n} cells")
        f = atoms.get_scaled_positions(wrap=False)
        check(f"{name}: inside [0, 1)", f.min() >= 0 and f.max() < 1, f"{f.min()} {f.max()}")
        check(f"{name}: an atom at 0", np.all(f.min(axis=0) == 0), f"{f.min(axis=0)}")
    path = os.path.join(d, "bcc-xy.xyz")
    mvis("gen", "bcc", "-o", path, "--atoms", "700", "--periodic", "xy")
    check("gen bcc --periodic xy (ASE): pbc", list(read(path).get_pbc()) == [True, True, False], "")


def write_outside_data(path, n=600, seed=9):
    """A triclinic LAMMPS data file whose atoms lie up to two periods outside
    the cell (read_data accepts that for a periodic box and wraps them)."""
    rng = np.random.default_rng(seed)
    cell = np.array([[14.0, 0, 0], [4.0, 12.0, 0], [-3.0, 2.5, 11.0]])
    lo = np.array([1.0, -2.0, 0.5])
    with open(path, "w") as f:
        f.write(f"atoms outside a periodic cell\n\n{n} atoms\n2 atom types\n\n")
        f.write(f"{lo[0]} {lo[0] + cell[0, 0]} xlo xhi\n{lo[1]} {lo[1] + cell[1, 1]} ylo yhi\n")
        f.write(f"{lo[2]} {lo[2] + cell[2, 2]} zlo zhi\n{cell[1, 0]} {cell[2, 0]} {cell[2, 1]} xy xz yz\n\n")
        f.write("Masses\n\n1 63.546\n2 58.693\n\nAtoms # atomic\n\n")
        for i in range(n):
            frac = rng.uniform(-2.0, 3.0, 3)
            x = lo + frac @ cell
            f.write(f"{i + 1} {1 + i % 2} {x[0]:.12f} {x[1]:.12f} {x[2]:.12f}\n")


def lammps_wrapping(d):
    """LAMMPS wraps atoms outside a periodic triclinic cell when it reads a
    data file; mvis import of the same file must store the same positions."""
    import shutil
    lmp = shutil.which("lmp")
    if lmp is None:
        check("LAMMPS (lmp) installed by tools/setup-deps.sh", False, "lmp not found")
        return
    work = os.path.join(d, "wrap")
    os.makedirs(work)
    data = os.path.join(work, "out.data")
    write_outside_data(data)
    with open(os.path.join(work, "in.wrap"), "w") as f:
        f.write("units metal\nboundary p p p\nread_data out.data\n"
                "write_dump all custom wrapped.dump id type x y z modify format float %20.15g sort id\n")
    r = subprocess.run([lmp, "-in", "in.wrap", "-log", "none", "-screen", "none"], cwd=work, capture_output=True,
                       text=True)
    check("lmp read_data of atoms outside the cell ran", r.returncode == 0, r.stdout[-500:] + r.stderr[-500:])
    if r.returncode != 0:
        return
    store = os.path.join(work, "s.h5")
    run = CHECKS.run("import", data, "-o", store, "--brick-atoms", "100")
    check("mvis import of atoms outside the cell: one warning", run.stderr.count("warning") == 1
          and "wrapped" in run.stderr, run.stderr)
    pos, ids, _, edges, boundary = store_atoms(store)
    ref = read(os.path.join(work, "wrapped.dump"), format="lammps-dump-text", index=0)
    apos = ref.get_positions()
    err = float(np.abs(apos - pos).max())
    check("wrapped like LAMMPS: positions", err < 1e-9 * 30, f"max error {err}")
    check("wrapped like LAMMPS: cell", np.abs(ref.get_cell()[:] - edges).max() < 1e-9, f"{edges}")
    frac = np.linalg.solve(edges.T, (pos - np.array([1.0, -2.0, 0.5])).T).T
    check("wrapped like LAMMPS: inside the cell", frac.min() >= -1e-12 and frac.max() < 1, f"{frac.min()} {frac.max()}")


def main():
    with tempfile.TemporaryDirectory() as d:
        for kind in ["fcc", "rocksalt", "random"]:
            dump = os.path.join(d, f"{kind}.dump")
            mvis("gen", kind, "-o", dump, "--atoms", "3000", "--seed", "2")
            compare(kind, dump)
        tri = os.path.join(d, "tri.dump")
        write_triclinic(tri)
        compare("triclinic frame 0", tri, ["--frame", "0"], 0, types=["Cu", "Ni", "Al"], scaled=True)
        compare("triclinic last frame", tri, ["--frame", "last"], -1, types=["Cu", "Ni", "Al"], scaled=True)
        peer_files(d)
        lammps_style_h5md(d)
        cif_files(d)
        lammps_files(d)
        periodic_gen(d)
        lammps_wrapping(d)
    print(f"{CHECKS.passed} passed, {CHECKS.failed} failed")
    return 1 if CHECKS.failed else 0


if __name__ == "__main__":
    sys.exit(main())
