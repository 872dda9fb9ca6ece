"""A seeded generator of the meshes users have: broken, odd and huge.

Each case is ``(name, vertices, faces)`` (numpy arrays, metres unless the
case is about units), written to a file by :func:`write` in a format that
keeps the defect (STL keeps per-face vertices and NaN; PLY keeps unreferenced
vertices). :func:`cases` gives the named cases of the issue (each once, with
seeded variation); :func:`random_cases` composes defects at random for the
slow suite.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh


def _box(rng, size=None):
    size = rng.uniform(0.03, 0.08, 3) if size is None else np.asarray(size, float)
    m = trimesh.creation.box(size)
    return np.asarray(m.vertices, float), np.asarray(m.faces, int)


def _cylinder(rng, sections=48):
    m = trimesh.creation.cylinder(radius=rng.uniform(0.02, 0.035), height=rng.uniform(0.08, 0.12), sections=sections)
    return np.asarray(m.vertices, float), np.asarray(m.faces, int)


def _sphere(rng, subdivisions=3):
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=rng.uniform(0.025, 0.04))
    return np.asarray(m.vertices, float), np.asarray(m.faces, int)


def _join(*parts):
    vs, fs, off = [], [], 0
    for v, f in parts:
        vs.append(v)
        fs.append(f + off)
        off += len(v)
    return np.vstack(vs), np.vstack(fs)


def _degenerate(v, f, rng, k=6):
    """k zero-area faces: repeated vertices and collinear slivers."""
    extra = []
    for _ in range(k):
        a, b = rng.integers(0, len(v), 2)
        extra.append([a, a, b])
    m = len(v)
    p, q = v[rng.integers(0, len(v))], v[rng.integers(0, len(v))]
    v = np.vstack([v, p, 0.5 * (p + q), q])
    extra.append([m, m + 1, m + 2])  # a collinear sliver of distinct vertices
    return v, np.vstack([f, np.array(extra)])


def can_like(rng):
    """Two open shells with degenerate faces (the issue's can): a tube
    without caps and a cap disc floating inside its top, slivers added."""
    r, h, n = 0.033, 0.12, 60
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.c_[r * np.cos(th), r * np.sin(th)]
    v = np.vstack([np.c_[ring, np.full(n, -h / 2)], np.c_[ring, np.full(n, h / 2)]])
    f = []
    for i in range(n):
        j = (i + 1) % n
        f += [[i, j, n + j], [i, n + j, n + i]]
    tube = (v, np.array(f))
    cap_v = np.vstack([[0, 0, h / 2 - 0.004], np.c_[0.97 * ring, np.full(n, h / 2 - 0.004)]])
    cap_f = np.array([[0, 1 + i, 1 + (i + 1) % n] for i in range(n)])
    return _degenerate(*_join(tube, (cap_v, cap_f)), rng, k=10)


def cases(seed: int = 0) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """The named defects, each once (seeded sizes and choices)."""
    rng = np.random.default_rng(seed)
    out = []
    v, f = _box(rng)
    out.append(("clean_box", v, f))
    out.append(("degenerate_faces", *_degenerate(*_cylinder(rng), rng)))
    v, f = _sphere(rng, 2)
    out.append(("duplicate_vertices", v[f].reshape(-1, 3), np.arange(3 * len(f)).reshape(-1, 3)))
    v, f = _box(rng)
    out.append(("unreferenced_vertices", np.vstack([v, rng.uniform(-0.01, 0.01, (5, 3))]), f))
    v, f = _cylinder(rng)
    flip = rng.random(len(f)) < 0.3
    f = f.copy()
    f[flip] = f[flip][:, ::-1]
    out.append(("flipped_faces", v, f))
    v, f = _box(rng)
    out.append(("open_shell", v, f[rng.permutation(len(f))[:-2]]))
    out.append(("can_like_two_open_shells", *can_like(rng)))
    a, b = _box(rng, (0.04, 0.04, 0.04)), _box(rng, (0.03, 0.03, 0.03))
    out.append(("disjoint_shells", *_join(a, (b[0] + [0.09, 0, 0], b[1]))))
    out.append(("overlapping_shells", *_join(_box(rng, (0.06, 0.03, 0.03)), _box(rng, (0.03, 0.06, 0.03)))))
    v, f = _box(rng)
    e = f[0][:2]  # a fin: a third face on an edge of the box
    out.append(("non_manifold_edge", np.vstack([v, v[e].mean(axis=0) + [0, 0, 0.03]]),
                np.vstack([f, [[e[0], e[1], len(v)]]])))
    v, f = _box(rng)
    v = v.copy()
    v[rng.integers(0, len(v))] = np.nan
    out.append(("nan_vertex", v, f))
    v, f = _box(rng)
    v = v.copy()
    v[rng.integers(0, len(v))] = np.inf
    out.append(("inf_vertex", v, f))
    out.append(("single_triangle", np.array([[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0]], float), np.array([[0, 1, 2]])))
    out.append(("flat_square", np.array([[0, 0, 0], [0.06, 0, 0], [0.06, 0.06, 0], [0, 0.06, 0]], float),
                np.array([[0, 1, 2], [0, 2, 3]])))
    v, f = _box(rng)
    out.append(("millimetres", 1000.0 * v, f))
    v, f = _box(rng, (0.003, 0.002, 0.004))
    out.append(("tiny", v, f))
    v, f = _sphere(rng, 3)
    out.append(("noisy_scan", v + rng.normal(0, 0.0005, v.shape), f))
    v, f = _box(rng)
    out.append(("double_sided", *_join((v, f), (v, f[:, ::-1]))))
    return out


def random_cases(seed: int, count: int) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """``count`` random compositions of defects on random primitives."""
    rng = np.random.default_rng(seed)
    base = [_box, _cylinder, _sphere]
    out = []
    for k in range(count):
        v, f = base[int(rng.integers(0, 3))](rng)
        tags = []
        if rng.random() < 0.5:
            v, f = _degenerate(v, f, rng, int(rng.integers(1, 12)))
            tags.append("degenerate")
        if rng.random() < 0.3:
            f = f[rng.permutation(len(f))[: max(1, len(f) - int(rng.integers(1, 6)))]]
            tags.append("open")
        if rng.random() < 0.3:
            flip = rng.random(len(f)) < rng.uniform(0.05, 0.6)
            f = f.copy()
            f[flip] = f[flip][:, ::-1]
            tags.append("flipped")
        if rng.random() < 0.3:
            w, g = base[int(rng.integers(0, 3))](rng)
            v, f = _join((v, f), (w + rng.uniform(-0.05, 0.05, 3), g))
            tags.append("two_shells")
        if rng.random() < 0.2:
            v = np.vstack([v, rng.uniform(-0.02, 0.02, (int(rng.integers(1, 9)), 3))])
            tags.append("unreferenced")
        if rng.random() < 0.1:
            v = v.copy()
            v[rng.integers(0, len(v))] = rng.choice([np.nan, np.inf, -np.inf])
            tags.append("nonfinite")
        if rng.random() < 0.1:
            v = v * rng.choice([1000.0, 0.05])
            tags.append("units")
        if rng.random() < 0.2:
            v = v + rng.normal(0, 0.0005, v.shape)
            tags.append("noise")
        out.append((f"random{k:03d}_{'_'.join(tags) or 'clean'}", v, f))
    return out


def write(directory: Path, name: str, vertices: np.ndarray, faces: np.ndarray) -> Path:
    """The case as a file that keeps its defect: ASCII PLY (vertices kept as
    they are, unreferenced and NaN ones included)."""
    path = Path(directory) / f"{name}.ply"
    lines = ["ply", "format ascii 1.0", f"element vertex {len(vertices)}", "property float x", "property float y",
             "property float z", f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    lines += [" ".join(repr(float(c)) for c in p) for p in vertices]
    lines += ["3 " + " ".join(str(int(i)) for i in t) for t in faces]
    path.write_text("\n".join(lines) + "\n")
    return path
