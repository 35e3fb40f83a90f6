#!/usr/bin/python3
"""Replays the steps of an `mpirun -np P mvis --threads 1 render` frame on P
free cores (bench/mpi_bench.sh; the machine it runs on is shared, so the
wall time of the run itself says little). Input: the MVIS_CHAIN_TRACE
files the ranks wrote (PREFIX.rank0 ...: "KIND BAND ROW CPU" lines, CPU the
rank's seconds of work in that step; render/cpu_render.cpp) and, for the
single process, its own trace. Each step starts when its rank has done the
step before and when the chain allows it:

- every rank's frame set-up (P) ends at a collective: the bands start when
  the last rank is done;
- a drawn row group (D) needs the same group from the rank in front;
- non-blocking sends (this build): the first step of band k needs the rank
  behind to have started its last group of band k - 2 (two band buffers);
- blocking sends (--blocking, the chain before): the step after a D needs
  the rank behind to have started that D.

Messages are taken as free (0.4 ms for a 1920-wide row at 10 GB/s). Prints
the replayed frame seconds for each trace and the speed-up over the first.

Usage: mpi_chain.py [--blocking] SINGLE_PREFIX RANKS_PREFIX
"""
import glob
import sys


def load(prefix):
    ranks = []
    for r in range(len(glob.glob(prefix + ".rank*"))):
        steps = []
        for line in open(f"{prefix}.rank{r}"):
            k, band, row, cpu = line.split()
            steps.append((k, int(band), int(row), float(cpu)))
        ranks.append(steps)
    return ranks


def replay(ranks, blocking):
    P = len(ranks)
    start = [dict() for _ in range(P)]  # (kind, band, row) -> start time
    end = [dict() for _ in range(P)]
    last_d = [dict() for _ in range(P)]  # band -> key of its last D
    for r in range(P):
        for k, b, row, _ in ranks[r]:
            if k == "D":
                last_d[r][b] = (k, b, row)
    pos = [0] * P
    clock = [0.0] * P
    done = 0
    total = sum(len(s) for s in ranks)
    # P: all ranks' set-ups, then they meet
    for r in range(P):
        while pos[r] < len(ranks[r]) and ranks[r][pos[r]][0] == "P":
            clock[r] += ranks[r][pos[r]][3]
            pos[r] += 1
            done += 1
    meet = max(clock)
    clock = [meet] * P
    prev = [None] * P  # the last step of each rank
    first_of_band = [set() for _ in range(P)]
    while done < total:
        moved = False
        for r in range(P):
            if pos[r] >= len(ranks[r]):
                continue
            k, b, row, cpu = ranks[r][pos[r]]
            key = (k, b, row)
            t = clock[r]
            ready = True
            if k == "D" and r + 1 < P:  # rays from the rank in front
                front = end[r + 1].get(("D", b, row))
                if front is None:
                    ready = False
                else:
                    t = max(t, front)
            if ready and r > 0 and b not in first_of_band[r] and not blocking and b >= 2:
                need = last_d[r - 1].get(b - 2)
                if need is not None:
                    s = start[r - 1].get(need)
                    if s is None:
                        ready = False
                    else:
                        t = max(t, s)
            if ready and r > 0 and blocking and prev[r] is not None and prev[r][0] == "D":
                s = start[r - 1].get(prev[r])
                if s is None:
                    ready = False
                else:
                    t = max(t, s)
            if not ready:
                continue
            first_of_band[r].add(b)
            start[r][key] = t
            end[r][key] = t + cpu
            clock[r] = t + cpu
            prev[r] = key
            pos[r] += 1
            done += 1
            moved = True
        if not moved:
            raise SystemExit("mpi_chain.py: the traces do not fit together (deadlock in the replay)")
    return max(clock)


args = [a for a in sys.argv[1:] if a != "--blocking"]
blocking = "--blocking" in sys.argv[1:]
if len(args) != 2:
    raise SystemExit(__doc__)
one = replay(load(args[0]), False)
many = load(args[1])
t = replay(many, blocking)
work = [sum(s[3] for s in steps) for steps in many]
print(f"replayed on free cores: 1 process {one:.2f} s; {len(many)} ranks {t:.2f} s "
      f"({'blocking' if blocking else 'non-blocking'} chain; CPU per rank "
      f"{', '.join(f'{w:.2f}' for w in work)} s): speed-up {one / t:.2f}")
