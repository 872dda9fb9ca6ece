"""Reading mesh files and the metadata beside them, with errors that name the file.

:func:`read_mesh` reads STL, OBJ, PLY, OFF and GLB through trimesh into
one unprocessed Trimesh (a scene's meshes merged; a truncated binary STL or
a text file refused early with its reason); :func:`read_metadata` the
TOML or JSON file beside a library mesh; :func:`union_of_shells` the exact
union (manifold3d) of a watertight mesh's overlapping closed shells.
:class:`handplanner.objects.GraspObject` validates and repairs what they
give.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from handplanner.errors import MeshError

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the tomli backport (a dependency there)
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = ["FORMATS", "MeshRepairWarning", "read_mesh", "read_metadata", "union_of_shells"]

#: Supported file suffixes and the trimesh file type each is read as.
FORMATS = {".stl": "stl", ".obj": "obj", ".ply": "ply", ".off": "off", ".glb": "glb"}
_META_SUFFIXES = (".toml", ".json")


class MeshRepairWarning(UserWarning):
    """A mesh could not be fully repaired and an approximation is used."""


# ---------------------------------------------------------------------------
# library
# ---------------------------------------------------------------------------


def read_metadata(mesh_path: Path) -> dict[str, Any]:
    """The TOML or JSON file next to a library mesh, or {} if there is none."""
    for suffix in _META_SUFFIXES:
        meta = mesh_path.with_suffix(suffix)
        if meta.is_file():
            try:
                if suffix == ".toml":
                    return tomllib.loads(meta.read_text(encoding="utf-8"))
                return json.loads(meta.read_text(encoding="utf-8"))
            except (ValueError, OSError, UnicodeDecodeError) as exc:
                raise MeshError(f"{meta}: cannot read the object metadata: {exc}") from None
    return {}


def read_mesh(path: Path) -> trimesh.Trimesh:
    """Read any supported file into one Trimesh (scenes are merged), unprocessed."""
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise MeshError(f"{path}: unknown mesh format {path.suffix!r}; supported: "
                        f"{', '.join(s.lstrip('.').upper() for s in FORMATS)}")
    if not path.is_file():
        raise MeshError(f"{path}: file not found")
    if path.stat().st_size == 0:
        raise MeshError(f"{path}: the file is empty")
    if suffix == ".stl":
        _check_binary_stl(path)
    try:
        # process=False: NaN vertices must be seen (trimesh would drop them
        # silently) and repairs are done and recorded by us.
        loaded = trimesh.load(str(path), file_type=FORMATS[suffix], force="mesh", process=False)
    except Exception as exc:  # noqa: BLE001 - any parser failure is the file's fault
        raise MeshError(f"{path}: cannot read it as {FORMATS[suffix].upper()} "
                        f"(truncated or not a mesh file?): {type(exc).__name__}: {exc}") from None
    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
        loaded = trimesh.util.concatenate(geoms) if geoms else trimesh.Trimesh()
    if not isinstance(loaded, trimesh.Trimesh):
        raise MeshError(f"{path}: contains no triangle mesh (got {type(loaded).__name__})")
    if len(loaded.faces) == 0:
        raise MeshError(f"{path}: no triangles could be read: the file is empty, truncated "
                        f"or not a {FORMATS[suffix].upper()} file")
    return loaded


def _check_binary_stl(path: Path) -> None:
    """Refuse a truncated binary STL or a text file early with a clear reason
    (trimesh would fall back to its ASCII parser and report something else)."""
    size = path.stat().st_size
    head = _peek(path)
    printable = all(32 <= b < 127 or b in (9, 10, 13) for b in head)
    if head[:5].lower() == b"solid" and (b"facet" in head.lower() or printable):
        return  # ASCII STL: left to the parser
    if printable:
        raise MeshError(f"{path}: not an STL file: it is text without the 'solid' header of "
                        f"an ASCII STL and too short or malformed for a binary one")
    if size < 84:
        raise MeshError(f"{path}: truncated binary STL: {size} bytes, less than its 84-byte header")
    count = int.from_bytes(head[80:84], "little")
    expected = 84 + 50 * count
    if size < expected:
        raise MeshError(f"{path}: truncated binary STL: the header announces {count} "
                        f"triangles ({expected} bytes) but the file has {size} bytes")


def _peek(path: Path, n: int = 1024) -> bytes:
    with open(path, "rb") as fh:
        return fh.read(n)


def union_of_shells(m: trimesh.Trimesh, where: str) -> tuple[trimesh.Trimesh, str] | None:
    """The union of a watertight mesh's shells when they overlap (with a
    repair note), else None.

    A mesh made of several closed shells (a CAD export, an asset built as a
    union of primitives but written shell by shell) encloses the points of
    winding number >= 1. Its faces that lie inside another shell are not on
    the object's surface, yet a closest-feature inside test takes them as
    such: a point inside shell A but outside shell B whose nearest face is a
    face of B inside A reads as outside, and its distance is to a face that
    nobody can touch. The union (manifold3d's exact boolean) keeps the outer
    surface only; shells of negative volume (cavities, wound inward) are
    subtracted from it. Shells that neither overlap nor touch give back the
    same volume and triangles, and the mesh is kept as it is.
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    n = len(m.faces)
    f = np.asarray(m.faces)
    nv = len(m.vertices)
    # shells: connected components of the vertex graph of the (watertight) mesh
    graph = sp.coo_matrix((np.ones(2 * n), (f[:, 0].repeat(2), f[:, 1:].ravel())), shape=(nv, nv))
    count, vertex_label = connected_components(graph, directed=False)
    label = vertex_label[f[:, 0]]
    if count < 2:
        return None
    import manifold3d

    vertices = np.asarray(m.vertices, dtype=np.float64)
    tri = vertices[f]
    signed = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0
    shell_volume = np.bincount(label, weights=signed, minlength=count)
    solids, cavities = [], []
    try:
        for k in range(count):
            shell = f[label == k]
            if shell_volume[k] < 0:
                shell = shell[:, ::-1]  # a cavity: its solid, subtracted below
            used, local = np.unique(shell, return_inverse=True)
            part = manifold3d.Manifold(manifold3d.Mesh64(np.ascontiguousarray(vertices[used]),
                                                         np.ascontiguousarray(local.reshape(-1, 3), np.uint64)))
            (cavities if shell_volume[k] < 0 else solids).append(part)
        union = manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add)
        if cavities:
            union = manifold3d.Manifold.batch_boolean([union, *cavities], manifold3d.OpType.Subtract)
        out = union.to_mesh64()
    except Exception as exc:  # noqa: BLE001 - manifold3d refuses a shell that is not an oriented 2-manifold
        warnings.warn(f"{where}: the mesh has {count} shells and their union could not be formed "
                      f"({type(exc).__name__}: {exc}); where shells overlap, inside tests and mass "
                      f"properties may be wrong", MeshRepairWarning, stacklevel=5)
        return None
    total = float(shell_volume.sum())
    volume = float(union.volume())
    if abs(volume - total) <= 1e-9 * abs(total) and union.num_tri() == n:
        return None  # disjoint shells: the same solid
    merged = trimesh.Trimesh(np.asarray(out.vert_properties[:, :3], dtype=np.float64),
                             np.asarray(out.tri_verts, dtype=np.int64), process=False)
    merged.merge_vertices()
    return merged, (f"merged {count} overlapping shells into their union (outer surface only; "
                    f"volume {total * 1e6:.4g} -> {volume * 1e6:.4g} cm^3)")
