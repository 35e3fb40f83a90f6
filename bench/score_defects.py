#!/usr/bin/env python3
"""Scores mvis's defect channels against LAMMPS `compute cna/atom` in a
LAMMPS dump exported by `mvis export --to lammps-dump` (it carries the
c_cna column of the input and every defect_* column). Positives: atoms CNA
does not call FCC (c_cna != 1). Prints one CSV row per atom set:

  set,atoms,positives,auc_scalar,auc_positional,auc_vacancy,auc_extra,
  p_topological,r_topological,best_f1,best_threshold,p_best,r_best

"interior" leaves out atoms within MARGIN (default 8 A) of the sample's
bounding box, whose free surfaces both tools flag trivially; "all" keeps
them. "topological" flags an atom with an empty neighbour site or an
off-site neighbour (vacancy > 0 or extra > 0); "best" is the threshold on
the combined scalar with the best F1 (reported with its value, as a
ceiling, not a tuned default).

REF names the reference: "cna" (default, positives c_cna != 1) or
"centro:T" (positives LAMMPS `compute centro/atom` c_centro > T, in A^2).

Usage: score_defects.py DUMP LABEL [MARGIN] [REF]
"""
import sys

import numpy as np

path, label = sys.argv[1], sys.argv[2]
margin = float(sys.argv[3]) if len(sys.argv) > 3 else 8.0
ref = sys.argv[4] if len(sys.argv) > 4 else "cna"
with open(path) as f:
    for line in f:
        if line.startswith("ITEM: ATOMS"):
            names = line.split()[2:]
            break
    keep = [i for i, c in enumerate(names) if c != "element"]
    data = np.loadtxt(f, usecols=keep)
col = {names[i]: data[:, k] for k, i in enumerate(keep)}
xyz = np.stack([col["x"], col["y"], col["z"]], 1)
lo, hi = xyz.min(0), xyz.max(0)
interior = np.all((xyz - lo > margin) & (hi - xyz > margin), 1)


def auc(score, pos):
    """Mann-Whitney: P(score of a positive > score of a negative), ties half."""
    order = np.argsort(score, kind="mergesort")
    s = score[order]
    ranks = np.empty(len(s))
    i = 0
    while i < len(s):
        j = i
        while j + 1 < len(s) and s[j + 1] == s[i]:
            j += 1
        ranks[order[i:j + 1]] = (i + j) / 2 + 1
        i = j + 1
    npos = int(pos.sum())
    return (ranks[pos].sum() - npos * (npos + 1) / 2) / (npos * (len(pos) - npos))


def precision_recall(flag, pos):
    tp = int((flag & pos).sum())
    return tp / max(int(flag.sum()), 1), tp / max(int(pos.sum()), 1)


for name, sel in (("interior", interior), ("all", np.ones(len(interior), bool))):
    pos = col["c_cna"][sel] != 1 if ref == "cna" else col["c_centro"][sel] > float(ref.split(":")[1])
    sc = col["defect_scalar"][sel]
    topo = (col["defect_vacancy"][sel] > 0) | (col["defect_extra"][sel] > 0)
    pt, rt = precision_recall(topo, pos)
    best = (0, 0, 0, 0)
    for t in np.unique(np.round(sc, 3)):
        p, r = precision_recall(sc > t, pos)
        f1 = 2 * p * r / max(p + r, 1e-12)
        best = max(best, (f1, t, p, r))
    print(f"{label} {name},{int(sel.sum())},{int(pos.sum())},{auc(sc, pos):.4f},{auc(col['defect_positional'][sel], pos):.4f},"
          f"{auc(col['defect_vacancy'][sel], pos):.4f},{auc(col['defect_extra'][sel], pos):.4f},{pt:.4f},{rt:.4f},"
          f"{best[0]:.4f},{best[1]:.3f},{best[2]:.4f},{best[3]:.4f}")
