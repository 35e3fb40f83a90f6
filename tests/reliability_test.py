#!/usr/bin/python3
"""Issue 24, seen from outside:

- a flipped byte in a position, a mesh and a defect chunk each gives exit 3
  and a one-line error naming the dataset from prep, render, export and
  verify, and leaves no output behind (Fletcher32 on every dataset);
- `mvis verify` passes a sound store and its --json says so;
- kill -9 of export and render at random moments, then a rerun, gives the
  bytes of an uninterrupted run (import, tetra and defects: store_test.py);
- a file-size limit at a random size (a full disk: writes fail with EFBIG)
  during import, prep, export and render gives exit 3, no output, no
  temporary file, the input and the store untouched;
- a store cut short gives a clear one-line error;
- a second writer on a store (two preps, import --force during a render)
  is refused with a message saying the store is in use.

Usage: reliability_test.py PATH/TO/mvis
"""
import hashlib
import json
import os
import random
import shutil
import subprocess
import sys
import tempfile
import time

import h5py

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import store_test as st  # noqa: E402  (its helpers: run, check, kill_at, corrupt)

MVIS = st.MVIS
check, mvis, kill_at = st.check, st.mvis, st.kill_at
rng = random.Random(st.SEED)


def tree_hash(*paths):
    h = hashlib.sha256()
    for p in paths:
        files = [p] if os.path.isfile(p) else sorted(
            os.path.join(r, f) for r, _, fs in os.walk(p) for f in fs) if os.path.isdir(p) else []
        for f in files:
            h.update(f.encode())
            h.update(open(f, "rb").read())
    return h.hexdigest()


def copy_store(src, dst):
    shutil.copy(src, dst)
    if os.path.isdir(src + ".d"):
        shutil.copytree(src + ".d", dst + ".d")


def one_line_error(r, code, words, name):
    lines = r.stderr.strip().splitlines()
    check(f"{name}: exit {code}", r.returncode == code, f"{r.returncode}: {r.stderr}")
    check(f"{name}: one line naming {words}", len(lines) == 1 and all(w in r.stderr for w in words), r.stderr)


def flip(path, name, chunk=0):
    """Flips one bit in the middle of a chunk, stored raw or compressed
    (store_test.corrupt skips raw chunks: they had no checksum)."""
    with h5py.File(path, "r") as f:
        ci = f[name].id.get_chunk_info(chunk)
    with open(path, "r+b") as fh:
        at = ci.byte_offset + ci.size // 2
        fh.seek(at)
        b = fh.read(1)
        fh.seek(at)
        fh.write(bytes([b[0] ^ 0x10]))


