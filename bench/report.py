#!/usr/bin/env python3
"""Tables (Markdown, for bench/RESULTS.md) and plots (PNG) from the CSVs
the suite's scripts write.

  report.py table1 CSV --commit C --runs R --threads T --quick Q --command CMD
  report.py scaling CSV --commit C --runs R --threads T --size WxH --command CMD

Every figure is the median of its runs, with min-max beside it; a ratio
is mvis's time over the peer's (below 1: mvis is faster) unless its
column says otherwise. Targets come from the issues and the paper and
are shown as met or not met.
"""
import argparse
import csv
import datetime
import os
import statistics
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

# MaterialVis (the paper), Table 1, in ms: atoms, pre-processing, volume and
# surface, volume, surface, XRAY, atom-ball. 3.2 GHz quad-core, GTX 560.
PAPER = {
    "nacl-cracked": ("NaCl cracked", 25725, 9254, 707, 66, 11, 275, 28),
    "cu-line-defect": ("Cu line defect", 173677, 171559, 1329, 269, 15, 302, 187),
    "diamond-vacancy": ("Diamond vacancy defect", 44982, 17824, 891, 109, 14, 266, 49),
    "diamond-a-centers": ("A centers in diamond", 45005, 18072, 879, 112, 15, 265, 49),
    "graphite-slided": ("Graphite slided", 66576, 140563, 1405, 138, 13, 284, 72),
    "pd-hydrogen": ("Palladium with hydrogen", 137549, 103399, 1471, 254, 14, 298, 148),
    "cacuo2-spiral": ("CaCuO2 spiral", 199764, 114221, 1484, 305, 16, 337, 216),
    "sponge": ("Sponge", 534841, 602869, 2748, 1015, 22, 471, 578),
    "qdot": ("Quantum dot", 86338, 84376, 611, 145, 16, 175, 114),
    "qdot-alloy": ("Quantum dot, random alloy", 125595, 1161757, 730, 196, 16, 182, 181),
}
STEPS = ["prep", "render volume-surface", "render volume", "render surface", "render xray", "render atoms"]
STEP_NAMES = ["pre-processing", "volume+surface", "volume", "surface", "XRAY", "atom-ball"]
RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")


def med(rs, key="seconds"):
    v = [float(r[key]) for r in rs if r.get(key)]
    return statistics.median(v) if v else None


def span(rs, key="seconds"):
    v = [float(r[key]) for r in rs if r.get(key)]
    return f" [{min(v):.2f}-{max(v):.2f}]" if len(v) > 1 else ""


def rss_mib(rs):
    return max((int(r["peak_rss_kb"]) for r in rs if r["peak_rss_kb"]), default=0) / 1024


def fx(r):
    """A ratio with two significant digits, without exponents."""
    return f"{r:.0f}x" if r >= 100 else f"{r:.2g}x"


def stopped(rs):
    return any(r.get("extra", "").startswith("stopped") for r in rs)


def header(title, a):
    print(f"\n### {title}, {datetime.date.today()}, {os.cpu_count()} cores, {a.threads} threads, commit {a.commit}\n")
    print(f"Command: `{a.command.strip()}` (medians of {a.runs} runs, min-max beside them)\n")


