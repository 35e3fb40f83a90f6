#!/usr/bin/python3
"""The structure stage (issue 25) against LAMMPS as the oracle.

For each sample the test writes the same atoms twice, as a LAMMPS data file
(for `lmp`) and as a LAMMPS dump (for `mvis import`), with every coordinate
in its shortest round-trip form, so both programs see the same doubles.
LAMMPS runs `compute cna/atom CUTOFF` and `compute centro/atom N` (`run 0`,
`dump custom` sorted by id, 17 digits); mvis runs `prep --structure
cna:CUTOFF,csp:N`, read back with h5py through the store's links. Compared
on every atom:

- cna equal on perfect periodic fcc, bcc and hcp crystals, on an fcc crystal
  with vacancies and a void, and on noisy ("thermal") fcc and bcc crystals
  with vacancies (where the first shell is no longer exact);
- csp equal to float precision (mvis stores float32).

Also: the same sample as many bricks and as one brick, and with --threads 1
and 2, gives the same values bit for bit (atoms at brick and periodic faces
classified like interior ones); a non-periodic crystal's surface atoms get
LAMMPS's values (its pair cutoff long enough to hold their N nearest); bad
--structure specs give one line and exit code 1; `mvis info`, `stats` and
the exports carry the channels.

Usage: structure_test.py PATH/TO/mvis
"""
import json
import math
import os
import random
import signal
import subprocess
import sys
import tempfile
import time

import h5py
import numpy as np

MVIS = sys.argv[1]
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from peer_check import Checks  # noqa: E402

CHECKS = Checks(MVIS)
check = CHECKS.check
mvis = CHECKS.run
LMP = "/usr/bin/lmp"
rng = random.Random(int(os.environ.get("MVIS_TEST_SEED", "25")))


def lattice(kind, a, n):
    """Sites of n[0] x n[1] x n[2] orthogonal cells and the cell edges."""
    if kind == "fcc":
        basis, cell = [(0, 0, 0), (0.5, 0.5, 0), (0.5, 0, 0.5), (0, 0.5, 0.5)], (a, a, a)
    elif kind == "bcc":
        basis, cell = [(0, 0, 0), (0.5, 0.5, 0.5)], (a, a, a)
    elif kind in ("hcp", "hex-diamond"):  # ideal c/a, orthohexagonal cell of 4 atoms
        basis = [(0, 0, 0), (0.5, 0.5, 0), (0.5, 5 / 6, 0.5), (0, 1 / 3, 0.5)]
        cell = (a, a * math.sqrt(3), a * math.sqrt(8 / 3))
    elif kind == "diamond":
        basis, cell = [(0, 0, 0), (0.5, 0.5, 0), (0.5, 0, 0.5), (0, 0.5, 0.5)], (a, a, a)
    # diamond: the fcc sites and the same moved by a/4 (1 1 1); ideal
    # lonsdaleite: the hcp sites and the same moved by 3c/8
    if kind == "diamond":
        basis += [(x + 0.25, y + 0.25, z + 0.25) for x, y, z in basis]
    elif kind == "hex-diamond":
        basis += [(x, y, z + 0.375) for x, y, z in basis]
    pts = []
    for i in range(n[0]):
        for j in range(n[1]):
            for k in range(n[2]):
                for b in basis:
                    pts.append(((i + b[0]) * cell[0], (j + b[1]) * cell[1], (k + b[2]) * cell[2]))
    return pts, tuple(c * m for c, m in zip(cell, n))


