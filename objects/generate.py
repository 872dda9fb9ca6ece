#!/usr/bin/env python3
"""Regenerate the bundled object library of handplanner.

Every object is built from trimesh primitives (box, icosphere, cylinder,
torus, surfaces of revolution) and, where parts must be joined or cut,
boolean operations through manifold3d.  Each object is written next to this
script as a binary STL (metres) plus a TOML metadata file holding its
name, mass or density, friction coefficient, how it was generated, the
generation parameters and the analytic volume where it is known.

Run from anywhere::

    python objects/generate.py            # rewrite every object
    python objects/generate.py mug torus  # only these

The output is deterministic: the same trimesh/manifold3d versions give
byte-identical files.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any, Callable

import numpy as np
import trimesh

HERE = Path(__file__).resolve().parent

# Facet counts: fine enough that polygonal volumes are within ~0.5 % of the
# smooth shape, coarse enough to keep every file well below 5k faces.
SECTIONS = 64


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------
def pappus_volume(profile: np.ndarray) -> float:
    """Volume (m^3) of the smooth solid swept by a closed (r, z) polygon about z.

    Green's theorem on the profile: V = 2 pi * integral of r dA, integrated
    exactly for straight segments.
    """
    p = np.asarray(profile, dtype=float)
    r0, z0 = p[:, 0], p[:, 1]
    r1, z1 = np.roll(r0, -1), np.roll(z0, -1)
    return float(abs(np.pi / 3.0 * np.sum((z1 - z0) * (r0 * r0 + r0 * r1 + r1 * r1))))


def arc(center: tuple[float, float], radius: float, a0: float, a1: float, n: int) -> list[list[float]]:
    """Points (r, z) on a circular arc from angle a0 to a1 (degrees), ends included."""
    a = np.radians(np.linspace(a0, a1, n))
    return [[center[0] + radius * math.cos(t), center[1] + radius * math.sin(t)] for t in a]


def _check_simple(p: np.ndarray) -> None:
    """Raise if the closed (r, z) polygon crosses itself (a self-intersecting solid)."""
    n = len(p)
    seg = [(p[i], p[(i + 1) % n]) for i in range(n)]

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    for i in range(n):
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue
            a, b = seg[i]
            c, d = seg[j]
            if (cross(a, b, c) * cross(a, b, d) < 0) and (cross(c, d, a) * cross(c, d, b) < 0):
                raise ValueError(f"profile segments {i} and {j} cross")
    if np.any(p[:, 0] < 0):
        raise ValueError("profile has negative radii")


def revolve(profile: list[list[float]], sections: int = SECTIONS) -> trimesh.Trimesh:
    """Closed solid of revolution of an (r, z) profile that starts and ends on the axis."""
    prof = np.asarray(profile, dtype=float)
    if not (prof[0, 0] == 0.0 and prof[-1, 0] == 0.0):
        raise ValueError("profile must start and end on the axis (r = 0)")
    # revolve() closes the profile through the axis; avoid duplicate
    # consecutive points which would create degenerate faces.
    keep = np.ones(len(prof), dtype=bool)
    keep[1:] = np.any(np.diff(prof, axis=0) != 0.0, axis=1)
    prof = prof[keep]
    _check_simple(prof)
    mesh = trimesh.creation.revolve(prof, sections=sections)
    return finish(mesh)


def finish(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Merge, clean and orient a generated mesh so that normals point outward."""
    mesh = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    trimesh.repair.fix_normals(mesh)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def union(*meshes: trimesh.Trimesh) -> trimesh.Trimesh:
    return finish(trimesh.boolean.union(list(meshes), engine="manifold"))


def intersection(*meshes: trimesh.Trimesh) -> trimesh.Trimesh:
    return finish(trimesh.boolean.intersection(list(meshes), engine="manifold"))


