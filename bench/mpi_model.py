#!/usr/bin/python3
"""Weak-scaling model of `mpirun -np P mvis prep` (issue 22) for 64-1024
ranks, from per-brick costs measured on this machine (bench/mpi_bench.sh)
and assumed cluster figures. Prints a markdown table for bench/RESULTS.md.

Per rank: A atoms in bricks of B atoms, each triangulated with its halo
(grow = points/atoms). One rank alone takes
    T1 = sample + A*c + A*grow*bytes_atom/bw_node + A*m
(c: brick seconds per atom, m: merge seconds per atom, both measured). With
P ranks and today's merge (rank 0 reads every rank's brick files and writes
the stage file):
    TP = sample + A*c + A*grow*bytes_atom/bw_rank(P) + P*A*m + collectives
bw_rank(P) = min(bw_node, bw_fs/P) (the shared file system's aggregate
bandwidth split over the ranks); collectives: 12 per prep, each
2*log2(P) latencies. The 'per-rank merge' column is the alternative of
issue 22's item 2 not built here (each rank writes its own stage file,
rank 0 joins them with virtual datasets: P*link_s instead of P*A*m).
Efficiency = T1/TP. With --render-c, the same for `mpirun -np P mvis
render` (the sort-last chain, below).
"""
import argparse
import math

ap = argparse.ArgumentParser()
ap.add_argument("--c", type=float, required=True, help="brick seconds per atom, one thread (measured)")
ap.add_argument("--m", type=float, required=True, help="merge seconds per atom (measured)")
ap.add_argument("--sample", type=float, required=True, help="sample triangulation seconds per rank (measured)")
ap.add_argument("--grow", type=float, required=True, help="points triangulated per owned atom (measured)")
ap.add_argument("--threads", type=int, default=32, help="threads per rank (cores of a node)")
ap.add_argument("--bytes-atom", type=float, default=40, help="bytes read per point (position, id, species)")
ap.add_argument("--bw-node", type=float, default=5e9, help="one node's file-system bandwidth, B/s")
ap.add_argument("--bw-fs", type=float, default=100e9, help="the shared file system's aggregate bandwidth, B/s")
ap.add_argument("--latency", type=float, default=5e-6, help="network latency, s")
ap.add_argument("--link-s", type=float, default=2e-3, help="per-rank cost of joining a stage file, s")
ap.add_argument("--render-c", type=float, default=0,
                help="render seconds per atom, one thread, 1080p (measured; 0: no render table)")
ap.add_argument("--bw-net", type=float, default=10e9, help="network bandwidth between two ranks, B/s")
ap.add_argument("--render-overhead", type=float, default=1.0,
                help="a rank's render work over its share of one process's (measured: the tets of neighbouring "
                     "bricks each rank loads and sorts out too)")
a = ap.parse_args()

c = a.c / a.threads  # bricks spread over a rank's threads (TBB)


def times(P, A):
    io1 = A * a.grow * a.bytes_atom / a.bw_node
    ioP = A * a.grow * a.bytes_atom / min(a.bw_node, a.bw_fs / P)
    coll = 12 * 2 * math.log2(max(P, 2)) * a.latency
    t1 = a.sample + A * c + io1 + A * a.m
    tp = a.sample + A * c + ioP + P * A * a.m + coll
    tq = a.sample + A * c + ioP + A * a.m + P * a.link_s + coll
    return t1, tp, tq


print("| ranks P | atoms/rank | T1 s | TP s (rank-0 merge) | eff. | TP s (per-rank merge) | eff. |")
print("|---|---|---|---|---|---|---|")
for P in (64, 128, 256, 512, 1024):
    for A in (4e6, 16e6, 64e6):
        t1, tp, tq = times(P, A)
        print(f"| {P} | {A / 1e6:.0f}M | {t1:.1f} | {tp:.1f} | {100 * t1 / tp:.0f} % | {tq:.1f} | {100 * t1 / tq:.0f} % |")


def atoms_for(P, eff, merge_on_root):
    """Smallest atoms per rank with T1/TP >= eff (None: none up to 1e10)."""
    A = 1e4
    while A < 1e10:
        t1, tp, tq = times(P, A)
        if t1 / (tp if merge_on_root else tq) >= eff:
            return A
        A *= 1.1
    return None


print()
print("| ranks P | atoms/rank for >= 80 %, rank-0 merge | per-rank merge |")
print("|---|---|---|")
for P in (64, 128, 256, 512, 1024):
    r, q = atoms_for(P, 0.8, True), atoms_for(P, 0.8, False)
    fmt = lambda x: "none (merge grows with P)" if x is None else f"{x / 1e6:.2f}M"  # noqa: E731
    print(f"| {P} | {fmt(r)} | {fmt(q)} |")