def table1(a):
    rows = {}
    for r in csv.DictReader(open(a.csv)):
        rows.setdefault((r["sample"], r["step"]), []).append(r)
    samples = [s for s in PAPER if (s, "prep") in rows]
    quick = a.quick == "1"
    header("The paper's Table 1" + (" (quick: samples at 1/8 size, no ratios)" if quick else ""), a)
    print("mvis figures in seconds: `mvis prep` (whole command: tetra + surface + defects; the paper's "
          "pre-processing also simplified the mesh) and, per render mode, the renderer's frame time at "
          "1024x768 (reading the bricks, rendering, writing the PNG; whole command in the second table). "
          "Paper: MaterialVis, Table 1, 3.2 GHz quad-core CPU and GTX 560 GPU; this machine: "
          f"{os.cpu_count()} cores, llvmpipe (Mesa's software GL) for the GL modes.\n")
    cols = " | ".join(f"{n} s (paper s){'' if quick else ', mvis/paper'}" for n in STEP_NAMES)
    print(f"| sample | atoms (paper) | {cols} |")
    print("|---" * (2 + len(STEPS)) + "|")
    for s in samples:
        name, n_paper, *paper = PAPER[s]
        n = int(rows[(s, "prep")][0]["atoms"])
        cells = []
        for step, p in zip(STEPS, paper):
            rs = rows.get((s, step))
            if not rs:
                cells.append("-")
                continue
            t = med(rs, "frame_seconds") if step != "prep" else med(rs)
            ratio = "" if quick else f", {fx(t / (p / 1000))}"
            cells.append(f"{t:.2f}{span(rs, 'frame_seconds' if step != 'prep' else 'seconds')} ({p / 1000:.3g}){ratio}")
        print(f"| {name} | {n:,} ({n_paper:,}) | " + " | ".join(cells) + " |")
    print("\nWhole commands (process start, store open, GL context and shader compilation for the GL modes), "
          "import, the prep phases and peak RSS:\n")
    print("| sample | import s | prep: tetra+surface s | prep: defects s | " +
          " | ".join(f"{n} command s" for n in STEP_NAMES[1:]) + " | peak RSS MiB (all steps) |")
    print("|---" * (5 + len(STEPS) - 1) + "|")
    for s in samples:
        get = lambda step: f"{med(rows[(s, step)]):.2f}" if (s, step) in rows else "-"
        rss = max(rss_mib(rs) for (x, _), rs in rows.items() if x == s)
        print(f"| {PAPER[s][0]} | {get('import')} | {get('prep tetra+surface')} | {get('prep defects')} | " +
              " | ".join(get(st) for st in STEPS[1:]) + f" | {rss:.0f} |")
    if not quick:
        print()
        for step, name in zip(STEPS, STEP_NAMES):
            r = [med(rows[(s, step)], "frame_seconds" if step != "prep" else "seconds") /
                 (PAPER[s][2 + STEPS.index(step)] / 1000) for s in samples if (s, step) in rows]
            if r:
                faster = sum(x < 1 for x in r)
                print(f"- {name}: mvis/paper time ratio median {fx(statistics.median(r))} (range "
                      f"{fx(min(r))}-{fx(max(r))}); faster than the paper on {faster} of {len(r)} samples")
    # plot: mvis vs paper per step, log scale
    fig, axes = plt.subplots(1, len(STEPS), figsize=(3.2 * len(STEPS), 3.6), sharey=False)
    for ax, step, name in zip(axes, STEPS, STEP_NAMES):
        xs = [PAPER[s][2 + STEPS.index(step)] / 1000 for s in samples if (s, step) in rows]
        ys = [med(rows[(s, step)], "frame_seconds" if step != "prep" else "seconds") for s in samples
              if (s, step) in rows]
        ax.loglog(xs, ys, "o")
        lo, hi = min(xs + ys) / 2, max(xs + ys) * 2
        ax.plot([lo, hi], [lo, hi], "k--", lw=0.8, label="equal")
        ax.set_title(name)
        ax.set_xlabel("paper s")
        ax.set_ylabel("mvis s")
    axes[0].legend()
    fig.suptitle(f"Table 1: mvis vs the paper ({'quick, 1/8 size' if quick else 'paper size'}), commit {a.commit}")
    fig.tight_layout()
    out = os.path.join(RESULTS, "table1.png")
    fig.savefig(out, dpi=90)
    print(f"\nPlot: `bench/results/table1.png`")


