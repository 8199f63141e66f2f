"""Writes tablecloth.obj: a round cloth of radius 0.5 m in the plane y = 0, for the
`tablecloth` scene. Rings k = 0..12 of 6k vertices at radius k/24 m, each ring stitched to
the next by angle, so triangles are near-equilateral everywhere (a hexagonal disc rounded
out): 469 vertices, 864 triangles, every one counter-clockwise seen from +y. Texture
coordinates map the disc onto the unit square (u = x + 1/2, v = z + 1/2: 1 m per unit).
Run: python3 scenes/tablecloth.py > scenes/tablecloth.obj"""
import math

RINGS, RADIUS = 12, 0.5

rings = [[(0.0, 0.0)]]
for k in range(1, RINGS + 1):
    r = RADIUS * k / RINGS
    rings.append([(2 * math.pi * j / (6 * k), r) for j in range(6 * k)])
index, points = [], []
for ring in rings:
    index.append([])
    for angle, r in ring:
        index[-1].append(len(points))
        points.append((r * math.cos(angle), 0.0, r * math.sin(angle)))

def oriented(a, b, c):
    # normal (b - a) x (c - a), y component; flip to face +y
    ax, _, az = points[a]
    bx, _, bz = points[b]
    cx, _, cz = points[c]
    ny = (bz - az) * (cx - ax) - (bx - ax) * (cz - az)
    return (a, b, c) if ny > 0 else (a, c, b)

faces = []
for k in range(1, RINGS + 1):
    inner, outer = rings[k - 1], rings[k]
    if k == 1:
        for j in range(6):
            faces.append(oriented(index[0][0], index[1][j], index[1][(j + 1) % 6]))
        continue
    # Walk both rings by angle, always advancing the one whose next vertex comes first.
    i = j = 0
    n1, n2 = len(inner), len(outer)
    while i < n1 or j < n2:
        next_inner = 2 * math.pi * (i + 1) / n1
        next_outer = 2 * math.pi * (j + 1) / n2
        a, b = index[k - 1][i % n1], index[k][j % n2]
        if j < n2 and (i >= n1 or next_outer <= next_inner):
            faces.append(oriented(a, b, index[k][(j + 1) % n2]))
            j += 1
        else:
            faces.append(oriented(a, b, index[k - 1][(i + 1) % n1]))
            i += 1

print("# tablecloth.obj: written by tablecloth.py (a disc of radius 0.5 m, 1 m per UV unit)")
print("o tablecloth")
for x, y, z in points:
    print(f"v {x:.9f} {y:.9f} {z:.9f}")
for x, _, z in points:
    print(f"vt {x + 0.5:.9f} {z + 0.5:.9f}")
for a, b, c in faces:
    print(f"f {a + 1}/{a + 1} {b + 1}/{b + 1} {c + 1}/{c + 1}")
