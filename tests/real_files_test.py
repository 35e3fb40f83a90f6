#!/usr/bin/python3
"""Issue 18: inputs laid out as real programs write them, each with the
feature that broke. h5py writes H5MD files as MDAnalysis and ZnH5MD do;
ASE and pymatgen write (and read back, as oracles) CIF and POSCAR files.
Each check names the item of the issue it covers.

Usage: real_files_test.py PATH/TO/mvis
Prints 'N passed, M failed' and exits non-zero on any failure.
"""
import json
import os
import subprocess
import sys
import tempfile

import h5py
import numpy as np

MVIS = sys.argv[1]
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from peer_check import Checks  # noqa: E402

CHECKS = Checks(MVIS)
check = CHECKS.check


def info(path, *args):
    return json.loads(CHECKS.run("info", path, "--json", *args).stdout)


def refused(name, args, words, code=2):
    """mvis ARGS must fail with exit `code` and one error line holding `words`."""
    r = CHECKS.run(*args, ok=False)
    lines = r.stderr.strip().splitlines()
    errors = [ln for ln in lines if ln.startswith("mvis: error:")]
    check(f"{name}: exit code", r.returncode == code, f"{r.returncode}: {r.stderr}")
    check(f"{name}: message", len(errors) == 1 and all(w in errors[0] for w in words), r.stderr)


def h5md_file(path, creator, group, species=None, boundary=None, unit=None):
    """Time-dependent H5MD (value/step/time groups) as h5py-based writers
    make it: attributes from Python str are variable-length UTF-8 strings."""
    rng = np.random.default_rng(5)
    n = 6
    with h5py.File(path, "w") as f:
        h = f.create_group("h5md")
        h.attrs["version"] = np.array([1, 1])
        h.create_group("creator").attrs["name"] = creator
        g = f.create_group(f"particles/{group}")
        box = g.create_group("box")
        box.attrs["dimension"] = 3
        if boundary is not None:
            box.attrs["boundary"] = boundary
        e = box.create_group("edges")
        e["value"] = np.array([np.diag([8.0, 9.0, 10.0])])
        e["step"] = [0]
        p = g.create_group("position")
        p["value"] = rng.random((1, n, 3)) * [8.0, 9.0, 10.0]
        p["step"] = [0]
        p["time"] = [0.0]
        if unit is not None:
            p["value"].attrs["unit"] = unit
        if species is not None:
            s = g.create_group("species")
            s["value"] = np.array([species])
            s["step"] = [0]
    return path


def h5md_files(d):
    # item 2: MDAnalysis' H5MDWriter writes boundary = 3 * ["periodic"] (h5py: vlen UTF-8)
    mda = h5md_file(os.path.join(d, "mda.h5"), "MDAnalysis", "trajectory", boundary=["periodic", "periodic", "none"])
    check("item 2: vlen boundary (MDAnalysis)", info(mda)["box"]["periodic"] == [True, True, False],
          f"{info(mda)['box']}")
    fixed = h5md_file(os.path.join(d, "fixed.h5"), "LAMMPS", "all",
                      boundary=np.array([b"none", b"periodic", b"periodic"]))
    check("item 2: fixed-length boundary", info(fixed)["box"]["periodic"] == [False, True, True], f"{info(fixed)['box']}")
    bad = h5md_file(os.path.join(d, "badb.h5"), "x", "all", boundary=["periodic", "wall", "none"])
    refused("item 2: unknown boundary word", ["info", bad], ["badb.h5", "boundary 'wall'"])
    # item 12: ZnH5MD stores ASE's Atoms.numbers as species
    zn = h5md_file(os.path.join(d, "zn.h5"), "znh5md", "atoms", species=[8, 1, 1, 29, 29, 29],
                   boundary=["periodic"] * 3)
    got = info(zn)["species"]
    check("item 12: ZnH5MD atomic numbers name elements", got == {"O": 1, "H": 2, "Cu": 3}, f"{got}")
    refused("item 12: --types on atomic numbers", ["info", zn, "--types", "A,B"], ["zn.h5", "atomic numbers", "--types"])
    # other H5MD writers (LAMMPS dump h5md): types that --types names, all of them or an error
    lmp = h5md_file(os.path.join(d, "lmp.h5"), "LAMMPS", "all", species=[1, 2, 2, 1, 3, 1])
    got = info(lmp, "--types", "Cu,Ni,Al")["species"]
    check("item 12: --types names H5MD types", got == {"Cu": 3, "Ni": 2, "Al": 1}, f"{got}")
    refused("item 12: --types too short", ["info", lmp, "--types", "Cu,Ni"], ["lmp.h5", "species 3", "--types (2 given)"])
    nospec = h5md_file(os.path.join(d, "nospec.h5"), "LAMMPS", "all")
    refused("item 12: --types without species", ["info", nospec, "--types", "Cu"], ["nospec.h5", "species is missing"])
    with tempfile.TemporaryDirectory() as t:
        st = os.path.join(t, "s.h5")
        CHECKS.run("import", zn, "-o", st)
        refused("item 12: --types on an mvis file", ["import", st, "-o", os.path.join(t, "t.h5"), "--types", "Cu"],
                ["s.h5", "--types does not apply"])
        refused("item 12: --types on a store (info)", ["info", st, "--types", "Cu"], ["s.h5", "--types"], code=1)


