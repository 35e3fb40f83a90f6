#!/usr/bin/env python3
"""The stages of issues 19, 20 and 24 on one store: a --tetra pattern mesh
passes `mvis verify` (its implied tets are filed under their anchor's brick,
not the brick of their lowest row, and verify knows it), the simplify stage
takes a pattern mesh (and verify passes the result), and
`prep --simplify` with the default --tetra auto makes a Delaunay mesh that
simplifies and verifies.

Usage: stages_together_test.py MVIS
"""
import json
import os
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from peer_check import Checks  # noqa: E402

CHECKS = Checks(sys.argv[1])
check, mvis = CHECKS.check, CHECKS.run


def main():
    with tempfile.TemporaryDirectory() as d:
        xyz, store = os.path.join(d, "d.xyz"), os.path.join(d, "d.h5")
        # a free diamond crystal with vacancies, with its crystal spec
        mvis("gen", "diamond-vacancy", "-o", xyz, "--atoms", "6000")
        mvis("import", xyz, "-o", store, "--brick-atoms", "900", "--crystal", xyz + ".crystal.toml")
        mvis("prep", store, "--tetra", "pattern", "--no-defects")
        info = json.loads(mvis("info", store, "--json").stdout)["mesh"]
        check("pattern mesh made, with implied tets", info["method"] == "pattern" and info["pattern_tets"] > 0,
              str(info))
        r = mvis("verify", store, ok=False)
        check("verify passes a pattern mesh", r.returncode == 0, r.stdout + r.stderr)
        r = mvis("prep", store, "--tetra", "pattern", "--no-defects", "--simplify", "--json", ok=False)
        check("simplify of a pattern mesh runs", r.returncode == 0, r.stderr)
        info = json.loads(mvis("info", store, "--json").stdout)["mesh"]
        check("a pattern mesh, simplified and current", info["method"] == "pattern" and
              0 < info["simplified_tets"] < info["tets"] and info["simplified_current"], str(info))
        r = mvis("verify", store, ok=False)
        check("verify passes the simplified pattern store", r.returncode == 0, r.stdout + r.stderr)
        mvis("prep", store, "--simplify")
        info = json.loads(mvis("info", store, "--json").stdout)["mesh"]
        check("--simplify with --tetra auto: a Delaunay mesh, simplified", info["method"] == "delaunay" and
              0 < info["simplified_tets"] < info["tets"] and info["simplified_current"], str(info))
        r = mvis("verify", store, ok=False)
        check("verify passes the simplified store", r.returncode == 0, r.stdout + r.stderr)
    CHECKS.finish()


if __name__ == "__main__":
    main()