def box_mesh(extents: list[float], max_edge: float = 0.01) -> trimesh.Trimesh:
    """Box centred at the origin, subdivided to near-uniform triangles.

    Subdividing keeps the geometry exact but gives contact samplers and
    viewers triangles of a sensible size instead of 12 slivers.
    """
    b = trimesh.creation.box(extents=extents)
    v, f = trimesh.remesh.subdivide_to_size(b.vertices, b.faces, max_edge=max_edge)
    return finish(trimesh.Trimesh(v, f))


# --------------------------------------------------------------------------
# objects: each returns (mesh, metadata); metadata "shape" holds the
# generation parameters from which tests recompute analytic volumes.
# --------------------------------------------------------------------------
def make_cube() -> tuple[trimesh.Trimesh, dict[str, Any]]:
    a = 0.06
    return box_mesh([a, a, a]), dict(
        description="the cube of Borst et al.'s experiments, 6 cm, wood",
        density=600.0, mu=0.5,
        source="trimesh.creation.box, subdivided to 1 cm edges",
        volume=a**3, shape={"kind": "box", "extents": [a, a, a]})


def make_box() -> tuple[trimesh.Trimesh, dict[str, Any]]:
    e = [0.04, 0.03, 0.06]
    return box_mesh(e), dict(
        description="compact box 4 x 3 x 6 cm; same cross-section as 'bar'",
        density=400.0, mu=0.5,
        source="trimesh.creation.box, subdivided to 1 cm edges",
        volume=float(np.prod(e)), shape={"kind": "box", "extents": e})


def make_bar() -> tuple[trimesh.Trimesh, dict[str, Any]]:
    e = [0.04, 0.03, 0.24]
    return box_mesh(e), dict(
        description="long bar 4 x 3 x 24 cm; same cross-section as 'box'",
        density=400.0, mu=0.5,
        source="trimesh.creation.box, subdivided to 1 cm edges",
        volume=float(np.prod(e)), shape={"kind": "box", "extents": e})


def make_sphere() -> tuple[trimesh.Trimesh, dict[str, Any]]:
    r = 0.035
    return finish(trimesh.creation.icosphere(subdivisions=4, radius=r)), dict(
        description="ball of radius 3.5 cm",
        density=500.0, mu=0.5,
        source="trimesh.creation.icosphere(subdivisions=4)",
        volume=4.0 / 3.0 * math.pi * r**3, shape={"kind": "sphere", "radius": r})


def make_cylinder() -> tuple[trimesh.Trimesh, dict[str, Any]]:
    r, h = 0.03, 0.12
    return finish(trimesh.creation.cylinder(radius=r, height=h, sections=SECTIONS)), dict(
        description="cylinder r = 3 cm, h = 12 cm, axis z, centred at the origin",
        density=500.0, mu=0.5,
        source=f"trimesh.creation.cylinder(sections={SECTIONS})",
        volume=math.pi * r * r * h, shape={"kind": "cylinder", "radius": r, "height": h})


def make_torus() -> tuple[trimesh.Trimesh, dict[str, Any]]:
    R, r = 0.05, 0.015
    mesh = trimesh.creation.torus(major_radius=R, minor_radius=r, major_sections=SECTIONS, minor_sections=32)
    return finish(mesh), dict(
        description="ring torus R = 5 cm, r = 1.5 cm in the xy plane",
        density=500.0, mu=0.5,
        source=f"trimesh.creation.torus(major_sections={SECTIONS}, minor_sections=32)",
        volume=2.0 * math.pi**2 * R * r * r,
        shape={"kind": "torus", "major_radius": R, "minor_radius": r})


def revolved(profile: list[list[float]], **meta: Any) -> tuple[trimesh.Trimesh, dict[str, Any]]:
    meta.setdefault("source", f"trimesh.creation.revolve of the (r, z) profile, {SECTIONS} sections")
    meta["volume"] = pappus_volume(np.asarray(profile))
    meta["shape"] = {"kind": "revolve", "sections": SECTIONS, "profile": profile}
    return revolve(profile), meta