def store_atoms(path):
    """(positions, species names, edges) of a store, in id order."""
    with h5py.File(path, "r") as f:
        pos = f["particles/all/position"][:]
        ids = f["particles/all/id"][:]
        sp = f["particles/all/species"][:]
        edges = f["particles/all/box/edges"][:]
        names = [n.decode() for n in f["mvis/species/name"][:]]
    order = np.argsort(ids)
    return pos[order], [names[s] for s in sp[order]], edges


def imported(path, *args):
    with tempfile.TemporaryDirectory() as t:
        st = os.path.join(t, "s.h5")
        CHECKS.run("import", path, "-o", st, *args)
        return store_atoms(st)


def same_atoms(name, got, symbols, positions, cell):
    pos, species, edges = got
    positions = np.asarray(positions)
    check(f"{name}: species", species == list(symbols), f"{species} vs {symbols}")
    check(f"{name}: positions", pos.shape == positions.shape and np.abs(pos - positions).max() < 1e-9,
          f"{pos} vs {positions}")
    check(f"{name}: cell", np.abs(edges - np.asarray(cell)).max() < 1e-9, f"{edges}")


def same_as_ase(name, got, atoms):
    same_atoms(name, got, atoms.get_chemical_symbols(), atoms.positions, atoms.cell[:])


def same_as_pymatgen(name, got, structure):
    same_atoms(name, got, [str(s.specie) for s in structure], structure.cart_coords, structure.lattice.matrix)


def poscar_files(d):
    """item 8: ASE writes the POSCAR; iFit indents the mode lines; many
    species wrap the names and counts over several lines. ASE reads the
    indented file (the oracle) and the unwrapped one."""
    from ase.build import bulk
    from ase.constraints import FixAtoms
    from ase.io import read, write
    a = bulk("NaCl", "rocksalt", a=5.64, cubic=True)
    a.set_constraint(FixAtoms(indices=[0, 3]))
    src = os.path.join(d, "POSCAR_ase")
    write(src, a, format="vasp", direct=True)
    lines = open(src).read().splitlines()
    indented = ["   " + ln if ln.strip().startswith(("Direct", "Selective")) else ln for ln in lines]
    ind = os.path.join(d, "POSCAR_indented")
    open(ind, "w").write("\n".join(indented) + "\n")
    from pymatgen.io.vasp import Poscar
    pmg = Poscar.from_file(ind)
    same_as_pymatgen("item 8: indented 'Selective dynamics'/'Direct' (pymatgen reads it too)", imported(ind),
                     pmg.structure)
    with tempfile.TemporaryDirectory() as t:
        st = os.path.join(t, "s.h5")
        CHECKS.run("import", ind, "-o", st)
        with h5py.File(st, "r") as f:
            sel = f["mvis/scalars/selective_x"][:][np.argsort(f["particles/all/id"][:])]
    want = [1.0 if row[0] else 0.0 for row in pmg.selective_dynamics]
    check("item 8: indented: selective flags as pymatgen reads them", list(sel) == want, f"{sel} vs {want}")
    # ASE writes one name and count per atom here (Na Cl Na Cl ...): 8 species, wrapped after 4
    k = 5  # comment, scale, three lattice vectors, then the names
    names, counts = lines[k].split(), lines[k + 1].split()
    assert len(names) == 8, names
    wrapped = lines[:k] + [" ".join(names[:4]), " ".join(names[4:]), " ".join(counts[:5]), " ".join(counts[5:])] + \
        lines[k + 2:]
    wr = os.path.join(d, "POSCAR_wrapped")
    open(wr, "w").write("\n".join(wrapped) + "\n")
    same_as_ase("item 8: names and counts wrapped (ASE reads the unwrapped file)", imported(wr), read(src, format="vasp"))
    # a wrapped counts line that stops short is still an error naming the line
    short = lines[:k] + [lines[k], " ".join(counts[:5])] + lines[k + 2:]
    bad = os.path.join(d, "POSCAR_short")
    open(bad, "w").write("\n".join(short) + "\n")
    refused("item 8: too few counts", ["info", bad], ["POSCAR_short:7:", "8 species names but 5 counts"])


DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data")


def same_cell_as_pymatgen(name, got, structure):
    """Same species on the same sites (fractional, modulo the cell), any order."""
    pos, species, edges = got
    want_frac = np.mod(structure.frac_coords, 1.0)
    want_sp = [str(s.specie) for s in structure]
    check(f"{name}: atom count", len(species) == len(want_sp), f"{len(species)} vs pymatgen's {len(want_sp)}")
    if len(species) != len(want_sp):
        return
    frac = np.mod(np.linalg.solve(np.asarray(edges).T, pos.T).T, 1.0)
    unmatched = 0
    for f, sp in zip(frac, species):
        d = np.abs(want_frac - f)
        d = np.minimum(d, 1.0 - d).max(axis=1)
        k = int(np.argmin(d))
        unmatched += not (d[k] < 1e-6 and want_sp[k] == sp)
    check(f"{name}: sites as pymatgen reads them", unmatched == 0, f"{unmatched} atoms without a site")
    check(f"{name}: cell", np.abs(np.asarray(edges) - structure.lattice.matrix).max() < 1e-6, f"{edges}")


def cif_files(d):
    """items 4 and 10: pymatgen's CIFs (tests/data), read by pymatgen as the oracle."""
    import warnings
    from pymatgen.io.cif import CifParser
    warnings.simplefilter("ignore")

    def pmg(path, block=None):
        p = CifParser(path)
        return p.parse_structures(primitive=False)[block or 0] if hasattr(p, "parse_structures") else \
            p.get_structures(primitive=False)[block or 0]

    for f, what in (("LaMnO3_no_hm.cif", "symmetry loop without an H-M name"),
                    ("Al2O3_R-3cH.cif", "H-M 'R -3 c H' with the symmetry loop"),
                    ("FeSe_origin1.cif", "H-M 'P 4/n m m (origin choice 1)' with the symmetry loop")):
        path = os.path.join(DATA, f)
        same_cell_as_pymatgen(f"item 4: {what}", imported(path), pmg(path))
    check("item 4: LaMnO3 has 20 atoms", len(imported(os.path.join(DATA, "LaMnO3_no_hm.cif"))[1]) == 20)
    # the name alone still works, and a name gemmi does not know without a loop is refused
    lines = open(os.path.join(DATA, "LaMnO3_no_hm.cif")).read().splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.strip() == "loop_")
    name_only = lines[:start] + ["_symmetry_space_group_name_H-M   'P n m a'"] + lines[start + 11:]
    nm = os.path.join(d, "name_only.cif")
    open(nm, "w").write("\n".join(name_only) + "\n")
    check("item 4: the H-M name alone (no loop)", len(imported(nm)[1]) == 20, f"{len(imported(nm)[1])}")
    bad = os.path.join(d, "unknown.cif")
    open(bad, "w").write("\n".join(name_only).replace("'P n m a'", "'R -3 c R'") + "\n")
    refused("item 4: unknown name, no loop", ["info", bad], ["unknown.cif", "unknown space group 'R -3 c R'"])
    # item 10: several data blocks
    multi = os.path.join(DATA, "two_structures.cif")
    r = CHECKS.run("import", multi, "-o", os.path.join(d, "m.h5"))
    check("item 10: says which block it read", "reading 'LaMnO3' (block 1)" in r.stderr and "--block" in r.stderr,
          r.stderr)
    same_cell_as_pymatgen("item 10: first block with atoms", store_atoms(os.path.join(d, "m.h5")), pmg(multi, 0))
    same_cell_as_pymatgen("item 10: --block NAME", imported(multi, "--block", "Al2O3"), pmg(multi, 1))
    same_cell_as_pymatgen("item 10: --block N", imported(multi, "--block", "2"), pmg(multi, 1))
    refused("item 10: --block that is not there", ["info", multi, "--block", "Fe2O3"],
            ["--block Fe2O3", "two_structures.cif", "global, LaMnO3, Al2O3"], code=1)


