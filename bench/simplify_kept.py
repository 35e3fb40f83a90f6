#!/usr/bin/env python3
# What a simplified mesh keeps (issue 20): its tets and the full mesh's sorted by the first reason that
# can hold them - an atom outside the flat interval, a surface vertex, a vertex on a face between the
# bricks' tet sets (frozen when each brick is simplified alone), else interior (the star cap, the link
# condition, orientation, quality). Reads the stage files with h5py.
# Usage: /usr/bin/python3 bench/simplify_kept.py STORE.h5 LO HI
import h5py, numpy as np, sys
base = sys.argv[1]; lo, hi = float(sys.argv[2]), float(sys.argv[3])
m = h5py.File(base + '.d/mesh.h5'); s = h5py.File(base + '.d/simplified.h5'); d = h5py.File(base + '.d/defects.h5')
full = m['tetra/cells'][:]; fo = m['tetra/brick_offset'][:]; fc = m['tetra/brick_count'][:]
simp = s['simplified/cells'][:]; so = s['simplified/brick_offset'][:]; sc = s['simplified/brick_count'][:]
ch = s['simplified'].attrs['channel'].decode()
if ch == 'defects':
    v = [d['defects/' + k][:] for k in ('positional_norm', 'extra_norm', 'vacancy_norm')]
    inside = np.all([(x >= lo) & (x <= hi) for x in v], axis=0)
else:
    x = d['defects/scalar'][:]; inside = (x >= lo) & (x <= hi)
n = len(inside)
frozen = np.zeros(n, bool); surf = np.zeros(n, bool)
tri = m['surface/triangles'][:]; surf[tri.ravel()] = True
for b in range(len(fo)):
    t = full[fo[b]:fo[b] + fc[b]]
    f = np.concatenate([np.sort(t[:, [i for i in range(4) if i != k]], axis=1) for k in range(4)])
    u, cnt = np.unique(f, axis=0, return_counts=True)
    frozen[u[cnt == 1].ravel()] = True
brickface = frozen & ~surf
def cats(t):
    out = ~inside[t].all(axis=1)
    sf = ~out & surf[t].any(axis=1)
    bf = ~out & ~sf & brickface[t].any(axis=1)
    rest = ~out & ~sf & ~bf
    return out.sum(), sf.sum(), bf.sum(), rest.sum()
print(f"{base}: channel {ch} flat [{lo}, {hi}]: atoms {n}, outside {int((~inside).sum())} ({100*(~inside).mean():.1f} %), surface {int(surf.sum())}, brick-face {int(brickface.sum())}")
for name, t in (('full', full), ('simplified', simp)):
    o, sf, bf, r = cats(t)
    print(f"  {name}: {len(t)} tets; with an atom outside {o}; else touching the surface {sf}; else a brick face {bf}; else interior {r}  (of full: {100*o/len(full):.1f} / {100*sf/len(full):.1f} / {100*bf/len(full):.1f} / {100*r/len(full):.1f} %)")