def champagne_profile() -> list[list[float]]:
    """Coupe: wide shallow bowl (r 5.5 cm, 4 cm deep) on a thin stem and a foot."""
    foot_r, foot_t = 0.035, 0.004
    stem_r, stem_top = 0.004, 0.095
    t = 0.002  # glass wall
    bowl_r, bowl_d = 0.055, 0.04
    rim_z = stem_top + bowl_d
    p: list[list[float]] = [[0.0, 0.0], [foot_r, 0.0], [foot_r, foot_t * 0.5], [0.012, foot_t + 0.004],
                            [stem_r, foot_t + 0.012], [stem_r, stem_top - 0.006]]
    # outer bowl: a quarter-ellipse from the stem up to the rim
    a = np.radians(np.linspace(-80.0, 0.0, 10))
    p += [[bowl_r * math.cos(x), rim_z + bowl_d * math.sin(x)] for x in a]
    # inner bowl back down to the axis, wall thickness t
    a = np.radians(np.linspace(0.0, -90.0, 10))
    p += [[(bowl_r - t) * math.cos(x), rim_z + (bowl_d - t) * math.sin(x)] for x in a]
    p[-1][0] = 0.0
    return [[round(r, 6), round(z, 6)] for r, z in p]


def make_champagne_glass() -> tuple[trimesh.Trimesh, dict[str, Any]]:
    return revolved(
        champagne_profile(),
        description="champagne coupe of Borst et al. (Figs. 8-9): wide shallow bowl "
                    "(r 5.5 cm, 4 cm deep) on a thin 8 mm stem and a 7 cm foot; 13.5 cm tall",
        mass=0.18, mu=0.4)


def wine_profile() -> list[list[float]]:
    """Tulip wine glass: deep bowl (max r 4.2 cm, rim r 3.4 cm), 7 cm stem, foot."""
    foot_r, foot_t = 0.036, 0.004
    stem_r, stem_top = 0.0035, 0.085
    t = 0.002
    p: list[list[float]] = [[0.0, 0.0], [foot_r, 0.0], [foot_r, foot_t * 0.5], [0.010, foot_t + 0.004],
                            [stem_r, foot_t + 0.012], [stem_r, stem_top - 0.004]]
    # outer bowl: a quarter ellipse out to the widest radius, then a
    # quadratic taper in to the rim (the tulip shape)
    h, rmax, rim = 0.1, 0.042, 0.034
    outer = []
    for x in np.linspace(0.08, 1.0, 16):
        if x <= 0.45:
            r = rmax * math.sqrt(1.0 - ((0.45 - x) / 0.45) ** 2)
        else:
            r = rmax - (rmax - rim) * ((x - 0.45) / 0.55) ** 2
        outer.append([max(r, stem_r), stem_top + h * x])
    p += outer
    inner = [[r - t, z] for r, z in outer[::-1] if r - t > 0.004]
    # inner bowl bottom, just above the stem
    p += inner + [[0.0, inner[-1][1] - 0.004]]
    return [[round(r, 6), round(z, 6)] for r, z in p]


def make_wine_glass() -> tuple[trimesh.Trimesh, dict[str, Any]]:
    return revolved(
        wine_profile(),
        description="tulip wine glass: deep bowl (max r 4.2 cm), 7 mm stem, 7.2 cm foot; 18.5 cm tall",
        mass=0.16, mu=0.4)


def bottle_profile() -> list[list[float]]:
    """Closed (capped, filled) bottle: body r 3.5 cm to 15 cm, shoulder, neck r 1.3 cm."""
    R, body = 0.035, 0.15
    neck_r, neck_top = 0.013, 0.225
    p: list[list[float]] = [[0.0, 0.0], [R - 0.004, 0.0]]
    p += arc((R - 0.004, 0.004), 0.004, -90.0, 0.0, 4)[1:]
    p += [[R, body]]
    # shoulder: cosine blend from the body radius to the neck radius
    s = np.linspace(0.0, 1.0, 10)[1:]
    p += [[neck_r + (R - neck_r) * 0.5 * (1 + math.cos(math.pi * x)), body + 0.045 * x] for x in s]
    p += [[neck_r, neck_top - 0.012], [neck_r + 0.0015, neck_top - 0.012], [neck_r + 0.0015, neck_top],
          [0.0, neck_top]]
    return [[round(r, 6), round(z, 6)] for r, z in p]


