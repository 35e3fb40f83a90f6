#!/usr/bin/python3
"""`mpirun -np N mvis ...` (issue 22) against the single-process run:

- prep with -np 1, 2 and 3 writes the same mesh, defect and structure
  values as mvis without mpirun: the exported VTU and the atoms with their
  defect channels are the same bytes, for random points, a periodic crystal
  with vacancies (defects and csp) and a cracked crystal;
- import with -np 2 and 3 writes the same store bytes as without mpirun,
  parsing the input in byte-range shares, rank 0 sorting the bricks (the
  default) or, with --sort-on-ranks, each rank its own: LAMMPS dumps (a frame followed by another, whose header
  the shares cut; the last frame; a few atoms whose lines the shares cut;
  a periodic cell with atoms outside it in every share, warned about once)
  and extended XYZ (species first met in later shares, --mask; no cell,
  the masked atoms outside the others); a gzip dump is imported by rank 0
  alone; a bad line in a later share, a truncated frame, or one id in two
  shares gives the single process's error;
- render with -np 1, 2 and 3 writes the same PNG (and EXR) bytes as without
  mpirun: volume-surface and XRAY, with cut planes, an image of many bands
  and a --views batch, channels coloured over the value range the ranks
  scan in shares; a GL mode (rank 0 alone) too; a rank that fails
  (rank 0 cannot write its image, before or after the first frame or in
  the middle of one) stops every rank with the single process's error;
- a rank killed mid-prep leaves whole per-brick files; a rerun (with
  another rank count too) reuses them and gives the uninterrupted result;
- a failing brick on any rank stops every rank with the single process's
  one error line and exit code; a store the ranks do not share is refused.

Usage: mpi_test.py PATH/TO/mvis
Prints 'N passed, M failed' and exits non-zero on any failure.
"""
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time

MVIS = os.path.abspath(sys.argv[1])
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from peer_check import Checks  # noqa: E402

CHECKS = Checks(MVIS)
check = CHECKS.check
mvis = CHECKS.run
# Open MPI refuses root without these (CI containers run as root)
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1")


# limits of single runs grow with the build's slowness (tests/CMakeLists.txt)
TIME_SCALE = float(os.environ.get("MVIS_TEST_TIME_SCALE", "1"))


def mpirun_args(n, args, wdir=None):
    w = ["-wdir", wdir] if wdir else []
    return ["mpirun", "--oversubscribe", "-np", str(n), *w, MVIS, "-q", *args]


def mpirun(n, *args, ok=True, env=None, timeout=300 * TIME_SCALE):
    # a timeout: a rank left waiting for another is a failure, not a hang
    r = subprocess.run(mpirun_args(n, args), capture_output=True, text=True, env=env or ENV, timeout=timeout)
    if ok and r.returncode != 0:
        raise RuntimeError(f"mpirun -np {n} mvis {' '.join(args)} failed: {r.stderr}")
    return r


def children(pid):
    """The processes whose parent is pid (mpirun's ranks on this node)."""
    out = []
    for x in os.listdir("/proc"):
        try:
            if x.isdigit() and open(f"/proc/{x}/stat").read().rsplit(")", 1)[1].split()[1] == str(pid):
                out.append(int(x))
        except OSError:  # gone meanwhile
            pass
    return out


def read(p):
    with open(p, "rb") as f:
        return f.read()


def exports(store):
    """The exported mesh (VTU) and atoms with their channels (extxyz), bytes."""
    mvis("export", store, "--to", "vtu", "-o", store + ".vtu", "--force")
    mvis("export", store, "--to", "extxyz", "-o", store + ".xyz", "--force")
    return read(store + ".vtu"), read(store + ".xyz")


def mvis_lines(stderr):
    """mvis's own error lines (mpirun adds its notes about the exit code)."""
    return [l for l in stderr.splitlines() if l.startswith("mvis:")]


