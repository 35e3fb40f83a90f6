#!/usr/bin/env python3
"""Octahedral interstitial sites for the defects validation sample
(bench/defects_validation.sh): fcc with lattice constant A, oriented
x=[11-2], y=[111], z=[1-10] as LAMMPS's `lattice fcc A orient ...` makes it,
in a cube of half-width HALF. Sites keep 8 A from the faces, 10 A from the
screw dislocation line (x=0.61, y=0.37), clear of the void and 12 A from
each other. Prints LAMMPS `create_atoms 1 single` commands.

With a periodic box LX LY LZ (bench/defects_validation_periodic.sh: the
box [0, L) of whole lattice repeats, no dislocation, the void at VX VY VZ
of radius VR) the sites may lie anywhere, next to the faces too, and the
distances are the minimum-image ones.

Usage: lammps_interstitials.py A HALF N SEED [LX LY LZ VX VY VZ VR]
"""
import math, random, sys

a, half, n, seed = float(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
box = [float(v) for v in sys.argv[5:8]] if len(sys.argv) > 5 else None
s6, s3, s2 = math.sqrt(6), math.sqrt(3), math.sqrt(2)
axes = [(1 / s6, 1 / s3, 1 / s2), (1 / s6, 1 / s3, -1 / s2), (-2 / s6, 1 / s3, 0)]  # crystal [100] [010] [001] in the lab
void = (0.4 * half, -0.4 * half, 0.3 * half)
void_r = 0.2 * half
if box:
    void, void_r = tuple(float(v) for v in sys.argv[8:11]), float(sys.argv[11])
    half = max(box)


def dist(p, q):
    if not box:
        return math.dist(p, q)
    return math.sqrt(sum(min(abs(u - v) % L, L - abs(u - v) % L) ** 2 for u, v, L in zip(p, q, box)))


rng = random.Random(seed)
cells = int(half / a * 2) + 2
sites = []
for _ in range(100000):
    if len(sites) == n:
        break
    i, j, k = (rng.randint(-cells, cells) for _ in range(3))
    # a cube corner (lattice site) plus a/2 [100]: an octahedral hole
    p = [a * (i * axes[0][c] + j * axes[1][c] + k * axes[2][c]) + a / 2 * axes[0][c] for c in range(3)]
    if box:
        p = [v % L for v, L in zip(p, box)]
    elif max(abs(v) for v in p) > half - 8 or math.hypot(p[0] - 0.61, p[1] - 0.37) < 10:
        continue
    if dist(p, void) < void_r + 10 or any(dist(p, q) < 12 for q in sites):
        continue
    sites.append(p)
if len(sites) < n:
    sys.exit(f"only {len(sites)} interstitial sites fit")
for p in sites:
    print(f"create_atoms 1 single {p[0]:.6f} {p[1]:.6f} {p[2]:.6f} units box")
