#!/usr/bin/python3
"""Issue 24, faults injected by an LD_PRELOAD shim (tests/fault_inject.c):

- ENOSPC (a full disk) at a random byte offset during import, the tetra,
  defects and simplify stages of prep, export and render: exit 3, one line,
  no output that looks complete, no temporary file, the input and the store
  untouched (the store still passes `mvis verify`), and a rerun without the
  fault gives the datasets or bytes of an uninterrupted run;
- EIO on reading the store (the atoms, the mesh stage file): prep, render,
  export and verify exit 3 with one line naming the file;
- kill -9 of the simplify stage at random moments, then a rerun, gives the
  datasets of an uninterrupted run (import, tetra and defects are killed in
  store_test.py, export and render in reliability_test.py, structure in
  structure_test.py).

Usage: fault_test.py PATH/TO/mvis PATH/TO/libmvis_fault_inject.so
"""
import os
import random
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import reliability_test as rt  # noqa: E402  (tree_hash, copy_store, one_line_error)
import store_test as st  # noqa: E402  (run, check, kill_at, datasets, same)

MVIS, SHIM = sys.argv[1], sys.argv[2]
check, mvis = st.check, st.mvis
rng = random.Random(st.SEED)


# limits of single runs grow with the build's slowness (tests/CMakeLists.txt)
TIME_SCALE = float(os.environ.get("MVIS_TEST_TIME_SCALE", "1"))


def faulty(args, **fault):
    """mvis -q ARGS with the shim preloaded and MVIS_FAULT_* set from
    `fault`; returns the run and whether a fault was injected at all."""
    env = dict(os.environ, LD_PRELOAD=SHIM)
    # an ASan build wants its runtime first in the library list; the shim
    # only wraps libc calls, so the order does not matter to it
    env["ASAN_OPTIONS"] = (env.get("ASAN_OPTIONS", "") + ":verify_asan_link_order=0").lstrip(":")
    log = fault.pop("log")
    if os.path.exists(log):
        os.remove(log)
    env["MVIS_FAULT_LOG"] = log
    for k, v in fault.items():
        env[f"MVIS_FAULT_{k.upper()}"] = str(v)
    r = subprocess.run([MVIS, "-q", *args], capture_output=True, text=True, env=env, timeout=300 * TIME_SCALE)
    return r, os.path.exists(log)


def outputs_like(folder, prefix):
    return sorted(f for f in os.listdir(folder) if f.startswith(prefix))


def stage_files(store):
    d = store + ".d"
    return sorted(os.listdir(d)) if os.path.isdir(d) else []


def full_disk(j, dump, crystal):
    log = j("fault.log")
    imp = ["import", dump, "-o", "{o}", "--crystal", crystal, "--brick-atoms", "4000"]

    def fresh(store, prep=None):
        mvis(*[a.format(o=store) for a in imp], "--force")
        if prep is not None:
            mvis("prep", store, "--alpha", "3", *prep)

    # the references: an uninterrupted import and each prep stage after it
    ref = j("ref.h5")
    fresh(ref)
    after = {"import": st.datasets(ref)}
    sizes = {"import": os.path.getsize(ref)}
    stages = [("tetra", ["--no-defects"], "mesh.h5"), ("defects", [], "defects.h5"),
              ("simplify", ["--simplify"], "simplified.h5")]
    for name, extra, file in stages:
        mvis("prep", ref, "--alpha", "3", *extra)
        after[name] = st.datasets(ref)
        sizes[name] = os.path.getsize(os.path.join(ref + ".d", file))
    dump_hash = rt.tree_hash(dump)

    # import: no store, no temporary file
    for k in range(2):
        at = int(rng.uniform(0.05, 0.9) * sizes["import"])
        o = j(f"imp{k}.h5")
        r, hit = faulty([a.format(o=o) for a in imp], enospc_at=at, log=log)
        check(f"import, disk full at {at} B: the fault was hit", hit)
        rt.one_line_error(r, 3, [o], f"import, disk full at {at} B")
        left = outputs_like(j(""), f"imp{k}.h5")
        check(f"import, disk full at {at} B: nothing half-written", not left, left)
        mvis(*[a.format(o=o) for a in imp])
        ok, why = st.same(st.datasets(o), after["import"])
        check(f"import rerun after a full disk equals the uninterrupted run", ok, why)

    # each prep stage on a store that has the stages before it
    for i, (name, extra, file) in enumerate(stages):
        s = j(f"prep_{name}.h5")
        fresh(s, stages[i - 1][1] if i else None)
        before = rt.tree_hash(s, s + ".d")
        files_before = stage_files(s)
        at = int(rng.uniform(0.05, 0.9) * sizes[name])
        r, hit = faulty(["prep", s, "--alpha", "3", *extra], enospc_at=at, log=log)
        check(f"{name}, disk full at {at} B: the fault was hit", hit)
        rt.one_line_error(r, 3, [], f"{name}, disk full at {at} B")
        check(f"{name}, disk full: no stage published, no temporary file", stage_files(s) == files_before,
              f"{files_before} -> {stage_files(s)}")
        work = s + ".prep"  # the finished bricks a rerun resumes from
        tmp_left = [f for f in os.listdir(work) if f.endswith(".tmp")] if os.path.isdir(work) else []
        check(f"{name}, disk full: no temporary file in the work folder", not tmp_left, tmp_left)
        check(f"{name}, disk full: the store untouched", rt.tree_hash(s, s + ".d") == before)
        v = mvis("verify", s, ok=False)
        check(f"{name}, disk full: the store passes verify", v.returncode == 0, v.stdout + v.stderr)
        mvis("prep", s, "--alpha", "3", *extra)
        ok, why = st.same(st.datasets(s), after[name])
        check(f"{name} rerun after a full disk equals the uninterrupted run", ok, why)

    # export and render of the full store: no output, the store untouched
    before = rt.tree_hash(ref, ref + ".d")
    for what, args in (("export", ["export", ref, "--to", "vtu", "-o"]),
                       ("render", ["render", ref, "--size", "160x120", "-o"])):
        o = j(f"full_{what}.out")
        mvis(*args, o)
        want, size = open(o, "rb").read(), os.path.getsize(o)
        for f in outputs_like(j(""), f"full_{what}"):  # render writes the scene beside the image
            os.remove(j(f))
        at = int(rng.uniform(0.05, 0.9) * size)
        r, hit = faulty([*args, o], enospc_at=at, log=log)
        check(f"{what}, disk full at {at} B: the fault was hit", hit)
        rt.one_line_error(r, 3, [o], f"{what}, disk full at {at} B")
        left = outputs_like(j(""), f"full_{what}")
        check(f"{what}, disk full: nothing half-written", not left, left)
        mvis(*args, o)
        check(f"{what} rerun after a full disk gives the same bytes", open(o, "rb").read() == want)
    check("export and render with the disk full left the store untouched", rt.tree_hash(ref, ref + ".d") == before)
    check("the input dump untouched", rt.tree_hash(dump) == dump_hash)
    return ref