def make_bottle() -> tuple[trimesh.Trimesh, dict[str, Any]]:
    return revolved(
        bottle_profile(),
        description="capped full bottle (modelled solid): body r 3.5 cm, neck r 1.3 cm, 22.5 cm tall",
        mass=0.75, mu=0.35)


def bowl_profile() -> list[list[float]]:
    """Open bowl: spherical-cap shell r 7.5 cm, 6 cm deep, 4 mm wall, on a foot ring."""
    R, t = 0.075, 0.004
    depth = 0.06
    # outer sphere centre above the bowl so that the cap is 'depth' deep
    zc = R  # centre height; bottom of sphere at z=0
    a_rim = math.degrees(math.asin((depth - R) / R))  # angle of the rim on the outer sphere
    foot_r = 0.035
    zf = zc - math.sqrt(R * R - foot_r * foot_r)  # outer surface height at the foot radius
    p: list[list[float]] = [[0.0, zf - 0.006 + 0.0], [foot_r, zf - 0.006], [foot_r, zf]]
    a0 = math.degrees(math.atan2(zf - zc, foot_r))
    p += arc((0.0, zc), R, a0, a_rim, 12)[1:]
    rim_out = p[-1]
    # rim, then inner sphere (radius R - t) back to the axis
    a_in = math.degrees(math.asin((rim_out[1] - zc) / (R - t)))
    p += arc((0.0, zc), R - t, a_in, -90.0, 14)
    p[-1][0] = 0.0
    return [[round(r, 6), round(z, 6)] for r, z in p]


def make_bowl() -> tuple[trimesh.Trimesh, dict[str, Any]]:
    return revolved(
        bowl_profile(),
        description="open bowl: 14.7 cm across, 5.7 cm tall, 4 mm ceramic wall, on a foot ring",
        mass=0.3, mu=0.5)


def make_screwdriver() -> tuple[trimesh.Trimesh, dict[str, Any]]:
    """Handle (r 1.5 cm, 10 cm) + ferrule + shaft (r 3 mm, 10 cm) + tapered tip."""
    hr, hl = 0.015, 0.10
    sr, sl = 0.003, 0.10
    p: list[list[float]] = [[0.0, 0.0]]
    p += arc((hr - 0.005, 0.005), 0.005, -90.0, 0.0, 5)[:]  # rounded butt
    p += [[hr, hl - 0.015]]
    p += [[0.011, hl - 0.002], [0.007, hl], [0.0045, hl + 0.006], [sr, hl + 0.012]]  # ferrule
    p += [[sr, hl + sl - 0.008], [0.0012, hl + sl], [0.0, hl + sl]]
    p = [[round(r, 6), round(z, 6)] for r, z in p]
    return revolved(
        p,
        description="screwdriver: the long thin object of the paper's conclusion; "
                    "handle r 1.5 cm x 10 cm, shaft r 3 mm x 10 cm, 20 cm long along z",
        mass=0.09, mu=0.6)


