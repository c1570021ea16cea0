#!/usr/bin/python3
"""Count the bumps of a valve mesh's leaflets that face the aorta (docs/fea.md, "Wavy leaflets").

For every node of a leaflet's ventricular face (the first four nodes of its hexes, one element
through the thickness), fit a plane to the face's nodes within RADIUS mm (at least 6) and take
the node's offset from it along the normal that points through the leaflet towards its aortic
face. A node more than THRESHOLD mm out towards the aorta sits on a bump whose convex side the
aortic pressure loads. Prints per mesh the count over the three leaflets and the largest offset.

usage: scripts/leaflet_bumps.py MESH.inp... [--radius 3] [--threshold 0.05]
(meshes with the template's element sets leaflet1..leaflet3, as valve template and valve
predict write them; needs numpy: /usr/bin/python3 with python3-numpy)
"""
import sys
import numpy as np


def read_inp(path):
    nodes, elems, elsets, mode, name = {}, {}, {}, None, None
    with open(path) as f:
        for line in f:
            if line.startswith('**'):
                continue
            if line.startswith('*'):
                u = line.upper()
                mode = 'n' if u.startswith('*NODE') and 'PRINT' not in u and 'FILE' not in u else \
                       'e' if u.startswith('*ELEMENT') else 's' if u.startswith('*ELSET') else None
                if mode == 's':
                    name = line.split('=')[-1].strip()
                    elsets[name] = []
                continue
            t = [x for x in line.split(',') if x.strip()]
            if mode == 'n' and t:
                nodes[int(t[0])] = np.array([float(x) for x in t[1:4]])
            elif mode == 'e' and t:
                elems[int(t[0])] = [int(x) for x in t[1:9]]
            elif mode == 's':
                elsets[name] += [int(x) for x in t]
    return nodes, elems, elsets


def leaflet_offsets(nodes, hexes, radius):
    bottom = {n for c in hexes for n in c[:4]} - {n for c in hexes for n in c[4:]}
    through = {}
    for c in hexes:
        for i in range(4):
            through.setdefault(c[i], []).append(nodes[c[i + 4]] - nodes[c[i]])
    ids = np.array(sorted(bottom))
    pts = np.array([nodes[n] for n in ids])
    out = []
    for k, n in enumerate(ids):
        d = np.linalg.norm(pts - pts[k], axis=1)
        near = (d < radius) & (d > 0)
        if near.sum() < 6:
            continue
        q = pts[near]
        centre = q.mean(0)
        normal = np.linalg.svd(q - centre)[2][2]
        if normal @ np.mean(through[n], axis=0) < 0:
            normal = -normal
        out.append((pts[k] - centre) @ normal)
    return np.array(out)


def main(argv):
    radius, threshold, paths = 3.0, 0.05, []
    i = 0
    while i < len(argv):
        if argv[i] == '--radius':
            radius = float(argv[i + 1]); i += 2
        elif argv[i] == '--threshold':
            threshold = float(argv[i + 1]); i += 2
        else:
            paths.append(argv[i]); i += 1
    if not paths:
        sys.exit(__doc__)
    for path in paths:
        nodes, elems, elsets = read_inp(path)
        count, worst = 0, 0.0
        for k in (1, 2, 3):
            if f'leaflet{k}' not in elsets:
                sys.exit(f'{path}: no element set leaflet{k}')
            off = leaflet_offsets(nodes, [elems[e] for e in elsets[f'leaflet{k}']], radius)
            count += int((off > threshold).sum())
            worst = max(worst, float(off.max()))
        print(f'{path}: {count} leaflet nodes on aorta-facing bumps > {threshold} mm, largest {worst:.3f} mm')


if __name__ == '__main__':
    main(sys.argv[1:])