def atom_probe_units(d):
    """item 5: .pos coordinates are nm: every length reported says nm, and
    the atom radii are in nm too; an H5MD unit="nm" attribute likewise."""
    rng = np.random.default_rng(3)
    g = np.stack(np.meshgrid(*[np.arange(7) * 0.25] * 3, indexing="ij"), -1).reshape(-1, 3)
    g = g + rng.normal(scale=0.01, size=g.shape)
    m = np.where(np.arange(len(g)) % 2 == 0, 27.0, 56.0)
    rec = np.concatenate([g, m[:, None]], axis=1).astype(">f4")
    pos = os.path.join(d, "cube.pos")
    rec.tofile(pos)
    rr = os.path.join(d, "cube.rrng")
    open(rr, "w").write("[Ranges]\nNumber=2\nRange1=26.5 27.5 Vol:0.0166 Al:1\nRange2=55.5 56.5 Vol:0.0118 Fe:1\n")
    st = os.path.join(d, "cube.h5")
    CHECKS.run("import", pos, "-o", st, "--ranges", rr)
    # CHECKS.run passes -q, which hides the reports: run these plainly
    prep_txt = subprocess.run([MVIS, "prep", st, "--no-defects"], capture_output=True, text=True).stdout
    txt = subprocess.run([MVIS, "info", st], capture_output=True, text=True).stdout
    check("item 5: info volume in nm^3", "nm^3" in txt and "A^3" not in txt, txt)
    check("item 5: info area and alpha in nm", "nm^2" in txt and " A " not in txt and not txt.rstrip().endswith(" A"),
          txt)
    check("item 5: prep report in nm", "nm^3" in prep_txt and "A^3" not in prep_txt, prep_txt)
    j = info(st)
    check("item 5: units recorded", j["units"] == "nm" and j["length_unit"] == "nm", f"{j['units']} {j.get('length_unit')}")
    with h5py.File(st, "r") as f:
        names = [n.decode() for n in f["mvis/species/name"][:]]
        radius = dict(zip(names, f["mvis/species/radius"][:]))
    check("item 5: radii in nm", abs(radius["Fe"] - 0.132) < 1e-9 and abs(radius["Al"] - 0.121) < 1e-9, f"{radius}")
    # H5MD position with unit="nm" (as MDAnalysis writes it)
    h = h5md_file(os.path.join(d, "nm.h5"), "MDAnalysis", "trajectory", species=[1, 1, 1, 1, 1, 1],
                  boundary=["none"] * 3, unit="nm")
    jn = info(h, "--types", "Cu")
    check("item 5: H5MD unit='nm' recorded", jn["units"] == "nm" and jn["length_unit"] == "nm", f"{jn['units']}")
    bad = h5md_file(os.path.join(d, "furlong.h5"), "x", "all", unit="furlong")
    refused("item 5: unknown H5MD unit", ["info", bad], ["furlong.h5", "unit 'furlong'"])


def main():
    with tempfile.TemporaryDirectory() as d:
        h5md_files(d)
        poscar_files(d)
        cif_files(d)
        atom_probe_units(d)
    CHECKS.finish()


if __name__ == "__main__":
    main()