def write_pair(d, name, pts, box, periodic=True):
    """name.data (LAMMPS) and name.dump (mvis) of the same atoms."""
    data = os.path.join(d, name + ".data")
    dump = os.path.join(d, name + ".dump")
    with open(data, "w") as f:
        f.write(f"LAMMPS data\n\n{len(pts)} atoms\n1 atom types\n\n")
        for ax, L in zip("xyz", box):
            f.write(f"0 {L!r} {ax}lo {ax}hi\n")
        f.write("\nMasses\n\n1 63.546\n\nAtoms # atomic\n\n")
        for i, p in enumerate(pts):
            f.write(f"{i + 1} 1 {p[0]!r} {p[1]!r} {p[2]!r}\n")
    flag = "pp" if periodic else "ff"
    with open(dump, "w") as f:
        f.write(f"ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n{len(pts)}\n")
        f.write(f"ITEM: BOX BOUNDS {flag} {flag} {flag}\n")
        for L in box:
            f.write(f"0 {L!r}\n")
        f.write("ITEM: ATOMS id element x y z\n")
        for i, p in enumerate(pts):
            f.write(f"{i + 1} Cu {p[0]!r} {p[1]!r} {p[2]!r}\n")
    return data, dump


def lammps(d, data, cutoff, n, pair_cutoff, periodic=True):
    """{id: (cna, csp)} from LAMMPS."""
    out = os.path.join(d, "lmp.out")
    inp = os.path.join(d, "in.lmp")
    with open(inp, "w") as f:
        f.write(f"""units metal
atom_style atomic
boundary {'p p p' if periodic else 'f f f'}
read_data {data}
pair_style zero {pair_cutoff}
pair_coeff * *
neighbor 0.3 bin
compute c all cna/atom {cutoff}
compute s all centro/atom {n}
dump d all custom 1 {out} id c_c c_s
dump_modify d sort id format float %.17g
run 0
""")
    r = subprocess.run([LMP, "-in", inp, "-log", "none", "-screen", "none"], capture_output=True, text=True, cwd=d)
    if r.returncode != 0:
        raise RuntimeError(f"lmp failed: {r.stdout[-2000:]} {r.stderr[-2000:]}")
    vals = {}
    with open(out) as f:
        lines = f.read().splitlines()
    start = next(i for i, l in enumerate(lines) if l.startswith("ITEM: ATOMS")) + 1
    for l in lines[start:]:
        i, c, s = l.split()
        vals[int(i)] = (int(float(c)), float(s))
    return vals


def store_values(store):
    """{id: (cna, csp)} from the store (h5py through its links)."""
    with h5py.File(store, "r") as f:
        ids = f["/particles/all/id"][()]
        cna = f["/mvis/structure/cna"][()]
        csp = f["/mvis/structure/csp"][()]
    return {int(i): (int(c), s) for i, c, s in zip(ids, cna, csp)}, (ids, cna, csp)


def run_mvis(d, dump, spec, brick_atoms=None, threads=None, tag="s"):
    store = os.path.join(d, f"{tag}.h5")
    args = ["import", dump, "-o", store, "--force"]
    if brick_atoms:
        args += ["--brick-atoms", str(brick_atoms)]
    mvis(*args)
    pre = ["--threads", str(threads)] if threads else []
    mvis(*pre, "prep", store, "--structure", spec, "--no-defects")
    return store


def by_id(store, keys=("cna", "acna", "csp")):
    """The structure channels of a store, in id order."""
    with h5py.File(store, "r") as f:
        ids = f["/particles/all/id"][()]
        order = np.argsort(ids)
        return {k: f[f"/mvis/structure/{k}"][()][order] for k in keys}