def checksums(j, ref, fresh_import):
    r = mvis("verify", ref, "--json", ok=False)
    rep = json.loads(r.stdout) if r.stdout else {}
    check("verify passes a sound store", r.returncode == 0 and rep.get("ok") is True, r.stdout + r.stderr)
    check("verify read chunks of the store and its stage files",
          len(rep.get("files", [])) == 3 and all(f["chunks"] > 0 and f["unchecksummed_datasets"] == 0
                                                  for f in rep.get("files", [])), rep.get("files"))
    cases = [
        ("position", "", "/particles/all/position",
         [["render", "{s}", "-o", "{o}.png", "--size", "48x48"], ["export", "{s}", "--to", "lammps-dump", "-o", "{o}"]]),
        ("mesh", ".d/mesh.h5", "/tetra/cells",
         [["render", "{s}", "-o", "{o}.png", "--size", "48x48"], ["export", "{s}", "--to", "vtu", "-o", "{o}"]]),
        ("defect", ".d/defects.h5", "/defects/scalar",
         [["render", "{s}", "-o", "{o}.png", "--size", "48x48", "--color-by", "defect_scalar"],
          ["export", "{s}", "--to", "vtu", "-o", "{o}"]]),
    ]
    for what, file, dataset, runs in cases:
        s = j(f"bad_{what}.h5")
        copy_store(ref, s)
        flip(s + file, dataset)
        for k, args in enumerate(runs + [["verify", "{s}"]]):
            out = j(f"out_{what}_{k}")
            r = mvis(*[a.format(s=s, o=out) for a in args], ok=False)
            one_line_error(r, 3, [dataset, "Fletcher32"], f"{what} chunk flipped, {args[0]}")
            left = [f for f in os.listdir(j("")) if f.startswith(f"out_{what}_{k}")]
            check(f"{what} chunk flipped, {args[0]}: no output left", not left, left)
    # prep reads the atoms: a fresh store (no stages) with a damaged position chunk
    s = j("bad_prep.h5")
    fresh_import(s)
    flip(s, "/particles/all/position")
    one_line_error(mvis("prep", s, "--alpha", "3", ok=False), 3, ["/particles/all/position", "Fletcher32"],
                   "position chunk flipped, prep")
    check("failed prep published no stage", not os.path.exists(s + ".d/mesh.h5"))
    # a store cut short
    s = j("cut.h5")
    copy_store(ref, s)
    with open(s, "r+b") as fh:
        fh.truncate(os.path.getsize(s) // 2)
    for args in (["verify", s], ["render", s, "-o", j("cut.png"), "--size", "48x48"], ["prep", s]):
        r = mvis(*args, ok=False)
        check(f"store cut short, {args[0]}: one-line error naming it",
              r.returncode in (2, 3) and len(r.stderr.strip().splitlines()) == 1 and s in r.stderr, r.stderr)


def killed_outputs(j, ref):
    for what, args, out in (("export", ["export", ref, "--to", "vtu", "-o"], "k.vtu"),
                            ("render", ["render", ref, "--size", "320x240", "-o"], "k.png")):
        t = time.monotonic()
        mvis(*args, j("full_" + out))
        took = time.monotonic() - t
        want = open(j("full_" + out), "rb").read()
        for k in range(3):
            o = j(f"{k}_{out}")
            kill_at([*args, o, "--force"], rng.uniform(0.05, 0.95) * took)
            if os.path.exists(o):
                check(f"{what} killed: an output that exists is complete", open(o, "rb").read() == want)
            mvis(*args, o, "--force")
            check(f"{what} rerun after kill {k} gives the same bytes", open(o, "rb").read() == want)


def full_disk(j, ref, dump, crystal):
    before_in = tree_hash(dump)
    before_store = tree_hash(ref, ref + ".d")
    store_size = os.path.getsize(ref)
    mesh_size = os.path.getsize(ref + ".d/mesh.h5")
    cases = [
        ("import", lambda o: ["import", dump, "-o", o, "--crystal", crystal, "--brick-atoms", "4000"], store_size),
        ("export", lambda o: ["export", ref, "--to", "vtu", "-o", o], mesh_size),
        ("render", lambda o: ["render", ref, "--size", "200x150", "-o", o], 20000),
    ]
    for what, args, size in cases:
        for k in range(3):
            limit_kb = max(1, int(rng.uniform(0.05, 0.9) * size / 1024))
            o = j(f"full_{what}_{k}.out")
            cmd = "ulimit -f {}; exec {} -q {}".format(limit_kb, MVIS, " ".join(args(o)))
            r = subprocess.run(["sh", "-c", cmd], capture_output=True, text=True)
            one_line_error(r, 3, [], f"{what} with the disk full at {limit_kb} KB")
            left = [f for f in os.listdir(j("")) if f.startswith(f"full_{what}_{k}")]
            check(f"{what} with the disk full: nothing half-written", not left, left)
    # prep: the stage files of a fresh store
    s = j("full_prep.h5")
    mvis("import", dump, "-o", s, "--crystal", crystal, "--brick-atoms", "4000")
    limit_kb = max(1, int(rng.uniform(0.05, 0.9) * mesh_size / 1024))
    r = subprocess.run(["sh", "-c", f"ulimit -f {limit_kb}; exec {MVIS} -q prep {s} --alpha 3"],
                       capture_output=True, text=True)
    one_line_error(r, 3, [], f"prep with the disk full at {limit_kb} KB")
    d = s + ".d"
    check("prep with the disk full: no stage published, no temporary file",
          not os.path.isdir(d) or not [f for f in os.listdir(d) if f.startswith("mesh") or f.endswith(".tmp")],
          os.listdir(d) if os.path.isdir(d) else [])
    r = mvis("verify", s, ok=False)
    check("the store is sound after prep ran out of disk", r.returncode == 0, r.stdout + r.stderr)
    check("the input and the reference store are untouched",
          tree_hash(dump) == before_in and tree_hash(ref, ref + ".d") == before_store)


def wait_locked(path, proc, kind, timeout=120):
    """Waits until `proc` holds its flock on `path` (kind WRITE: exclusive,
    READ: shared), read from /proc/locks: a fixed sleep lost the race on a
    loaded machine, and a probe lock of our own would take part in it."""
    ino = str(os.stat(path).st_ino)
    end = time.monotonic() + timeout
    while time.monotonic() < end and proc.poll() is None:
        with open("/proc/locks") as f:
            for line in f:
                w = line.split()  # N: FLOCK ADVISORY WRITE PID MAJ:MIN:INODE START END
                if len(w) >= 6 and w[1] == "FLOCK" and w[3] == kind and w[4] == str(proc.pid) and \
                        w[5].split(":")[-1] == ino:
                    return True
        time.sleep(0.005)
    return False


def concurrency(j, dump, crystal):
    s = j("busy.h5")
    mvis("import", dump, "-o", s, "--crystal", crystal, "--brick-atoms", "4000")
    p = subprocess.Popen([MVIS, "-q", "prep", s, "--alpha", "3"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    check("the first prep locks the store", wait_locked(s, p, "WRITE"))
    r = mvis("prep", s, "--alpha", "3", ok=False)
    first = p.wait()
    check("the first prep finishes", first == 0)
    one_line_error(r, 3, [s, "in use by another mvis process"], "a second prep on the store")
    r = mvis("verify", s, ok=False)
    check("the store is sound after two preps", r.returncode == 0, r.stdout + r.stderr)
    # import --force while a render reads the store
    before = tree_hash(s)
    p = subprocess.Popen([MVIS, "-q", "render", s, "--size", "640x480", "-o", j("busy.png")],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    check("the render locks the store", wait_locked(s, p, "READ"))
    r = mvis("import", dump, "-o", s, "--force", ok=False)
    rendered = p.wait()
    check("the render finishes", rendered == 0)
    one_line_error(r, 3, [s, "in use by another mvis process"], "import --force during a render")
    check("the store the render read is untouched", tree_hash(s) == before)


def main():
    with tempfile.TemporaryDirectory() as tmp:
        j = lambda name: os.path.join(tmp, name)  # noqa: E731
        mvis("gen", "fcc", "--atoms", "20000", "-o", j("s.dump"))
        crystal = j("s.dump.crystal.toml")

        def fresh(store):
            mvis("import", j("s.dump"), "-o", store, "--crystal", crystal, "--brick-atoms", "4000", "--force")

        ref = j("ref.h5")
        fresh(ref)
        mvis("prep", ref, "--alpha", "3")
        checksums(j, ref, fresh)
        killed_outputs(j, ref)
        full_disk(j, ref, j("s.dump"), crystal)
        concurrency(j, j("s.dump"), crystal)
    st.CHECKS.finish()


if __name__ == "__main__":
    main()