def read_errors(j, ref):
    """EIO from a byte past the store's metadata (half way through the file):
    a chunk read fails, and the error names the file."""
    log = j("eio.log")
    for file, runs in ((ref, [["prep", "{s}", "--alpha", "3", "--structure", "csp"],
                              ["export", "{s}", "--to", "lammps-dump", "-o", "{o}"], ["verify", "{s}"]]),
                       (ref + ".d/mesh.h5", [["render", "{s}", "--size", "64x48", "--mesh", "full", "-o", "{o}"],
                                             ["export", "{s}", "--to", "vtu", "-o", "{o}"], ["verify", "{s}"]])):
        at = os.path.getsize(file) // 2
        for k, args in enumerate(runs):
            o = j(f"eio_{k}.out")
            r, hit = faulty([a.format(s=ref, o=o) for a in args], eio_path=os.path.basename(file), eio_at=at, log=log)
            what = f"EIO in {os.path.basename(file)}, {args[0]}"
            check(f"{what}: the fault was hit", hit)
            rt.one_line_error(r, 3, [os.path.basename(file)], what)
            check(f"{what}: no output", not outputs_like(j(""), f"eio_{k}"))
    v = mvis("verify", ref, ok=False)
    check("the store is sound after the read errors", v.returncode == 0, v.stdout + v.stderr)


def killed_simplify(j, dump, crystal):
    s = j("kill_simplify.h5")
    mvis("import", dump, "-o", s, "--crystal", crystal, "--brick-atoms", "4000")
    mvis("prep", s, "--alpha", "3")
    before = st.datasets(s)
    t = time.monotonic()
    mvis("prep", s, "--alpha", "3", "--simplify")
    took = time.monotonic() - t
    want = st.datasets(s)
    kills = 0
    for k in range(3):
        s2 = j(f"kill_simplify{k}.h5")
        mvis("import", dump, "-o", s2, "--crystal", crystal, "--brick-atoms", "4000")
        mvis("prep", s2, "--alpha", "3")
        kills += st.kill_at(["prep", s2, "--alpha", "3", "--simplify"], rng.uniform(0.1, 0.9) * took)
        now = st.datasets(s2)
        whole = st.same(now, before)[0] or st.same(now, want)[0]
        check(f"simplify killed at try {k}: the store as before the stage or with it done", whole)
        mvis("prep", s2, "--alpha", "3", "--simplify")
        ok, why = st.same(st.datasets(s2), want)
        check(f"simplify rerun after kill {k} equals the uninterrupted run", ok, why)
    check("at least one simplify was killed mid-run", kills >= 1, f"{kills} of 3")


def main():
    print(f"fault_test seed {st.SEED}")
    with tempfile.TemporaryDirectory() as tmp:
        j = lambda name: os.path.join(tmp, name)  # noqa: E731
        mvis("gen", "fcc", "--atoms", "20000", "-o", j("s.dump"))
        crystal = j("s.dump.crystal.toml")
        ref = full_disk(j, j("s.dump"), crystal)
        read_errors(j, ref)
        killed_simplify(j, j("s.dump"), crystal)
    st.CHECKS.finish()


if __name__ == "__main__":
    main()