def make_mug() -> tuple[trimesh.Trimesh, dict[str, Any]]:
    """Cup (r 4 cm, 9.5 cm tall, 4 mm wall, open top) with a D handle unioned on."""
    R, H, t, tb = 0.04, 0.095, 0.004, 0.006
    cup = [[0.0, 0.0], [R - 0.003, 0.0]]
    cup += arc((R - 0.003, 0.003), 0.003, -90.0, 0.0, 4)[1:]
    cup += [[R, H], [R - t, H], [R - t, tb], [0.0, tb]]
    cup = [[round(r, 6), round(z, 6)] for r, z in cup]
    body = revolve(cup)
    # handle: a torus in the xz plane, cut to the part outside the cup
    # wall (so that it does not poke into the cavity), then unioned.
    Rh, rh = 0.028, 0.0065
    handle = trimesh.creation.torus(Rh, rh, major_sections=48, minor_sections=16)
    handle.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))
    handle.apply_translation([R + 0.004, 0.0, H / 2])
    keep = trimesh.creation.box(extents=[0.1, 0.1, 0.2])
    keep.apply_translation([R - t / 2 + 0.05, 0.0, H / 2])
    handle = intersection(finish(handle), keep)
    mesh = union(body, handle)
    return mesh, dict(
        description="mug with a handle (not convex): cup r 4 cm, 9.5 cm tall, open top, "
                    "handle along +x",
        mass=0.32, mu=0.5,
        source="trimesh.creation.revolve cup profile + torus handle cut by a box, "
               "boolean intersection/union through manifold3d",
        shape={"kind": "mug", "cup_profile": cup, "handle_major_radius": Rh,
               "handle_minor_radius": rh})


OBJECTS: dict[str, Callable[[], tuple[trimesh.Trimesh, dict[str, Any]]]] = {
    "cube": make_cube,
    "box": make_box,
    "bar": make_bar,
    "sphere": make_sphere,
    "cylinder": make_cylinder,
    "torus": make_torus,
    "champagne_glass": make_champagne_glass,
    "wine_glass": make_wine_glass,
    "bottle": make_bottle,
    "bowl": make_bowl,
    "mug": make_mug,
    "screwdriver": make_screwdriver,
}


# --------------------------------------------------------------------------
# output
# --------------------------------------------------------------------------
def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v)} to TOML")


def to_toml(meta: dict[str, Any]) -> str:
    lines = []
    tables = {k: v for k, v in meta.items() if isinstance(v, dict)}
    for k, v in meta.items():
        if not isinstance(v, dict):
            lines.append(f"{k} = {_toml_value(v)}")
    for name, table in tables.items():
        lines.append(f"\n[{name}]")
        for k, v in table.items():
            lines.append(f"{k} = {_toml_value(v)}")
    return "\n".join(lines) + "\n"


def write(name: str) -> trimesh.Trimesh:
    mesh, meta = OBJECTS[name]()
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0, name
    assert mesh.body_count == 1, f"{name}: {mesh.body_count} bodies"
    ext = mesh.extents
    assert 0.04 <= ext.max() <= 0.25, f"{name}: extents {ext}"
    file = f"{name}.stl"
    mesh.export(HERE / file)
    header = {
        "name": name,
        "file": file,
        "units": "m",
        "description": meta.pop("description"),
    }
    for key in ("mass", "density"):
        if key in meta:
            header[key] = meta.pop(key)
    header["mu"] = meta.pop("mu")
    header["source"] = "objects/generate.py: " + meta.pop("source")
    if "volume" in meta:
        header["volume"] = meta.pop("volume")
    header["mesh_volume"] = float(mesh.volume)
    header["faces"] = int(len(mesh.faces))
    header["extents"] = [round(float(x), 6) for x in ext]
    header.update(meta)
    (HERE / f"{name}.toml").write_text(
        "# generated by objects/generate.py; units: metres, kilograms\n" + to_toml(header))
    return mesh


def main(argv: list[str]) -> int:
    names = argv or list(OBJECTS)
    for name in names:
        if name not in OBJECTS:
            print(f"unknown object {name!r}; known: {', '.join(OBJECTS)}", file=sys.stderr)
            return 2
        mesh = write(name)
        print(f"{name:16s} faces {len(mesh.faces):5d}  extents {np.round(mesh.extents * 100, 1)} cm  "
              f"volume {mesh.volume * 1e6:8.2f} cm^3")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