def same_prep_on_ranks(d, name, store, prep_args):
    """prep without mpirun, then with -np 1, 2, 3 on copies: same exports."""
    ref = os.path.join(d, f"{name}-ref.h5")
    shutil.copy(store, ref)
    mvis("prep", ref, *prep_args)
    want = exports(ref)
    check(f"{name}: the reference has a mesh", len(want[0]) > 1000)
    for n in (1, 2, 3):
        s = os.path.join(d, f"{name}-np{n}.h5")
        shutil.copy(store, s)
        mpirun(n, "prep", s, *prep_args)
        got = exports(s)
        check(f"{name}: -np {n} VTU = single process", got[0] == want[0])
        check(f"{name}: -np {n} atoms and channels = single process", got[1] == want[1])
        check(f"{name}: -np {n} leaves no STORE.prep/", not os.path.exists(s + ".prep"))
        # the mesh stage file itself: its chunks packed over the ranks
        # (io/chunk_merge.h) and written by rank 0, byte for byte
        check(f"{name}: -np {n} mesh.h5 bytes = single process",
              read(os.path.join(s + ".d", "mesh.h5")) == read(os.path.join(ref + ".d", "mesh.h5")))


def same_import_on_ranks(d):
    """import in byte-range shares = import without mpirun, byte for byte."""
    j = lambda *p: os.path.join(d, *p)  # noqa: E731
    mvis("gen", "random", "-o", j("a.dump"), "--atoms", "2000", "--seed", "3")
    mvis("gen", "random", "-o", j("b.dump"), "--atoms", "1500", "--seed", "4")
    frame0, frame1 = read(j("a.dump")), read(j("b.dump"))
    with open(j("two-frames.dump"), "wb") as f:  # frame 0 (2000 atoms), then frame 1
        f.write(frame0 + frame1)
    lines = frame0.decode().splitlines(keepends=True)
    with open(j("tiny.dump"), "w") as f:  # 5 atoms: the shares cut their lines
        f.write("".join(lines[:3]) + "5\n" + "".join(lines[4:9]) + "".join(lines[9:14]))
    # extended XYZ: Ni first met in the second half, Al in the last lines
    rows = [("Cu" if i < 200 else "Ni" if i < 290 else "Al", 0.37 * (i % 10), 0.41 * (i // 10 % 10), 0.53 * (i // 100))
            for i in range(300)]
    with open(j("mixed.extxyz"), "w") as f:
        f.write(f'300\nLattice="4 0 0 0 4.2 0 0 0 1.7" Properties=species:S:1:pos:R:3 pbc="F F F"\n')
        f.write("".join(f"{s} {x:.6f} {y:.6f} {z:.6f}\n" for s, x, y, z in rows))
    # no cell: the histogram spans every atom, the masked Al far out along x too
    with open(j("nocell.extxyz"), "w") as f:
        f.write("300\nProperties=species:S:1:pos:R:3\n")
        f.write("".join(f"{s} {x + (6 if s == 'Al' else 0):.6f} {y:.6f} {z:.6f}\n" for s, x, y, z in rows))
    # a periodic cell with atoms outside it in every share: wrapped, and counted once
    per = [l.replace("ff ff ff", "pp pp pp") for l in lines]
    for i in range(9, len(per), 97):
        c = per[i].split()
        c[3] = f"{float(c[3]) + 40.0:.6f}"
        per[i] = " ".join(c) + "\n"
    with open(j("outside.dump"), "w") as f:
        f.write("".join(per))
    subprocess.run(["gzip", "-k", "-f", j("a.dump")], check=True)
    cases = {
        "dump, a frame before another": ("two-frames.dump", []),
        "dump, the last of two frames": ("two-frames.dump", ["--frame", "last"]),
        "dump of 5 atoms": ("tiny.dump", []),
        "extxyz, species first met late": ("mixed.extxyz", []),
        "extxyz with --mask": ("mixed.extxyz", ["--mask", "Ni"]),
        "extxyz without a cell, --mask": ("nocell.extxyz", ["--mask", "Al"]),
        "periodic dump, atoms outside the cell": ("outside.dump", []),
        "gzip dump (rank 0 alone)": ("a.dump.gz", []),
    }
    for name, (src, opts) in cases.items():
        stores, notes = [], []
        # (ranks, --sort-on-ranks): rank 0 sorts (the default), or each rank its own bricks
        runs = ((0, False), (2, False), (2, True), (3, True))
        for n, on_ranks in runs:
            sub = f"imp{n}{'s' if on_ranks else ''}"
            os.makedirs(j(sub), exist_ok=True)
            args = ["import", j(src), "-o", j(sub, "s.h5"), "--brick-atoms", "300", "--force", *opts]
            if on_ranks:
                args.append("--sort-on-ranks")
            if n:
                r = subprocess.run(mpirun_args(n, args)[:-len(args) - 1] + args, capture_output=True, text=True,
                                   env=ENV, timeout=300 * TIME_SCALE)
                check(f"import {name}, -np {n}: runs", r.returncode == 0, r.stderr)
                split = f"parsed in {n} byte-range shares" in r.stdout
                check(f"import {name}, -np {n}: {'one process' if 'gzip' in name else 'in shares'}",
                      split != ("gzip" in name), r.stdout)
                # with --sort-on-ranks each rank sorts its own bricks (records exchanged by brick)
                sorted_here = on_ranks and "gzip" not in name
                check(f"import {name}, -np {n}{' --sort-on-ranks' if on_ranks else ''}: "
                      f"{'a' if sorted_here else 'no'} sort over the ranks",
                      (f"bricks sorted on {n} ranks" in r.stdout) == sorted_here, r.stdout)
            else:
                r = mvis(*args)
            notes.append(mvis_lines(r.stderr))
            stores.append(read(j(sub, "s.h5")))
        if "outside" in name:
            check(f"import {name}: atoms were wrapped", any("wrapped" in l for l in notes[0]), str(notes[0]))
        for k, (n, on_ranks) in enumerate(runs[1:], 1):
            how = f"-np {n}{' --sort-on-ranks' if on_ranks else ''}"
            check(f"import {name}: {how} = single process (store bytes)", stores[k] == stores[0])
            check(f"import {name}: {how} warns as the single process", notes[k] == notes[0], str(notes[k]))
        check(f"import {name}: no share files left", not any(".share-" in f for sub in ("imp2", "imp2s", "imp3s")
                                                            for f in os.listdir(j(sub))))
    # errors in a later share, and a frame shorter than its count: the
    # single process's line and exit code
    bad = lines[:]
    bad[-5] = bad[-5].replace(" ", " x", 1)
    with open(j("bad.dump"), "w") as f:
        f.write("".join(bad))
    short = lines[:-40]
    with open(j("short.dump"), "w") as f:
        f.write("".join(short))
    # two atoms of one id, in different shares (the ranks' id check)
    dup = lines[:]
    dup[-3] = lines[12].split()[0] + " " + " ".join(dup[-3].split()[1:]) + "\n"
    with open(j("dupid.dump"), "w") as f:
        f.write("".join(dup))
    for name, src in (("a bad line near the end", "bad.dump"), ("a truncated frame", "short.dump"),
                      ("a duplicate id across shares", "dupid.dump")):
        args = ["import", j(src), "-o", j("err.h5"), "--force"]
        single = mvis(*args, ok=False)
        check(f"import {name}: the single process fails", single.returncode == 2, single.stderr)
        for n, extra in ((2, []), (2, ["--sort-on-ranks"]), (3, ["--sort-on-ranks"])):
            r = mpirun(n, *args, *extra, ok=False)
            how = " ".join([f"-np {n}", *extra])
            check(f"import {name}, {how}: the single process's error line",
                  mvis_lines(r.stderr) == mvis_lines(single.stderr), r.stderr)
            check(f"import {name}, {how}: the single process's exit code", r.returncode == single.returncode)
            check(f"import {name}, {how}: no store, no share files",
                  not os.path.exists(j("err.h5")) and not any(".share-" in f for f in os.listdir(d)))


def same_render_on_ranks(d, store, periodic):
    """render without mpirun, then with -np 1, 2, 3: the same image bytes."""
    j = lambda *p: os.path.join(d, *p)  # noqa: E731
    with open(j("views.toml"), "w") as f:
        f.write('[[view]]\nazimuth = 30\n[[view]]\nview = "+x"\northographic = true\n'
                '[[view]]\neye = [90, 70, 80]\ntarget = [18, 21, 24]\nup = [0, 0, 1]\n')
    cut = "18,20,24,1,0.3,0.2"
    cases = {  # name: (store, options, files compared)
        # a cut, a band of 32 rows (many bands), the EXR's floats as well
        "cut": (store, ["--size", "96x200", "--tile", "32", "--cut", cut, "--cut", "0,0,40,0,0,1", "--exr",
                        "{out}.exr"], ["{out}", "{out}.exr", "{scene}"]),
        "xray": (store, ["--mode", "xray", "--size", "80x64", "--cut", cut, "--view", "-y"], ["{out}"]),
        "views": (store, ["--size", "64x48", "--views", j("views.toml")], [f"{{base}}-{k:04d}.png" for k in range(3)]),
        "atoms (GL, rank 0)": (store, ["--mode", "atoms", "--size", "64x48"], ["{out}"]),
        # a periodic cell: every tet drawn at each translate, cut to the cell
        "periodic": (periodic, ["--size", "64x48"], ["{out}"]),
        "periodic xray": (periodic, ["--mode", "xray", "--size", "64x48"], ["{out}"]),
        # a channel's colour range, scanned in shares over the ranks
        "defect_scalar over its range": (store, ["--color-by", "defect_scalar", "--size", "80x60"], ["{out}"]),
        "periodic csp over its range": (periodic, ["--color-by", "csp", "--size", "64x48", "--tile", "32"], ["{out}"]),
    }
    for name, (src, opts, files) in cases.items():
        def run(tag, n):
            base = j(f"render-{name.replace(' ', '_')}-{tag}")
            out = base + ".png"
            args = ["render", src, "-o", out, "--force"] + [o.format(out=out) for o in opts]
            if n:
                mpirun(n, *args)
            else:
                mvis(*args)
            got = []
            for f in files:
                p = f.format(out=out, base=base, scene=base + ".scene.toml")
                got.append(read(p) if os.path.exists(p) else None)
            return got
        want = run("ref", 0)
        check(f"render {name}: the reference images exist", all(w and len(w) > 100 for w in want))
        for n in (1, 2, 3):
            check(f"render {name}: -np {n} = single process (bytes)", run(f"np{n}", n) == want)

    # failures: one line, the single process's, and its exit code, from
    # every rank count; no rank is left waiting
    def same_failure(what, args, env=None, prefix=(), before=lambda: None):
        before()
        single = subprocess.run([*prefix, MVIS, "-q", *args], capture_output=True, text=True, timeout=300 * TIME_SCALE)
        check(f"{what}: the single process fails", single.returncode != 0 and mvis_lines(single.stderr), single.stderr)
        for n in (2, 3):
            cmd = mpirun_args(n, args)
            if prefix:
                cmd = cmd[:cmd.index(MVIS)] + list(prefix) + cmd[cmd.index(MVIS):]
            before()
            r = subprocess.run(cmd, capture_output=True, text=True, env=env or ENV, timeout=300 * TIME_SCALE)
            check(f"{what}, -np {n}: one error line, the single process's",
                  mvis_lines(r.stderr) == mvis_lines(single.stderr), r.stderr)
            check(f"{what}, -np {n}: the single process's exit code", r.returncode == single.returncode,
                  f"{r.returncode} vs {single.returncode}")

    # every rank fails alike (the stage is missing)
    shutil.copy(j("one", "r.h5"), j("bare.h5"))
    same_failure("render of a store without a mesh", ["render", j("bare.h5"), "-o", j("bare.png")])
    # rank 0 alone fails, before the chain starts
    same_failure("render into a missing folder", ["render", store, "-o", j("no", "such", "x.png"), "--size", "64x48"])
    # rank 0 alone fails at the second frame, the others wait in the chain
    # (a failed run removes the folder in the way: made again for each)
    same_failure("render whose second frame cannot be written",
                 ["render", store, "-o", j("blocked.png"), "--size", "64x48", "--views", j("views.toml"), "--force"],
                 before=lambda: os.makedirs(j("blocked-0001.png.tmp"), exist_ok=True))
    # rank 0 alone fails in the middle of a frame (its PNG outgrows a file
    # size limit) while the ranks in front of it go on sending
    limit = ["sh", "-c", 'if [ "${OMPI_COMM_WORLD_RANK:-0}" = 0 ]; then ulimit -f 4; fi; exec "$0" "$@"']
    same_failure("render whose image outgrows the disk on rank 0",
                 ["render", store, "-o", j("big.png"), "--size", "400x600", "--no-legend", "--force"],
                 env=dict(ENV, OMPI_MCA_btl="self,tcp"), prefix=limit)


def main():
    r = subprocess.run([MVIS, "--version"], capture_output=True, text=True)
    check("--version names Open MPI", "Open MPI" in r.stdout, r.stdout)

    with tempfile.TemporaryDirectory() as d:
        j = lambda *p: os.path.join(d, *p)  # noqa: E731

        # import: -np 2 = no mpirun, byte for byte (same file name, two folders)
        mvis("gen", "random", "-o", j("r.dump"), "--atoms", "8000")
        for sub in ("one", "two"):
            os.mkdir(j(sub))
        mvis("import", j("r.dump"), "-o", j("one", "r.h5"), "--brick-atoms", "500")
        for n in (2, 3):
            mpirun(n, "import", j("r.dump"), "-o", j("two", "r.h5"), "--brick-atoms", "500", "--force")
            check(f"import -np {n} = single process (store bytes)", read(j("one", "r.h5")) == read(j("two", "r.h5")))
        # shares too large for --mem: rank 0 sorts alone, out of core, from the share files
        mvis("gen", "random", "-o", j("m.dump"), "--atoms", "400000")
        for sub in ("m1", "m2"):
            os.mkdir(j(sub))
        args = ["import", j("m.dump"), "--brick-atoms", "20000", "--force"]
        mvis(*args, "-o", j("m1", "m.h5"), "--mem", "32M")
        r = subprocess.run(mpirun_args(2, [])[:-1] + ["--mem", "32M", *args, "-o", j("m2", "m.h5"), "--sort-on-ranks"],
                           capture_output=True, text=True, env=ENV, timeout=300 * TIME_SCALE)
        check("import -np 2 --mem 32M --sort-on-ranks: parsed in shares, sorted on rank 0 alone",
              r.returncode == 0 and "parsed in 2 byte-range shares" in r.stdout and "sorted on" not in r.stdout,
              r.stdout + r.stderr)
        check("import -np 2 --mem 32M = single process (store bytes)", read(j("m1", "m.h5")) == read(j("m2", "m.h5")))
        same_import_on_ranks(d)

        # prep: random points; a periodic crystal with vacancies, with the
        # defects and structure stages; a cracked crystal (free surfaces)
        same_prep_on_ranks(d, "random", j("one", "r.h5"), ["--alpha", "none"])
        mvis("gen", "diamond-vacancy", "-o", j("dv.dump"), "--atoms", "3000", "--periodic")
        mvis("import", j("dv.dump"), "-o", j("dv.h5"), "--brick-atoms", "300", "--crystal", j("dv.dump.crystal.toml"))
        same_prep_on_ranks(d, "diamond-vacancy periodic", j("dv.h5"), ["--structure", "csp,acna"])
        mvis("gen", "nacl-cracked", "-o", j("nc.dump"), "--atoms", "4000")
        mvis("import", j("nc.dump"), "-o", j("nc.h5"), "--brick-atoms", "400", "--crystal", j("nc.dump.crystal.toml"))
        same_prep_on_ranks(d, "nacl-cracked", j("nc.h5"), [])

        # render: the cracked crystal (defect colours, a surface, 14 bricks)
        same_render_on_ranks(d, j("nacl-cracked-ref.h5"), j("diamond-vacancy periodic-ref.h5"))

        # a rank killed mid-prep: whole brick files stay; a rerun reuses them
        mvis("gen", "random", "-o", j("big.dump"), "--atoms", "25000")
        mvis("import", j("big.dump"), "-o", j("big.h5"), "--brick-atoms", "500")
        shutil.copy(j("big.h5"), j("big-ref.h5"))
        mvis("prep", j("big-ref.h5"))
        want = exports(j("big-ref.h5"))
        p = subprocess.Popen(mpirun_args(2, ["prep", j("big.h5")]), stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, env=ENV)
        killed = None
        t0 = time.monotonic()
        while p.poll() is None and time.monotonic() - t0 < 120:
            work = j("big.h5.prep")
            done = [f for f in os.listdir(work) if f.endswith(".bin")] if os.path.isdir(work) else []
            if len(done) >= 4:
                ranks = children(p.pid)
                if ranks:
                    killed = max(ranks)
                    os.kill(killed, signal.SIGKILL)
                    break
            time.sleep(0.05)
        rc = p.wait()
        check("a rank was killed mid-prep", killed is not None and rc != 0, f"rc {rc}")
        check("the killed job published no mesh", not os.path.exists(j("big.h5.d", "mesh.h5")))
        left = [f for f in os.listdir(j("big.h5.prep")) if f.endswith(".bin")]
        check("the killed job left brick files", len(left) >= 4, str(len(left)))
        r = mpirun(3, "prep", j("big.h5"), "--json")
        reused = json.loads(r.stdout)["tetra_surface"]["reused"]
        check("the rerun reuses the killed job's bricks", reused >= len(left), f"{reused} of {len(left)}")
        check("the rerun after the kill = the uninterrupted run", exports(j("big.h5")) == want)

        # a failing brick: coincident atoms in two bricks far apart; every
        # rank count reports the single process's line (the lowest brick's)
        lines = read(j("r.dump")).decode().splitlines()
        n = int(lines[3])
        atoms = lines[9:]
        dup = [f"{100000 + k} " + " ".join(atoms[i].split()[1:]) for k, i in enumerate((0, n - 1))]
        lines[3] = str(n + 2)
        with open(j("dup.dump"), "w") as f:
            f.write("\n".join(lines + dup) + "\n")
        mvis("import", j("dup.dump"), "-o", j("dup.h5"), "--brick-atoms", "500")
        single = mvis("prep", j("dup.h5"), ok=False)
        check("coincident atoms fail the single process", single.returncode == 2, single.stderr)
        for n in (2, 3):
            r = mpirun(n, "prep", j("dup.h5"), ok=False)
            check(f"-np {n}: one error line, the single process's", mvis_lines(r.stderr) == mvis_lines(single.stderr),
                  r.stderr)
            check(f"-np {n}: the single process's exit code", r.returncode == single.returncode, str(r.returncode))

        # a store the ranks do not share: two folders, one path
        for sub in ("a", "b"):
            os.mkdir(j(sub))
            shutil.copy(j("one", "r.h5"), j(sub, "s.h5"))
        cmd = mpirun_args(1, ["prep", "s.h5"], wdir=j("a")) + [":"] + mpirun_args(1, ["prep", "s.h5"], wdir=j("b"))[1:]
        cmd.remove("--oversubscribe")
        cmd.insert(1, "--oversubscribe")
        r = subprocess.run(cmd, capture_output=True, text=True, env=ENV)
        got = mvis_lines(r.stderr)
        check("a store not shared by all ranks is refused with one line",
              len(got) == 1 and "not on a file system shared by all ranks" in got[0], r.stderr)
        check("... exit code 3 (I/O)", r.returncode == 3, str(r.returncode))
        check("... and nothing prepped", not os.path.exists(j("a", "s.h5.d", "mesh.h5")))
    CHECKS.finish()


main()
