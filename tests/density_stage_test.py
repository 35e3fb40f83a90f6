#!/usr/bin/python3
"""Issue 23: the density surface (prep --surface density) as a stage like
the others:

- kill -9 during its splat, at random moments, then a rerun: right after
  the kill the stage file is the one before or the finished one, and the
  rerun reuses the bricks the killed run splatted and gives the stage file
  of an uninterrupted run, byte for byte;
- a rerun of a finished stage does no work: no nearest-neighbour sample,
  no splat (already done);
- `mvis info` (text and JSON) and `mvis verify` list the stage; verify
  checks its datasets and names the damage when they disagree.

Usage: density_stage_test.py PATH/TO/mvis
"""
import json
import os
import random
import sys
import tempfile
import time

import h5py

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import reliability_test as rt  # noqa: E402  (copy_store)
import store_test as st  # noqa: E402  (run, check, kill_at)

check, mvis = st.check, st.mvis
rng = random.Random(st.SEED)


def prep_json(store, *args):
    r = mvis("prep", store, "--no-defects", "--json", *args)
    return json.loads(r.stdout)["density_surface"]


def stage_bytes(store):
    p = store + ".d/density_surface.h5"
    return open(p, "rb").read() if os.path.exists(p) else None


def main():
    print(f"density_stage_test seed {st.SEED}")
    with tempfile.TemporaryDirectory() as tmp:
        j = lambda name: os.path.join(tmp, name)  # noqa: E731
        mvis("gen", "fcc", "--atoms", "24000", "-o", j("s.dump"))
        base = j("base.h5")
        mvis("import", j("s.dump"), "-o", base, "--brick-atoms", "1500")
        # a density surface at another isovalue: the stage runs again (the
        # splat does not depend on the isovalue), and the checks before it
        # take the nearest-neighbour distance from it instead of sampling
        first = prep_json(base, "--surface", "density", "--density-voxel", "1.0", "--density-iso", "0.03")
        check("first density stage sampled the nearest-neighbour distance", first["sampled"], first)
        before = stage_bytes(base)
        slow = ["--surface", "density", "--density-voxel", "1.0", "--density-iso", "0.04"]

        # the uninterrupted run
        ref = j("ref.h5")
        rt.copy_store(base, ref)
        t = time.monotonic()
        r = prep_json(ref, *slow)
        took = time.monotonic() - t
        want = stage_bytes(ref)
        check("the second isovalue is a new stage run, without a sample", not r["already_done"] and not r["sampled"]
              and r["reused"] == 0, r)
        check("the second isovalue changed the stage file", want != before)
        check("no per-brick splats left after the stage", not os.path.exists(ref + ".prep"))
        bricks = r["bricks"]
        check("the store has many bricks", bricks >= 10, bricks)

        # killed during the splat: the splat ends `mesh` seconds before the
        # run does
        splat, mesh_s = r["seconds"]["splat"], r["seconds"]["mesh"]
        kills = resumed = 0
        for k in range(3):
            s = j(f"kill{k}.h5")
            rt.copy_store(base, s)
            at = took - mesh_s - rng.uniform(0.15, 0.85) * splat
            kills += st.kill_at(["prep", s, "--no-defects", *slow], max(at, 0.05))
            now = stage_bytes(s)
            check(f"kill {k}: the stage file is the one before or the finished one", now in (before, want))
            again = prep_json(s, *slow)
            resumed += 0 < again["reused"] <= bricks and not again["already_done"]
            check(f"kill {k}: the rerun gives the stage file of the uninterrupted run", stage_bytes(s) == want)
            check(f"kill {k}: no per-brick splats left after the rerun", not os.path.exists(s + ".prep"))
        check("at least one run was killed", kills >= 1, f"{kills} of 3")
        check("at least one rerun took up the bricks the killed run had splatted", resumed >= 1, f"{resumed} of 3")

        # a finished stage: no sample, no splat, the file untouched
        t0 = os.stat(ref + ".d/density_surface.h5").st_mtime_ns
        again = prep_json(ref, *slow)
        check("rerun of a finished stage: already done, no sample, no splat",
              again["already_done"] and not again["sampled"] and again["seconds"]["splat"] == 0, again)
        check("rerun of a finished stage left its file alone",
              os.stat(ref + ".d/density_surface.h5").st_mtime_ns == t0 and stage_bytes(ref) == want)

        # info and verify list it
        info = json.loads(mvis("info", ref, "--json").stdout)
        check("info --json: stage density_surface done", info["stages"].get("density_surface") == "done",
              info["stages"])
        text = mvis("info", ref).stdout
        check("info: the stages line names density_surface done", "density_surface done" in text, text)
        v = mvis("verify", ref, "--json", ok=False)
        vj = json.loads(v.stdout)
        check("verify: sound, stage density_surface done",
              v.returncode == 0 and vj["stages"].get("density_surface") == "done", v.stdout + v.stderr)
        check("verify read the density surface's file",
              any(f["path"].endswith("density_surface.h5") and f["datasets"] >= 6 for f in vj["files"]), vj["files"])
        # damaged (through h5py, so the checksums still hold): verify names it
        bad = j("bad.h5")
        rt.copy_store(ref, bad)
        with h5py.File(bad + ".d/density_surface.h5", "r+") as f:
            bt = f["/density_surface/brick_triangles"]
            row = bt[1]
            bt[0] = row
        v = mvis("verify", bad, ok=False)
        check("verify: a triangle filed twice is a problem naming density_surface.h5",
              v.returncode != 0 and "density_surface.h5" in v.stdout + v.stderr and "filed under two bricks" in
              v.stdout + v.stderr, v.stdout + v.stderr)
        rt.copy_store(ref, j("bad2.h5"))
        with h5py.File(j("bad2.h5") + ".d/density_surface.h5", "r+") as f:
            n = f["/density_surface/normals"]
            n[0] = 2 * n[0]
        v = mvis("verify", j("bad2.h5"), ok=False)
        check("verify: a normal of length 2 is a problem", v.returncode != 0 and "not 1" in v.stdout + v.stderr,
              v.stdout + v.stderr)

        # --surface alpha drops the stage: info says absent
        mvis("prep", ref, "--no-defects", "--surface", "alpha")
        info = json.loads(mvis("info", ref, "--json").stdout)
        check("after --surface alpha: stage density_surface absent",
              info["stages"].get("density_surface") == "absent", info["stages"])
    st.CHECKS.finish()


if __name__ == "__main__":
    main()
