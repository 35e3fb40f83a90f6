#!/usr/bin/python3
"""The store's stage transactions, seen from outside with h5py:

- kill -9 at random moments of each stage (import, tetra+surface, defects):
  right after the kill the store is as it was before the stage or has the
  stage done, never half of it; a rerun then gives datasets equal to those of
  an uninterrupted run;
- ten preps with different --alpha keep the store and its stage files within
  1.2x of one run's size (a rerun replaces its stage file);
- the defects stage leaves the atoms and the mesh untouched, byte for byte;
- h5py reads every stage through the store's external links.

Usage: store_test.py PATH/TO/mvis
Prints 'N passed, M failed' and exits non-zero on any failure.
"""
import json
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
SEED = int(os.environ.get("MVIS_TEST_SEED", "20261214"))
rng = random.Random(SEED)


def datasets(path):
    """Every dataset reachable from the store (external links followed), as
    {name: array}; dangling links (stages not run) are left out."""
    out = {}

    def walk(g, prefix):
        for k in g.keys():
            name = f"{prefix}/{k}"
            try:
                obj = g[k]
            except KeyError:  # a dangling external link: the stage has not run
                continue
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[()]
            else:
                walk(obj, name)

    with h5py.File(path, "r") as f:
        walk(f, "")
    return out


def same(a, b):
    if a.keys() != b.keys():
        return False, f"datasets differ: {sorted(a.keys() ^ b.keys())}"
    for k in a:
        if a[k].shape != b[k].shape or not np.array_equal(a[k], b[k]):
            return False, f"{k} differs"
    return True, ""


def stage_names(path):
    return sorted(k for k in datasets(path) if k.startswith("/mvis/stages/"))


def timed(args):
    t = time.monotonic()
    mvis(*args)
    return time.monotonic() - t