def diamonds(d):
    """acna's diamond types, which LAMMPS does not have: perfect periodic
    cubic and hexagonal diamond give their type on every atom, at brick and
    periodic faces too; in a noisy diamond with vacancies the vacancies'
    neighbours are other, the bulk stays cubic diamond, and the values do
    not depend on the bricks or the threads."""
    for kind, a, n, code in (("diamond", 3.5668, (4, 4, 4), 6), ("hex-diamond", 2.52, (6, 4, 3), 7)):
        pts, box = lattice(kind, a, n)
        _, dump = write_pair(d, kind, pts, box)
        got = by_id(run_mvis(d, dump, "acna", brick_atoms=90, tag=kind), ("acna",))["acna"]
        check(f"{kind}: acna {code} on all {len(pts)} atoms", set(got.tolist()) == {code},
              str(np.unique(got, return_counts=True)))
    pts, box = lattice("diamond", 3.5668, (6, 6, 6))
    gone = set(rng.sample(range(len(pts)), 12))
    first = 3.5668 * math.sqrt(3) / 4
    near_gone = set()
    for i, p in enumerate(pts):
        for g in gone:
            e = [(x - y + L / 2) % L - L / 2 for x, y, L in zip(p, pts[g], box)]
            if i not in gone and math.hypot(*e) < 1.1 * first:
                near_gone.add(i)
    kept = [i for i in range(len(pts)) if i not in gone]
    _, dump = write_pair(d, "dvac", noisy([pts[i] for i in kept], box, 0.05), box)
    one = by_id(run_mvis(d, dump, "acna", brick_atoms=100000, tag="dvac1"), ("acna",))["acna"]
    many = by_id(run_mvis(d, dump, "acna", brick_atoms=70, tag="dvacn"), ("acna",))["acna"]
    many1 = by_id(run_mvis(d, dump, "acna", brick_atoms=70, threads=1, tag="dvacn1"), ("acna",))["acna"]
    check("diamond+vacancies: bricked = one brick, bit for bit", one.tobytes() == many.tobytes())
    check("diamond+vacancies: threads 1 = 2, bit for bit", many.tobytes() == many1.tobytes())
    vac_nb = [k for k, i in enumerate(kept) if i in near_gone]
    bulk = [k for k, i in enumerate(kept) if i not in near_gone]
    # (not all: a vacancy's neighbour whose 4th nearest is another of the
    # vacancy's neighbours can complete the second-neighbour pattern, as in
    # OVITO's identify-diamond, which tests the same thing)
    other = sum(one[k] == 5 for k in vac_nb) / len(vac_nb)
    check("diamond+vacancies: >= 90 % of the vacancies' neighbours other", other >= 0.9, f"{other:.3f}")
    frac = sum(one[k] == 6 for k in bulk) / len(bulk)
    check("diamond+vacancies: >= 90 % of the other atoms cubic diamond", frac >= 0.9, f"{frac:.3f}")


