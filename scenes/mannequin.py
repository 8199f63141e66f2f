"""Writes mannequin.obj: a low-poly dress-form bust (torso, shoulders, neck, head) for the
`drape` scene. The surface is star-shaped about a point in the chest: each vertex of a
subdivided icosahedron is pushed out along its direction to the last point inside a smooth
union of ellipsoids. Closed, outward-oriented, 642 vertices and 1280 triangles; the base
is 2 cm above the ground plane y = 0.  Run: python3 scenes/mannequin.py > scenes/mannequin.obj"""
import math

def icosphere(levels):
    t = (1 + 5 ** 0.5) / 2
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t),
         (0, -1, -t), (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    v = [tuple(c / math.sqrt(sum(x * x for x in p)) for c in p) for p in v]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
         (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
         (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    for _ in range(levels):
        mid = {}
        def m(a, b):
            k = (min(a, b), max(a, b))
            if k not in mid:
                p = [(v[a][i] + v[b][i]) / 2 for i in range(3)]
                n = math.sqrt(sum(x * x for x in p))
                v.append(tuple(x / n for x in p))
                mid[k] = len(v) - 1
            return mid[k]
        g = []
        for a, b, c in f:
            ab, bc, ca = m(a, b), m(b, c), m(c, a)
            g += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        f = g
    return v, f

# (centre, semi-axes) of the parts, m
PARTS = [
    ((0.0, 0.42, 0.0), (0.16, 0.40, 0.11)),   # torso
    ((0.0, 0.74, 0.0), (0.24, 0.07, 0.10)),   # shoulders
    ((0.0, 0.86, 0.0), (0.05, 0.10, 0.05)),   # neck
    ((0.0, 1.00, 0.01), (0.085, 0.11, 0.095)),  # head
]

def inside(p):
    """Smooth union (soft minimum, blend 0.03) of the ellipsoids' approximate distances."""
    ds = []
    for c, r in PARTS:
        q = [(p[i] - c[i]) / r[i] for i in range(3)]
        k = math.sqrt(sum(x * x for x in q))
        ds.append((k - 1) * min(r))
    b = 0.03
    return -b * math.log(sum(math.exp(-d / b) for d in ds)) < 0

CENTRE = (0.0, 0.55, 0.0)
v, f = icosphere(3)
out = []
for u in v:
    t, step = 0.0, 0.002
    last = 0.0
    while t < 1.5:
        t += step
        p = [CENTRE[i] + t * u[i] for i in range(3)]
        if inside(p):
            last = t
    p = [CENTRE[i] + last * u[i] for i in range(3)]
    out.append(p)
print("# mannequin.obj: written by scenes/mannequin.py (dress-form bust, closed, 1280 triangles)")
for p in out:
    print("v %.5f %.5f %.5f" % tuple(p))
for a, b, c in f:
    print("f %d %d %d" % (a + 1, b + 1, c + 1))
