#!/usr/bin/python3
"""`mvis prep --tetra none` (issue 25, memory): the structure and defects
stages without the mesh stages.

On a free crystal with an edge dislocation (`gen cu-line-defect`, its crystal
spec beside it) in several bricks, and on a periodic fcc crystal:
- `prep --tetra none --structure cna,acna,csp --crystal SPEC` writes the same
  `/mvis/structure/*` and `/mvis/defects/*` bytes as a full `prep` of the
  same store (which first makes the mesh);
- `info` then reports no mesh (tetra and surface absent) and the channels;
- a later `prep` without `--tetra none` builds the mesh and finds the
  structure stage done;
- options that make, shape or read the mesh (`--simplify`, `--alpha`, ...)
  and a run with nothing to do are refused in one line, exit 1, before any
  stage runs.

Usage: structure_no_mesh_test.py PATH/TO/mvis
"""
import json
import os
import subprocess
import sys
import tempfile

import h5py

MVIS = sys.argv[1]
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from peer_check import Checks  # noqa: E402

CHECKS = Checks(MVIS)
check = CHECKS.check
mvis = CHECKS.run


def channels(store, groups):
    """{group/name: bytes} of every dataset in the given store groups."""
    out = {}
    with h5py.File(store, "r") as f:
        for g in groups:
            for name, ds in f[f"/mvis/{g}"].items():
                if isinstance(ds, h5py.Dataset):
                    out[f"{g}/{name}"] = ds[()].tobytes()
    return out


def stages(store):
    return json.loads(mvis("info", store, "--json").stdout)["stages"]


def sample(d, name, gen_args, spec, crystal):
    dump = os.path.join(d, f"{name}.dump")
    mvis("gen", *gen_args, "-o", dump)
    full, none = os.path.join(d, f"{name}-full.h5"), os.path.join(d, f"{name}-none.h5")
    for s in (full, none):
        mvis("import", dump, "-o", s, "--brick-atoms", "3000")
    extra = ["--crystal", dump + ".crystal.toml"] if crystal else ["--no-defects"]
    mvis("prep", full, "--structure", spec, *extra)
    r = mvis("--threads", "2", "prep", none, "--tetra", "none", "--structure", spec, *extra, "--json")
    rep = json.loads(r.stdout)
    check(f"{name}: --tetra none reports no mesh stage", "tetra_surface" not in rep and "structure" in rep,
          r.stdout)
    groups = ["structure"] + (["defects"] if crystal else [])
    a, b = channels(full, groups), channels(none, groups)
    check(f"{name}: the same channels as a full prep", sorted(a) == sorted(b) and len(a) >= 3, f"{sorted(a)} {sorted(b)}")
    for k in a:
        check(f"{name}: {k} byte for byte", a[k] == b.get(k), k)
    st = stages(none)
    check(f"{name}: info: no mesh", st.get("tetra") == "absent" and st.get("surface") == "absent", str(st))
    check(f"{name}: info: structure done", st.get("structure") == "done", str(st))
    if crystal:
        check(f"{name}: info: defects done", st.get("defects") == "done", str(st))
    info = json.loads(mvis("info", none, "--json").stdout)
    check(f"{name}: info --json has no mesh", "mesh" not in info, str(info.keys()))
    if crystal:
        # both stages in one run = each in a run of its own, byte for byte
        # (the structure first, as prep runs them; then the defects alone)
        sep = os.path.join(d, f"{name}-separate.h5")
        mvis("import", dump, "-o", sep, "--brick-atoms", "3000")
        mvis("prep", sep, "--tetra", "none", "--structure", spec, "--no-defects")
        mvis("prep", sep, "--tetra", "none", *extra)
        a, b = channels(none, groups), channels(sep, groups)
        check(f"{name}: structure + defects in one run = separate runs, byte for byte",
              a.keys() == b.keys() and all(a[k] == b[k] for k in a), str(sorted(k for k in a if a.get(k) != b.get(k))))
    # the mesh later: the structure stage is found done
    r = mvis("prep", none, "--structure", spec, *extra, "--json")
    rep = json.loads(r.stdout)
    check(f"{name}: a later prep builds the mesh", rep["tetra_surface"]["tets"] > 0 and
          rep["tetra_surface"]["already_done"] is False, r.stdout)
    check(f"{name}: ... and finds the structure done", rep["structure"]["already_done"] is True, r.stdout)
    st = stages(none)
    check(f"{name}: info: tetra and surface done", st.get("tetra") == "done" and st.get("surface") == "done", str(st))
    return none


def main():
    with tempfile.TemporaryDirectory() as d:
        sample(d, "line", ["cu-line-defect", "--atoms", "12000"], "cna:3.087,acna,csp", crystal=True)
        sample(d, "pfcc", ["fcc", "--periodic", "--atoms", "8000"], "cna:3.087,acna,csp:8", crystal=False)

        # refused in one line, exit 1, nothing run
        fresh = os.path.join(d, "fresh.h5")
        mvis("import", os.path.join(d, "pfcc.dump"), "-o", fresh)
        for args, word in [(["--simplify"], "--simplify"), (["--simplify-for", "cna"], "--simplify-for"),
                           (["--alpha", "3"], "--alpha"), (["--halo", "9"], "--halo"),
                           (["--merge-duplicates"], "--merge-duplicates"), ([], "nothing to do")]:
            extra = ["--structure", "csp"] if word != "nothing to do" else ["--no-defects"]
            r = subprocess.run([MVIS, "prep", fresh, "--tetra", "none", *extra, *args], capture_output=True, text=True)
            lines = r.stderr.strip().splitlines()
            check(f"--tetra none {' '.join(args)}: exit 1", r.returncode == 1, f"rc {r.returncode} {r.stderr}")
            check(f"--tetra none {' '.join(args)}: one line naming {word}",
                  len(lines) == 1 and lines[0].startswith("mvis: error:") and word in lines[0], r.stderr)
        check("refusals ran no stage", all(v in ("absent", "done") for v in stages(fresh).values()) and
              stages(fresh).get("structure") == "absent", str(stages(fresh)))
    CHECKS.finish()


if __name__ == "__main__":
    main()