def kill_at(args, delay):
    """Runs mvis ARGS and kills it with SIGKILL after `delay` seconds;
    True when it was killed (not already finished)."""
    p = subprocess.Popen([MVIS, "-q", *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        p.wait(timeout=delay)
        return False
    except subprocess.TimeoutExpired:
        p.send_signal(signal.SIGKILL)
        p.wait()
        return True


def store_size(path):
    total = os.path.getsize(path)
    d = path + ".d"
    if os.path.isdir(d):
        total += sum(os.path.getsize(os.path.join(d, f)) for f in os.listdir(d))
    return total


def main():
    print(f"store_test seed {SEED}")
    with tempfile.TemporaryDirectory() as tmp:
        j = lambda name: os.path.join(tmp, name)  # noqa: E731
        mvis("gen", "fcc", "--atoms", "80000", "-o", j("s.dump"))
        crystal = j("s.dump.crystal.toml")

        # the uninterrupted reference: import, prep (tetra, surface, defects)
        t_import = timed(["import", j("s.dump"), "-o", j("ref.h5"), "--crystal", crystal, "--brick-atoms", "10000"])
        after_import = datasets(j("ref.h5"))
        t_prep = timed(["prep", j("ref.h5"), "--alpha", "3"])
        ref = datasets(j("ref.h5"))
        check("reference has every stage", stage_names(j("ref.h5")) ==
              ["/mvis/stages/defects/status", "/mvis/stages/import/status", "/mvis/stages/surface/status",
               "/mvis/stages/tetra/status"], stage_names(j("ref.h5")))
        check("h5py reads the mesh through the links", "/mvis/tetra/cells" in ref and len(ref["/mvis/tetra/cells"]) > 0)
        check("h5py reads the defects through the links", "/mvis/defects/scalar" in ref)

        # import killed at random moments: no store, or a complete one
        for k in range(3):
            out = j(f"imp{k}.h5")
            killed = kill_at(["import", j("s.dump"), "-o", out, "--crystal", crystal, "--brick-atoms", "10000"],
                             rng.uniform(0.05, 0.95) * t_import)
            if os.path.exists(out):
                ok, why = same(datasets(out), after_import)
                check(f"import killed ({killed}): the store that exists is complete", ok, why)
            r = mvis("import", j("s.dump"), "-o", out, "--crystal", crystal, "--brick-atoms", "10000", "--force")
            ok, why = same(datasets(out), after_import)
            check(f"import rerun after kill {k} equals the uninterrupted run", ok, why)

        # prep killed at random moments (tetra+surface, then defects): the
        # store holds no stage or finished stages, and the rerun equals the
        # uninterrupted run
        before = datasets(j("imp0.h5"))
        kills = 0

        def fresh(store):
            # imported, not copied: a copy's links still name the original's
            # stage folder (mvis finds STORE.d by the name it is given)
            mvis("import", j("s.dump"), "-o", store, "--crystal", crystal, "--brick-atoms", "10000", "--force")

        for k in range(4):
            store = j(f"prep{k}.h5")
            fresh(store)
            killed = kill_at(["prep", store, "--alpha", "3"], rng.uniform(0.05, 0.97) * t_prep)
            kills += killed
            now = datasets(store)
            partial = [n for n in now if n not in before]
            tetra_done = "/mvis/tetra/cells" in now
            defects_done = "/mvis/defects/scalar" in now
            ok = all(now[n].shape == ref[n].shape and np.array_equal(now[n], ref[n]) for n in now)
            check(f"prep killed ({killed}) at try {k}: only whole stages, equal to the reference "
                  f"(tetra {tetra_done}, defects {defects_done})", ok and all(n in ref for n in partial))
            mvis("prep", store, "--alpha", "3")
            ok, why = same(datasets(store), ref)
            check(f"prep rerun after kill {k} equals the uninterrupted run", ok, why)
        check("at least two preps were killed mid-run", kills >= 2, f"{kills} of 4")

        # the defects stage alone, killed: mesh and atoms untouched
        store = j("prep0.h5")
        mesh_bytes = open(store + ".d/mesh.h5", "rb").read()
        store_bytes = open(store, "rb").read()
        t_def = timed(["prep", store, "--alpha", "3", "--defect-multipliers", "1,1,2"])
        for k in range(2):
            kill_at(["prep", store, "--alpha", "3", "--defect-multipliers", f"1,1,{3 + k}"],
                    rng.uniform(0.1, 0.9) * t_def)
            now = datasets(store)
            check(f"defects killed {k}: the defects are whole", "/mvis/defects/scalar" in now and
                  len(now["/mvis/defects/scalar"]) == len(ref["/mvis/defects/scalar"]))
        mvis("prep", store, "--alpha", "3")  # back to the reference multipliers
        ok, why = same(datasets(store), ref)
        check("defects rerun equals the uninterrupted run", ok, why)
        check("the defects stage did not write the mesh", open(store + ".d/mesh.h5", "rb").read() == mesh_bytes)
        check("the defects stage did not write the store", open(store, "rb").read() == store_bytes)

        # ten alphas: the store does not grow
        mvis("gen", "fcc", "--atoms", "20000", "--seed", "3", "-o", j("small.dump"))
        store = j("alpha.h5")
        mvis("import", j("small.dump"), "-o", store, "--crystal", j("small.dump.crystal.toml"), "--brick-atoms", "4000")
        mvis("prep", store, "--alpha", "3")
        one = store_size(store)
        sizes = []
        for a in ("2.6", "2.7", "2.8", "2.9", "3.1", "3.2", "3.3", "3.5", "4", "auto"):
            mvis("prep", store, "--alpha", a)
            sizes.append(store_size(store))
        check("ten preps stay within 1.2x of one", max(sizes) <= 1.2 * one, f"one {one}, after {sizes}")
        leftovers = [f for f in os.listdir(tmp) if f.endswith(".tmp")] + \
            [f for f in os.listdir(store + ".d") if not f.endswith(".h5")]
        check("no temporary files left", not leftovers, leftovers)
        check("no work folder left after prep", not os.path.exists(store + ".prep"))

        # a store imported over another: the old stage files are not taken
        # for the new store's
        mvis("import", j("s.dump"), "-o", store, "--force")
        st = json.loads(mvis("info", store, "--json").stdout)["stages"]
        check("re-imported store has no stages from the old one", st["tetra"] == "absent" and
              st["defects"] == "absent", st)
        check("the old store's stage files are removed", os.listdir(store + ".d") == [], os.listdir(store + ".d"))
        # two bricks with bad data (a compressed chunk of the ids damaged in
        # two places): every stage reports the same brick on every run
        store = j("bad.h5")
        fresh(store)
        damaged = corrupt(store, "/particles/all/id", [1, 2])
        check("two chunks damaged", damaged == 2, damaged)
        for what, args in (("tetra", ["prep", store, "--alpha", "3"]),
                           ("reduce", ["import", store, "-o", j("red.h5"), "--reduce", "2", "--force"])):
            errs = set()
            for threads in ("1", "2", "2", "2"):
                r = mvis("--threads", threads, *args, ok=False)
                errs.add((r.returncode, r.stderr.strip()))
            check(f"{what}: one error whatever the run", len(errs) == 1 and next(iter(errs))[0] != 0, errs)
        # defects: the mesh made before the damage, then the defects stage
        store = j("bad2.h5")
        fresh(store)
        mvis("prep", store, "--alpha", "3")
        corrupt(store, "/particles/all/id", [1, 2])
        errs = set()
        for k, threads in enumerate(("1", "2", "2", "2")):
            r = mvis("--threads", threads, "prep", store, "--alpha", "3", "--defect-multipliers", f"1,1,{2 + k}",
                     ok=False)
            errs.add((r.returncode, r.stderr.strip()))
        check("defects: one error whatever the run", len(errs) == 1 and next(iter(errs))[0] != 0, errs)
    CHECKS.finish()


def corrupt(path, name, chunks):
    """Flips bytes in the middle of the given (compressed) chunks of a
    dataset; returns how many it damaged."""
    with h5py.File(path, "r") as f:
        d = f[name]
        infos = [d.id.get_chunk_info(c) for c in chunks]
    n = 0
    with open(path, "r+b") as fh:
        for ci in infos:
            if ci.filter_mask != 0:
                continue  # stored raw: a flipped byte would not be noticed (issue: checksums)
            at = ci.byte_offset + ci.size // 2
            fh.seek(at)
            b = fh.read(16)
            fh.seek(at)
            fh.write(bytes(x ^ 0x5A for x in b))
            n += 1
    return n


if __name__ == "__main__":
    main()