def scaling(a):
    rows = {}
    for r in csv.DictReader(open(a.csv)):
        rows.setdefault((r["series"], int(r["atoms"]), r["step"]), []).append(r)
    header(f"Scaling series (render {a.size})", a)
    steps = ["import", "prep tetra+surface: sample", "prep tetra+surface: bricks", "prep tetra+surface: merge",
             "prep tetra+surface", "prep defects", "render volume-surface"]
    print("Per step: median seconds [min-max when several runs], µs per atom, peak RSS of the command. The prep phases come from "
          "`mvis prep --json` (sample: the sample triangulations that choose alpha and the halo; bricks: the "
          "per-brick pipeline; merge: the mesh written into the store). Steps above 1M atoms ran once.\n")
    print("| series | atoms | step | median s [min-max] | µs/atom | peak RSS MiB |")
    print("|---|---|---|---|---|---|")
    series = sorted({(s, n) for s, n, _ in rows})
    for s, n in series:
        for step in steps:
            rs = rows.get((s, n, step))
            if not rs:
                continue
            extra = f" ({rs[0]['extra']})" if rs[0]["extra"] and not rs[0]["extra"].startswith("frame") else ""
            gt = "> " if stopped(rs) else ""
            print(f"| {s} | {n:,} | {step}{extra} | {gt}{med(rs):.2f}{span(rs)} | {gt}{1e6 * med(rs) / n:.2f} | "
                  f"{rss_mib(rs):.0f} |")
    print()
    growth = []
    for s in ("random", "fcc"):
        ns = sorted(n for t, n in {(x, y) for x, y, _ in rows} if t == s)
        if len(ns) < 2:
            continue
        for step in ("import", "prep", "render volume-surface"):
            if (s, ns[0], step) in rows and (s, ns[-1], step) in rows:
                c0 = med(rows[(s, ns[0], step)]) / ns[0]
                c1 = med(rows[(s, ns[-1], step)]) / ns[-1]
                m0, m1 = rss_mib(rows[(s, ns[0], step)]), rss_mib(rows[(s, ns[-1], step)])
                growth.append((s, step, ns[0], ns[-1], c1 / c0, m0, m1, stopped(rows[(s, ns[-1], step)])))
    if growth:
        print("| series | step | atoms | cost per atom, largest / smallest | peak RSS MiB, smallest -> largest |")
        print("|---|---|---|---|---|")
        for s, step, n0, n1, g, m0, m1, stop in growth:
            gt = "> " if stop else ""
            print(f"| {s} | {step} | {n0:,} -> {n1:,} | {gt}{g:.2f}x{' (stopped)' if stop else ''} | {m0:.0f} -> "
                  f"{gt}{m1:.0f} ({m1 / m0:.2f}x) |")
    # peers
    print("\nPeers on the same inputs, same run (ratio: mvis time / peer time; below 1 mvis is faster):\n")
    print("| series | atoms | mvis step | mvis s | peer | peer s | ratio mvis/peer | peak RSS MiB mvis / peer |")
    print("|---|---|---|---|---|---|---|---|")
    pairs = [("import", "peer: ase.io.read"), ("prep tetra+surface", "peer: CGAL parallel"),
             ("prep tetra+surface", "peer: CGAL sequential"), ("prep defects only", "peer: LAMMPS compute cna/atom"),
             ("render volume (VTK scene)", "peer: VTK frame"), ("render volume (VTK scene)", "peer: VTK first frame")]
    for s, n in series:
        for mine, peer in pairs:
            m, p = rows.get((s, n, mine)), rows.get((s, n, peer))
            if not m or not p:
                continue
            tm = med(m, "seconds")
            if mine.startswith("render"):  # frame against frame
                fr = [float(r["extra"].split()[1]) for r in m if r["extra"].startswith("frame")]
                tm = statistics.median(fr) if fr else tm
            extra = f" ({p[0]['extra']})" if p[0]["extra"] else ""
            print(f"| {s} | {n:,} | {mine} | {tm:.2f} | {peer[6:]}{extra} | {med(p):.2f}{span(p)} | "
                  f"{tm / med(p):.2f} | {rss_mib(m):.0f} / {rss_mib(p):.0f} |")
    # plots: µs/atom and peak RSS against atoms
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
    for s, style in (("random", "-o"), ("fcc", "--s")):
        for step in ("import", "prep tetra+surface", "prep defects", "render volume-surface"):
            pts = sorted((n, med(rs), rss_mib(rs)) for (t, n, st), rs in rows.items() if t == s and st == step)
            if not pts:
                continue
            ax1.semilogx([p[0] for p in pts], [1e6 * p[1] / p[0] for p in pts], style, label=f"{s}: {step}")
            ax2.semilogx([p[0] for p in pts], [p[2] for p in pts], style, label=f"{s}: {step}")
    ax1.set_xlabel("atoms")
    ax1.set_ylabel("µs per atom")
    ax1.set_title("time per atom")
    ax2.set_xlabel("atoms")
    ax2.set_ylabel("peak RSS, MiB")
    ax2.set_title("peak memory")
    ax1.legend(fontsize=7)
    fig.suptitle(f"Scaling, {os.cpu_count()} cores, {a.threads} threads, commit {a.commit}")
    fig.tight_layout()
    fig.savefig(os.path.join(RESULTS, "scaling.png"), dpi=90)
    print("\nPlot: `bench/results/scaling.png`")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=["table1", "scaling"])
    ap.add_argument("csv")
    ap.add_argument("--commit", required=True)
    ap.add_argument("--runs", default="1")
    ap.add_argument("--threads", default="2")
    ap.add_argument("--quick", default="0")
    ap.add_argument("--size", default="")
    ap.add_argument("--command", default="")
    a = ap.parse_args()
    {"table1": table1, "scaling": scaling}[a.what](a)


if __name__ == "__main__":
    sys.exit(main())