# Sort-last render over ranks (render/cpu_render.cpp): the visibility
# order is cut into one run per rank and each band's ray states (64 bytes
# a pixel) go down the chain of ranks, front to back, so "over" and early
# ray termination stay exact. A rank's work per frame is A * r / threads
# (r: render seconds per atom of one thread at this image size, measured);
# it flows down the chain in nb = H/32 rows of work tiles, and the chain
# fills after P - 1 of them: TP = (nb + P - 1) * max(step, msg) with
# step = work / nb, msg = W * 32 * 64 B / bw_net + latency; T1 = work.
# The last column is the same chain flowing per 32x32 work tile (W/32 *
# H/32 units, not built).
if a.render_c:
    W, H = 1920, 1080
    print()
    print("| ranks P | atoms/rank | tile rows | frame s, 1 rank's share | TP s (chain) | eff. | MB per message "
          "| eff. with 32x32-tile units (not built) |")
    print("|---|---|---|---|---|---|---|---|")
    for P in (2, 8, 64, 256, 1024):
        for A in (4e6, 16e6, 64e6):
            work = A * a.render_c / a.threads
            one = work  # the frame's share of one process
            work *= a.render_overhead
            nb = H // 32
            msg_b = W * (H / nb) * 64
            step = max(work / nb, msg_b / a.bw_net + a.latency)
            tp = (nb + P - 1) * step
            # the chain flowing per 32x32 work tile instead of per band
            nt = (W // 32) * (H // 32)
            tq = (nt + P - 1) * max(work / nt, 32 * 32 * 64 / a.bw_net + a.latency)
            print(f"| {P} | {A / 1e6:.0f}M | {nb} | {one:.2f} | {tp:.2f} | {100 * one / tp:.0f} % | "
                  f"{msg_b / 1e6:.1f} | {100 * one / tq:.0f} % |")
    # The chain with the work of each rank in a different part of the image
    # (rank r's bricks cover only its own 1/P of the rows: the front rank's
    # lowest, as a sample seen from above, or highest, seen from below),
    # simulated row by row: a rank
    # draws row i once it has drawn row i - 1 and the rank in front has
    # sent row i, and (its send buffer) once the rank behind has started
    # row i - D: D = 1 is the blocking chain (a rank at most one row
    # ahead), D = 2 bands of 256 rows the non-blocking one (16 rows of work
    # tiles). Work per rank per frame as above; messages as above.
    def chain(P, work, nb, depth, msg, front_low):
        per_row = [[0.0] * nb for _ in range(P)]
        for r in range(P):
            k = r if front_low else P - 1 - r  # rank r's part of the rows, from the top
            own = k * nb // P, max(k * nb // P + 1, (k + 1) * nb // P)
            for i in range(*own):
                per_row[r][i] = work / (own[1] - own[0])
        start = [[0.0] * nb for _ in range(P)]
        end = [[0.0] * nb for _ in range(P)]
        for i in range(nb):
            for r in range(P - 1, -1, -1):  # the front rank (P - 1) first
                t = end[r][i - 1] if i else 0.0
                if r < P - 1:
                    t = max(t, end[r + 1][i] + msg)
                if r > 0 and i - depth >= 0:
                    t = max(t, start[r - 1][i - depth])
                start[r][i] = t
                end[r][i] = t + per_row[r][i]
        return end[0][nb - 1]

    print()
    print("| ranks P | front rank's rows | frame s, 1 rank's share | TP s, blocking chain (1 row ahead) | eff. | "
          "TP s, 2-band queue | eff. |")
    print("|---|---|---|---|---|---|---|")
    nb = H // 32
    msg = W * 32 * 64 / a.bw_net + a.latency
    for P in (2, 8, 32):
        for low in (True, False):
            A = 4e6
            one = A * a.render_c / a.threads
            work = one * a.render_overhead
            t1 = chain(P, work, nb, 1, msg, low)
            t2 = chain(P, work, nb, 2 * 256 // 32, msg, low)
            print(f"| {P} | {'lowest' if low else 'highest'} | {one:.2f} | {t1:.2f} | {100 * one / t1:.0f} % | "
                  f"{t2:.2f} | {100 * one / t2:.0f} % |")
    # for comparison: binary swap of independent partial images (not exact
    # with early termination, see README), float RGBA, log2(P) rounds
    frame = W * H * 16
    for P in (64, 1024):
        rounds = int(math.log2(P))
        sent = frame * (1 - 1 / P)
        print(f"\nbinary swap (for comparison), P={P}: {rounds} rounds, {sent / 1e6:.1f} MB sent per rank per "
              f"frame, {1e3 * (sent / a.bw_net + rounds * a.latency):.1f} ms at {a.bw_net / 1e9:.0f} GB/s")