def killed_and_resumed(d):
    """kill -9 during the structure stage, then a rerun: the bricks
    finished before the kill are reused and the channels equal an
    uninterrupted run's, byte for byte."""
    # random points: quick to tetrahedralize (the stage that runs first),
    # and every atom a csp of its own
    box = (100.0, 100.0, 100.0)
    pts = [tuple(rng.uniform(0, L) for L in box) for _ in range(50000)]
    _, dump = write_pair(d, "kill", pts, box)
    spec = "cna:2.5,acna,csp:12"
    whole = run_mvis(d, dump, spec, brick_atoms=1500, threads=1, tag="whole")
    store = os.path.join(d, "killed.h5")
    mvis("import", dump, "-o", store, "--brick-atoms", "1500", "--force")
    mvis("prep", store, "--no-defects")  # the tetra stage first, so the kill lands in the structure stage
    work = store + ".prep"
    p = subprocess.Popen([MVIS, "-q", "--threads", "1", "prep", store, "--structure", spec, "--no-defects"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    done = []
    while p.poll() is None and time.monotonic() - t0 < 120:
        done = [f for f in os.listdir(work) if f.startswith("structure-") and f.endswith(".bin")] \
            if os.path.isdir(work) else []
        if len(done) >= 3:
            p.send_signal(signal.SIGKILL)
            break
        time.sleep(0.002)
    p.wait()
    check("kill -9 landed inside the structure stage", p.returncode == -signal.SIGKILL and done,
          f"rc {p.returncode}, {len(done)} brick files")
    r = mvis("prep", store, "--structure", spec, "--no-defects", "--json")
    rep = json.loads(r.stdout)["structure"]
    check("rerun after kill -9: not taken for done", rep["already_done"] is False)
    check("rerun after kill -9: the finished bricks reused", len(done) <= rep["reused"] < rep["bricks"],
          f"{rep['reused']} of {rep['bricks']} reused, {len(done)} were done")
    a, b = by_id(whole), by_id(store)
    for k in a:
        check(f"rerun after kill -9: {k} equal to an uninterrupted run", a[k].tobytes() == b[k].tobytes())
    check("rerun after kill -9: the work files removed", not os.path.isdir(work) or
          not any(f.startswith("structure-") for f in os.listdir(work)))


def compare(name, ours, theirs):
    check(f"{name}: atom count", len(ours) == len(theirs), f"{len(ours)} vs {len(theirs)}")
    bad_cna = [i for i in theirs if ours.get(i, (None,))[0] != theirs[i][0]]
    check(f"{name}: cna equal on every atom", not bad_cna,
          f"{len(bad_cna)} differ, e.g. id {bad_cna[:5]}: ours {[ours.get(i) for i in bad_cna[:5]]} "
          f"lammps {[theirs[i] for i in bad_cna[:5]]}")
    bad_csp = []
    for i, (_, s) in theirs.items():
        o = float(ours[i][1]) if i in ours else float("nan")
        if not abs(o - s) <= 1e-6 * max(1.0, abs(s)) + 1e-5:
            bad_csp.append((i, o, s))
    check(f"{name}: csp equal to float precision", not bad_csp, f"{len(bad_csp)} differ, e.g. {bad_csp[:5]}")
    types = sorted({v[0] for v in theirs.values()})
    return types


def sample(d, name, pts, box, cutoff, n, pair_cutoff, periodic=True, brick_atoms=300, expect=None):
    data, dump = write_pair(d, name, pts, box, periodic)
    theirs = lammps(d, data, cutoff, n, pair_cutoff, periodic)
    store = run_mvis(d, dump, f"cna:{cutoff},csp:{n}", brick_atoms=brick_atoms, tag=name)
    ours, _ = store_values(store)
    types = compare(name, ours, theirs)
    if expect is not None:
        check(f"{name}: LAMMPS finds {expect}", types == expect, f"types {types}")
    return store, ours


def noisy(pts, box, sigma):
    out = []
    for p in pts:
        out.append(tuple((x + rng.gauss(0, sigma)) % L for x, L in zip(p, box)))
    return out


def main():
    with tempfile.TemporaryDirectory() as d:
        a_fcc, a_bcc, a_hcp = 3.615, 2.8665, 2.95
        # perfect periodic crystals: every atom its type, at every brick and periodic face
        pts, box = lattice("fcc", a_fcc, (6, 6, 6))
        sample(d, "fcc", pts, box, 0.854 * a_fcc, 12, 1.6 * a_fcc, expect=[1])
        pts, box = lattice("bcc", a_bcc, (7, 7, 7))
        sample(d, "bcc", pts, box, 1.207 * a_bcc, 8, 1.6 * a_bcc, expect=[3])
        pts, box = lattice("hcp", a_hcp, (7, 4, 4))
        sample(d, "hcp", pts, box, 1.2454 * a_hcp, 12, 1.6 * a_hcp, expect=[2])

        # vacancies and a void in fcc: the neighbours of a vacancy read other
        pts, box = lattice("fcc", a_fcc, (7, 7, 7))
        mid = [L / 2 for L in box]
        kept = [p for p in pts if math.dist(p, mid) > 4.0]  # the void
        kept = [p for p in kept if rng.random() > 0.02]  # vacancies
        # csp: an atom next to a vacancy has tied 12th-nearest neighbours
        # (LAMMPS picks one at random): compare cna here, csp on the noisy ones
        data, dump = write_pair(d, "vac", kept, box)
        theirs = lammps(d, data, 0.854 * a_fcc, 12, 1.6 * a_fcc)
        ours, _ = store_values(run_mvis(d, dump, f"cna:{0.854 * a_fcc},csp:12", brick_atoms=250, tag="vac"))
        bad = [i for i in theirs if ours[i][0] != theirs[i][0]]
        check("vacancies+void: cna equal on every atom", not bad, f"{len(bad)} differ")
        check("vacancies+void: both fcc and other", sorted({v[0] for v in theirs.values()}) == [1, 5])

        # noisy crystals with vacancies (no ties: csp compared too)
        noisy_fcc = noisy([p for p in pts if rng.random() > 0.02], box, 0.08)
        sample(d, "fcc_noisy", noisy_fcc, box, 0.854 * a_fcc, 12, 1.6 * a_fcc)
        pts_b, box_b = lattice("bcc", a_bcc, (7, 7, 7))
        noisy_bcc = noisy([p for p in pts_b if rng.random() > 0.02], box_b, 0.06)
        sample(d, "bcc_noisy", noisy_bcc, box_b, 1.207 * a_bcc, 8, 1.6 * a_bcc)

        # a free (non-periodic) crystal: its surface atoms take farther neighbours
        pts_f, box_f = lattice("fcc", a_fcc, (5, 5, 5))
        pts_f = [tuple(x + 1.0 for x in p) for p in noisy(pts_f, box_f, 0.05)]
        box_f = tuple(L + 2.0 for L in box_f)
        sample(d, "fcc_free", pts_f, box_f, 0.854 * a_fcc, 12, 3.0 * a_fcc, periodic=False)

        # the channels as store scalars: info, stats, exports, render
        store, ours = sample(d, "fcc_noisy2", noisy_fcc, box, 0.854 * a_fcc, 12, 1.6 * a_fcc)
        counts = {}
        for c, _ in ours.values():
            counts[c] = counts.get(c, 0) + 1
        names = {1: "fcc", 2: "hcp", 3: "bcc", 4: "icosahedral", 5: "other"}
        info = json.loads(mvis("info", store, "--json").stdout)
        check("info --json: cna counts per structure", info["structure"]["cna"] ==
              {names[k]: v for k, v in counts.items()}, str(info.get("structure")))
        check("info --json: stage structure done", info["stages"]["structure"] == "done")
        csp = [float(v[1]) for v in ours.values()]
        check("info --json: csp range", abs(info["structure"]["csp"]["max"] - max(csp)) < 1e-6 * max(csp))
        st = json.loads(mvis("stats", store, "--json").stdout)
        ch = {c["name"]: c for c in st["channels"]}
        check("stats: cna one bin per type", ch.get("cna", {}).get("counts") ==
              [counts.get(k, 0) for k in range(min(counts), max(counts) + 1)], str(ch.get("cna")))
        check("stats: csp channel", ch.get("csp", {}).get("atoms") == len(ours))
        out = os.path.join(d, "x.dump")
        mvis("export", store, "--to", "lammps-dump", "-o", out)
        with open(out) as f:
            lines = f.read().splitlines()
        head = next(i for i, l in enumerate(lines) if l.startswith("ITEM: ATOMS"))
        cols = lines[head].split()[2:]
        rows = [dict(zip(cols, l.split())) for l in lines[head + 1:]]
        check("export: cna and csp columns", "cna" in cols and "csp" in cols, str(cols))
        check("export: values as in the store",
              all(int(float(r["cna"])) == ours[int(r["id"])][0] and np.float32(float(r["csp"])) == ours[int(r["id"])][1]
                  for r in rows))
        img = os.path.join(d, "a.png")
        r = mvis("render", store, "-o", img, "--mode", "atoms", "--color-by", "cna", "--size", "64x48", ok=False)
        check("render atoms --color-by cna", r.returncode == 0 and os.path.exists(img), r.stderr)
        r = mvis("render", store, "-o", img, "--color-by", "csp", "--size", "64x48", "--force", ok=False)
        check("render volume --color-by csp", r.returncode == 0, r.stderr)
        r = mvis("render", store, "-o", img, "--color-by", "acna", "--size", "64x48", "--force", ok=False)
        check("render --color-by acna without the channel: exit 2, says what to run",
              r.returncode == 2 and "--structure acna" in r.stderr, r.stderr)

        # defects without a spec: --defect-from cna,csp (cna: 1 off the majority structure)
        mvis("prep", store, "--structure", f"cna:{0.854 * a_fcc},csp:12", "--defect-from", "cna,csp")
        with h5py.File(store, "r") as f:
            ids = f["/particles/all/id"][()]
            pos = f["/mvis/defects/positional"][()]
            ext = f["/mvis/defects/extra"][()]
            scal = f["/mvis/defects/scalar"][()]
        check("--defect-from cna: 1 exactly where cna is not fcc",
              all((p == 1.0) == (ours[int(i)][0] != 1) for i, p in zip(ids, pos)))
        check("--defect-from csp: the csp values", all(e == ours[int(i)][1] for i, e in zip(ids, ext)))
        check("--defect-from: a combined scalar in [0, 1]", float(scal.min()) >= 0 and float(scal.max()) <= 1
              and float(scal.max()) > 0)
        r = mvis("prep", store, "--defect-from", "acna", ok=False)
        check("--defect-from acna without the channel: exit 1", r.returncode == 1 and "--structure acna" in r.stderr,
              r.stderr)

        # bricked = one brick, threads 1 = 2, byte for byte
        data, dump = write_pair(d, "det", noisy_fcc, box)
        spec = f"cna:{0.854 * a_fcc},acna,csp:12"
        one = run_mvis(d, dump, spec, brick_atoms=100000, tag="one")
        many = run_mvis(d, dump, spec, brick_atoms=60, tag="many")
        many2 = run_mvis(d, dump, spec, brick_atoms=60, threads=1, tag="many1")
        with h5py.File(many, "r") as f:
            check("bricked store has many bricks", len(f["/mvis/bricks/offset"]) >= 16)

        a, b, c = by_id(one), by_id(many), by_id(many2)
        for k in a:
            check(f"bricked = one brick: {k} bit for bit", a[k].tobytes() == b[k].tobytes())
            check(f"threads 1 = 2: {k} bit for bit", b[k].tobytes() == c[k].tobytes())
        check("threads 1 = 2: stage files equal",
              open(many + ".d/structure.h5", "rb").read() == open(many2 + ".d/structure.h5", "rb").read())

        # a free block (no periodic cell): one brick holding every atom is
        # classified like many bricks, csp included. A corner atom has 3
        # neighbours inside the cna cutoff and its 12 nearest lie past the
        # first halo radius: it is redone wider in either layout, and its csp
        # is 0 only when the sample has fewer than 12 other atoms.
        data, dump = write_pair(d, "free", noisy_fcc, box, periodic=False)
        for spec, keys in ((f"cna:{0.854 * a_fcc},csp:12", ("cna", "csp")), ("csp:8", ("csp",)),
                           (f"cna:{0.854 * a_fcc},acna,csp:12", ("cna", "acna", "csp"))):
            a = by_id(run_mvis(d, dump, spec, brick_atoms=100000, tag="free_one"), keys)
            b = by_id(run_mvis(d, dump, spec, brick_atoms=60, tag="free_many"), keys)
            for k in keys:
                check(f"free block, {spec}: bricked = one brick: {k} bit for bit", a[k].tobytes() == b[k].tobytes(),
                      f"{np.count_nonzero(a[k] != b[k])} atoms differ")
            check(f"free block, {spec}: every csp > 0", bool(np.all(a["csp"] > 0)),
                  f"{np.count_nonzero(a['csp'] == 0)} zero")

        # a rerun is a no-op; a kill leaves it resumable (the per-brick files)
        r = mvis("prep", many, "--structure", spec, "--no-defects", "--json")
        check("rerun: already done", json.loads(r.stdout)["structure"]["already_done"] is True, r.stdout)

        diamonds(d)
        killed_and_resumed(d)

        # bad specs: one line, exit 1
        for bad in ["cna", "cna:x", "cna:-1", "csp:3", "csp:0", "foo", "acna:2", "cna:3,cna:4", ""]:
            r = subprocess.run([MVIS, "prep", many, "--structure", bad], capture_output=True, text=True)
            lines = r.stderr.strip().splitlines()
            check(f"--structure '{bad}': exit 1", r.returncode == 1, f"rc {r.returncode} {r.stderr}")
            check(f"--structure '{bad}': one line", len(lines) == 1 and lines[0].startswith("mvis: error:"),
                  r.stderr)
    CHECKS.finish()


if __name__ == "__main__":
    main()
