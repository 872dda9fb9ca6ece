"""Object meshes for grasp planning: loading, validation, mass properties, queries.

:class:`GraspObject` wraps a :class:`trimesh.Trimesh` in the *object frame*
(the frame of the file, times ``scale``, in metres) and adds what grasp
planning needs:

- mass properties (``mass``, ``center_of_mass``, ``inertia``, principal
  axes, ``longest_axis``) as cached properties;
- coal collision geometry (``collision_geometry``, ``convex_hull_geometry``);
- batched, exact surface queries backed by a numba BVH
  (:mod:`handplanner._mesh_kernels`): ``closest_points``, ``contains``,
  ``ray_cast``, ``sample_surface``.

Loading accepts real users' meshes (STL, OBJ, PLY, OFF, GLB), repairs what can
be repaired safely (listed in ``.repairs``) and refuses the rest with a
:class:`~handplanner.errors.MeshError` naming the file and the problem.

Example::

    from handplanner import GraspObject
    mug = GraspObject.load("mug")                       # bundled library object
    part = GraspObject.load("part.stl", scale=0.001, mass=0.2, mu=0.6)
    closest, normals, sdist = mug.closest_points(points)   # points (n, 3) in m

Conventions: SI units; normals are the object's OUTWARD unit normals;
signed distances are negative inside the object.
"""

from __future__ import annotations

import os
import warnings
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from handplanner import _mesh_kernels as _k
from handplanner.contacts import DEFAULT_MU
from handplanner.errors import InputError, MeshError, as_number
from handplanner.mesh_io import FORMATS, MeshRepairWarning, read_mesh, read_metadata, union_of_shells

__all__ = [
    "GraspObject",
    "MeshRepairWarning",
    "library_objects",
    "objects_dir",
    "DEFAULT_DENSITY",
    "MAX_EXTENT",
    "MIN_EXTENT",
    "MAX_FACES",
    "SIMPLIFIED_FACES",
]

#: Density (kg/m^3) used when neither a mass nor a density is known: a
#: light wood or a filled plastic part; household objects lie in 100-2500.
DEFAULT_DENSITY = 500.0
#: Largest extent (m) accepted: beyond it a mesh is almost surely not in metres.
MAX_EXTENT = 1.0
#: Smallest largest-extent (m) accepted: below it a hand cannot grasp it and
#: the mesh is most likely in the wrong unit.
MIN_EXTENT = 0.005

#: A mesh of more faces (a raw scan) is simplified to SIMPLIFIED_FACES by
#: quadric decimation (fast-simplification) when it loads, with a warning:
#: the planner's distance queries and closing slow down with the face count
#: (a 1.3M-face scan unsimplified: 1.6 s per candidate, 12 x a 20k-face copy;
#: at 100k faces 8.6 x; simplified to 20k, 1.2 x after a 3.4 s load,
#: benchmarks/bench_large_mesh.py), and a fingertip a centimetre wide does
#: not feel the detail.
MAX_FACES = 100_000
SIMPLIFIED_FACES = 20_000

_DEGENERATE_RTOL = 1e-4


def objects_dir() -> Path:
    """Folder of the bundled object library.

    ``$HANDPLANNER_OBJECTS`` if set, else ``objects/`` in the repository root
    (the parent of the ``handplanner`` package folder).
    """
    env = os.environ.get("HANDPLANNER_OBJECTS")
    if env:
        return Path(env).expanduser().resolve()
    return Path(__file__).resolve().parent.parent / "objects"


def library_objects() -> list[str]:
    """Sorted names of the objects in :func:`objects_dir` (one per mesh file)."""
    folder = objects_dir()
    if not folder.is_dir():
        return []
    return sorted({p.stem for p in folder.iterdir() if p.suffix.lower() in FORMATS})


def _library_file(name: str) -> Path | None:
    folder = objects_dir()
    for suffix in FORMATS:
        for cand in (folder / f"{name}{suffix}", folder / f"{name}{suffix.upper()}"):
            if cand.is_file():
                return cand
    return None


def _looks_like_name(s: str) -> bool:
    return os.sep not in s and "/" not in s and Path(s).suffix.lower() not in FORMATS


def _size_hint(largest: float, scale: float) -> str:
    if largest > MAX_EXTENT:
        options = [f"scale={s * scale:g} if it is in {unit} ({largest * s * 100:.3g} cm)"
                   for s, unit in ((0.001, "millimetres"), (0.01, "centimetres"), (0.0254, "inches"))
                   if MIN_EXTENT <= largest * s <= MAX_EXTENT]
        options = options or [f"scale={0.001 * scale:g} if it is in millimetres"]
        return ("a graspable object is 0.5-100 cm: the file is probably not in metres; pass "
                + ", or ".join(options))
    return ("a graspable object is 0.5-100 cm: if the file is not in metres pass the factor "
            "to metres as scale=..." + (f" (you passed scale={scale:g})" if scale != 1.0 else ""))


class GraspObject:
    """A rigid object to grasp: a watertight triangle mesh plus mass and friction.

    Construct with :meth:`load` (file or library name), :meth:`from_mesh` or
    ``GraspObject(mesh, ...)``; all validate and repair the same way.

    Parameters
    ----------
    mesh
        Triangle mesh in the object frame. It is copied, scaled by ``scale``
        and repaired; the result is ``self.mesh`` (treat it as read-only: the
        cached properties are computed from it once).
    name
        Name of the object (default: file stem, else ``"object"``).
    mass
        Mass in kg. Takes precedence over ``density``.
    density
        Density in kg/m^3 when no mass is given (default: the metadata, else
        :data:`DEFAULT_DENSITY` = 500 kg/m^3).
    mu
        Coulomb friction coefficient (default: the metadata, else
        :data:`DEFAULT_MU` = 0.5).
    scale
        Factor from the mesh's unit to metres (e.g. 0.001 for millimetres).

    Attributes
    ----------
    mesh : trimesh.Trimesh
        The repaired mesh, metres, object frame.
    repairs : list[str]
        What was repaired while loading, in order (empty for a clean mesh).
    approximate : bool
        True if the mesh could not be made watertight: mass properties and
        inside tests then use its convex hull (see :attr:`mass_mesh`).
    path : Path | None
        File it was loaded from. ``scale``, ``name``, ``mu``, ``metadata``.
    """

    def __init__(self, mesh: trimesh.Trimesh, name: str | None = None, mass: float | None = None,
                 density: float | None = None, mu: float | None = None, *, scale: float = 1.0,
                 path: str | os.PathLike | None = None, metadata: dict[str, Any] | None = None) -> None:
        self.path: Path | None = Path(path) if path is not None else None
        self.name: str = str(name or (self.path.stem if self.path else "object"))
        self.metadata: dict[str, Any] = dict(metadata or {})
        self.scale: float = float(scale)
        self.repairs: list[str] = []
        self.approximate: bool = False
        self._where = str(self.path) if self.path else f"mesh {self.name!r}"
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise InputError(f"{self._where}: scale must be a positive number, got {scale!r}")
        self.mesh: trimesh.Trimesh = self._prepare(mesh)

        meta_mass = self.metadata.get("mass")
        meta_density = self.metadata.get("density")
        if mass is not None and density is not None:
            raise InputError(f"{self._where}: give mass or density, not both")
        if mass is not None:
            self._mass = self._positive("mass", mass)
        elif density is not None:
            self._mass = self._positive("density", density) * self.volume
        elif meta_mass is not None:
            self._mass = self._positive("metadata mass", meta_mass)
        else:
            rho = DEFAULT_DENSITY if meta_density is None else self._positive("metadata density",
                                                                              meta_density)
            self._mass = rho * self.volume
        mu_value = mu if mu is not None else self.metadata.get("mu", DEFAULT_MU)
        try:
            self.mu: float = float(mu_value)
        except (TypeError, ValueError):
            raise InputError(f"{self._where}: mu must be a number, got {mu_value!r}") from None
        if not (np.isfinite(self.mu) and self.mu >= 0):
            raise InputError(f"{self._where}: mu must be finite and >= 0, got {mu_value!r}")

    # -- construction ------------------------------------------------------
    @classmethod
    def load(cls, path: str | os.PathLike, mass: float | None = None, density: float | None = None,
             mu: float | None = None, scale: float = 1.0, name: str | None = None) -> "GraspObject":
        """Load a mesh file (STL, OBJ, PLY, OFF, GLB) or a library object by name.

        ``path`` is a file, or the name of a bundled object (``"mug"`` finds
        ``objects/mug.*``, see :func:`library_objects`), whose metadata file
        supplies mass/density and mu defaults. Scenes (GLB, multi-object
        OBJ) are merged into one mesh. Raises :class:`MeshError` naming the
        file and the problem if it cannot be used.
        """
        p = Path(os.fspath(path)).expanduser()
        metadata: dict[str, Any] = {}
        text = str(path)
        if not p.is_file() and "/" not in text and os.sep not in text:
            # "mug" or "mug.stl": the bundled object of that name
            found = (_library_file(text) if _looks_like_name(text)
                     else (objects_dir() / text if (objects_dir() / text).is_file() else None))
            if found is None and _looks_like_name(text):
                names = library_objects()
                raise MeshError(f"{path}: no such file and no library object of that name in "
                                f"{objects_dir()} (library: {', '.join(names) or 'empty'})")
            p = found or p
        if p.is_file() and p.resolve().parent == objects_dir():
            metadata = read_metadata(p.resolve())
        mesh = read_mesh(p)
        return cls(mesh, name=name or metadata.get("name") or p.stem, mass=mass, density=density,
                   mu=mu, scale=scale, path=p, metadata=metadata)

    @classmethod
    def from_mesh(cls, mesh: trimesh.Trimesh, name: str | None = None, mass: float | None = None,
                  density: float | None = None, mu: float | None = None,
                  scale: float = 1.0) -> "GraspObject":
        """Wrap an in-memory :class:`trimesh.Trimesh` (copied, validated, repaired)."""
        return cls(mesh, name=name, mass=mass, density=density, mu=mu, scale=scale)

    @staticmethod
    def library() -> list[str]:
        """Names of the bundled objects (same as :func:`library_objects`)."""
        return library_objects()

    def _positive(self, what: str, value: Any) -> float:
        return as_number(value, f"{self._where}: {what}", positive=True)

    def _prepare(self, mesh: Any) -> trimesh.Trimesh:
        """Validate, scale and repair; every refusal names the source."""
        where = self._where
        if isinstance(mesh, trimesh.Scene):
            geoms = [g for g in mesh.dump() if isinstance(g, trimesh.Trimesh)]
            mesh = trimesh.util.concatenate(geoms) if geoms else trimesh.Trimesh()
        if not isinstance(mesh, trimesh.Trimesh):
            raise MeshError(f"{where}: expected a trimesh.Trimesh, got {type(mesh).__name__}")
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces)
        if len(faces) == 0 or len(vertices) == 0:
            raise MeshError(f"{where}: the mesh is empty (no triangles)")
        if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
            raise MeshError(f"{where}: expected triangles, got vertices {vertices.shape} "
                            f"and faces {faces.shape}")
        bad = ~np.isfinite(vertices).all(axis=1)
        if bad.any():
            raise MeshError(f"{where}: {int(bad.sum())} of {len(vertices)} vertices are NaN or "
                            f"infinite; the file is corrupt or was exported badly")
        if faces.min() < 0 or faces.max() >= len(vertices):
            raise MeshError(f"{where}: faces refer to vertices that do not exist")
        vertices = vertices * self.scale
        largest = float(np.ptp(vertices[np.unique(faces)], axis=0).max())
        if largest > MAX_EXTENT or largest < MIN_EXTENT:
            limit = (f"larger than {MAX_EXTENT:g} m" if largest > MAX_EXTENT
                     else f"smaller than {MIN_EXTENT * 1000:g} mm")
            raise MeshError(f"{where}: largest extent {largest:.4g} m is {limit}; "
                            f"{_size_hint(largest, self.scale)}")

        m = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
        m.merge_vertices()
        # only faces that collapsed onto repeated vertices: removing a
        # collinear sliver with distinct vertices would open a hole
        f = m.faces
        collapsed = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])
        if collapsed.any():
            m.update_faces(~collapsed)
            self.repairs.append(f"removed {int(collapsed.sum())} degenerate faces")
        unique = m.unique_faces()
        if not unique.all():
            m.update_faces(unique)
            self.repairs.append(f"removed {int((~unique).sum())} duplicate faces")
        m.remove_unreferenced_vertices()
        if len(m.faces) == 0:
            raise MeshError(f"{where}: no non-degenerate triangles")
        if len(m.faces) > MAX_FACES:
            m = self._simplified(m)
        if not m.is_winding_consistent:
            trimesh.repair.fix_winding(m)
            self.repairs.append("made the face winding consistent")
        if not m.is_watertight:
            n_before = len(m.faces)
            trimesh.repair.fill_holes(m)
            if m.is_watertight:
                self.repairs.append(f"filled holes ({len(m.faces) - n_before} faces added)")
            else:
                self.approximate = True
        # the volume sign is reliable for closed meshes and a good vote for
        # nearly closed ones (a scan with a hole); a flat mesh has volume 0
        # and trimesh would warn dividing by it for the centre of mass
        with np.errstate(invalid="ignore", divide="ignore"):
            volume = float(m.volume)
            if volume < 0:
                m.invert()
                self.repairs.append("inverted normals (negative volume): faces flipped to "
                                    "point outward")
            if self.approximate:
                try:
                    hull = m.convex_hull
                    hull_ok = len(hull.faces) >= 4 and hull.volume > 1e-9 * largest**3
                except Exception:  # noqa: BLE001 - qhull fails on flat input
                    hull_ok = False
                if not hull_ok:
                    raise MeshError(f"{where}: zero volume: the mesh is open and flat or "
                                    f"degenerate")
                self._hull = hull
                self.repairs.append("not watertight: convex hull used for mass properties "
                                    "and inside tests")
                warnings.warn(f"{where}: the mesh is not watertight and could not be closed; "
                              f"its convex hull is used for mass properties and inside tests",
                              MeshRepairWarning, stacklevel=4)
        if not self.approximate:
            merged = union_of_shells(m, where)
            if merged is not None:
                m, note = merged
                self.repairs.append(note)
        mm = self._hull if self.approximate else m
        with np.errstate(invalid="ignore", divide="ignore"):
            volume = float(mm.volume)
        if not volume > 1e-9 * largest**3:
            raise MeshError(f"{where}: zero volume ({volume:.3g} m^3); the mesh is flat, "
                            f"open or degenerate")
        return m

    def _simplified(self, m: trimesh.Trimesh) -> trimesh.Trimesh:
        """``m`` decimated to SIMPLIFIED_FACES faces (quadric error metric,
        fast-simplification), noted in ``repairs`` and warned about."""
        import fast_simplification

        n = len(m.faces)
        v, f = fast_simplification.simplify(np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64),
                                            target_reduction=1.0 - SIMPLIFIED_FACES / n)
        out = trimesh.Trimesh(vertices=v, faces=f, process=False)
        out.merge_vertices()
        out.remove_unreferenced_vertices()
        if len(out.faces) == 0:
            raise MeshError(f"{self._where}: simplifying its {n} faces left no triangle")
        note = f"simplified from {n} to {len(out.faces)} faces (more than MAX_FACES={MAX_FACES})"
        self.repairs.append(note)
        warnings.warn(f"{self._where}: {note}; simplify it yourself to choose the detail", MeshRepairWarning,
                      stacklevel=5)
        return out

    # -- mass properties ---------------------------------------------------
    @property
    def mass_mesh(self) -> trimesh.Trimesh:
        """Mesh used for mass properties and inside tests: ``mesh``, or its convex
        hull when the mesh is not watertight (``approximate``)."""
        return self._hull if self.approximate else self.mesh

    @cached_property
    def _unit_mass_properties(self) -> Any:
        # our own Trimesh, density 1: inertia per unit density; trimesh caches it
        mm = self.mass_mesh
        mm.density = 1.0
        return mm.mass_properties

    @property
    def mass(self) -> float:
        """Mass in kg: the given mass, else density x volume (default density 500 kg/m^3)."""
        return self._mass

    @cached_property
    def volume(self) -> float:
        """Enclosed volume in m^3 (of the convex hull if ``approximate``)."""
        return float(self.mass_mesh.volume)

    @property
    def density(self) -> float:
        """Mean density in kg/m^3 (mass / volume)."""
        return self._mass / self.volume

    @cached_property
    def center_of_mass(self) -> np.ndarray:
        """Centre of mass (3,), m, object frame, for uniform density; the default torque reference."""
        return np.asarray(self._unit_mass_properties.center_mass, dtype=float)

    @cached_property
    def inertia(self) -> np.ndarray:
        """Inertia tensor (3, 3) about the centre of mass, kg m^2, object-frame axes."""
        return np.asarray(self._unit_mass_properties.inertia, dtype=float) * self.density

    @cached_property
    def _principal(self) -> tuple[np.ndarray, np.ndarray]:
        moments, axes = np.linalg.eigh(self.inertia)
        # Equal moments (cube, sphere, cylinder) leave the axes arbitrary in
        # their eigenspace; pin them to the object frame so that the axes and
        # longest_axis are reproducible instead of a rounding-noise rotation.
        tol = _DEGENERATE_RTOL * max(float(moments[-1]), 1e-300)
        close01 = moments[1] - moments[0] <= tol
        close12 = moments[2] - moments[1] <= tol
        if close01 and close12:
            axes = np.eye(3)
        elif close01 or close12:
            unique = axes[:, 2] if close01 else axes[:, 0]
            k = int(np.argmin(np.abs(unique)))
            e1 = np.eye(3)[k] - unique[k] * unique
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(unique, e1)
            axes = np.column_stack([e1, e2, unique] if close01 else [unique, e1, e2])
        if np.linalg.det(axes) < 0:
            axes[:, 2] *= -1.0
        return moments, axes

    @property
    def principal_moments(self) -> np.ndarray:
        """Principal moments of inertia (3,), kg m^2, ascending."""
        return self._principal[0].copy()

    @property
    def principal_axes(self) -> np.ndarray:
        """Principal axes (3, 3) as columns, matching :attr:`principal_moments`; a rotation.

        Within a set of equal moments (relative 1e-4: cube, sphere, the two
        equal axes of a cylinder) the axes are chosen from the object frame's
        axes, so they are reproducible.
        """
        return self._principal[1].copy()

    @cached_property
    def longest_axis(self) -> float:
        """Length of the object's longest axis, m: Pollard's torque scale.

        Defined as the largest extent of the mesh along its principal axes of
        inertia (the longest edge of the principal-axis-aligned bounding
        box): the length of a bar or screwdriver, the edge of a cube, the
        diameter of a sphere, handle tip to far wall for a mug. Where
        principal moments are equal (relative 1e-4) the axes are pinned to
        the object frame, see :attr:`principal_axes`.
        """
        v = np.asarray(self.mesh.vertices) @ self._principal[1]
        return float(np.ptp(v, axis=0).max())

    @cached_property
    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        """Smallest enclosing sphere: (center (3,), radius), m."""
        center, radius = trimesh.nsphere.minimum_nsphere(self.mesh)
        return np.asarray(center, dtype=float), float(radius)

    @property
    def extents(self) -> np.ndarray:
        """Axis-aligned bounding-box size (3,), m, in the object frame."""
        return np.asarray(self.mesh.extents, dtype=float)

    @property
    def bounds(self) -> np.ndarray:
        """Axis-aligned bounds (2, 3): min and max corner, m."""
        return np.asarray(self.mesh.bounds, dtype=float)

    def stable_poses(self, merge_angle: float = 12.0, max_faces: int = 400) -> list:
        """How the object rests on a horizontal support, most probable first:
        a list of :class:`~handplanner.stable_poses.StablePose` (a (4, 4)
        ``transform_object_to_world`` with the support at z = 0, and its
        probability), trimesh's estimate with the facets of a curved side
        merged (:func:`handplanner.stable_poses.stable_poses`). Cached per
        arguments."""
        from .stable_poses import stable_poses

        cache = self.__dict__.setdefault("_stable_poses_cache", {})
        key = (float(merge_angle), int(max_faces))
        if key not in cache:
            cache[key] = stable_poses(self, merge_angle, max_faces)
        return list(cache[key])

    # -- coal geometry -----------------------------------------------------
    @cached_property
    def collision_geometry(self) -> Any:
        """coal ``BVHModelOBBRSS`` of the mesh, object frame, for exact distances.

        coal's distance against a BVH knows no inside: a point or a link
        wholly inside the mesh reads as *apart* from the surface (positive
        distance). Use :meth:`contains` or the sign of :meth:`closest_points`
        for inside tests.
        """
        import coal

        bvh = coal.BVHModelOBBRSS()
        bvh.beginModel(len(self.mesh.faces), len(self.mesh.vertices))
        bvh.addVertices(np.ascontiguousarray(self.mesh.vertices, dtype=np.float64))
        bvh.addTriangles(np.ascontiguousarray(self.mesh.faces, dtype=np.int64))
        bvh.endModel()
        return bvh

    @cached_property
    def convex_hull_geometry(self) -> Any:
        """coal ``Convex`` of the convex hull, object frame, for a fast broad phase."""
        import coal

        pts = coal.StdVec_Vec3s()
        for p in np.asarray(self.mesh.convex_hull.vertices, dtype=np.float64):
            pts.append(p)
        return coal.Convex.convexHull(pts, True, None)

    # -- surface queries ---------------------------------------------------
    @cached_property
    def _bvh(self) -> tuple[np.ndarray, ...]:
        tris = np.asarray(self.mesh.triangles, dtype=np.float64)
        return _k.build_bvh(tris.min(axis=1), tris.max(axis=1), tris.mean(axis=1), _k.LEAF_SIZE)

    @cached_property
    def _kernel_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """(triangle corners (F, 9) in BVH leaf order, feature normals (F, 7, 3))."""
        m = self.mesh
        vertices = np.ascontiguousarray(m.vertices, dtype=np.float64)
        faces = np.ascontiguousarray(m.faces, dtype=np.int64)
        order = self._bvh[-1]
        tris = np.ascontiguousarray(vertices[faces[order]].reshape(-1, 9))
        fn7 = _k.feature_normals(vertices, faces, np.asarray(m.face_normals, dtype=np.float64),
                                 np.asarray(m.face_angles, dtype=np.float64),
                                 np.asarray(m.faces_unique_edges), len(m.edges_unique))
        return tris, fn7

    def prepare(self) -> "GraspObject":
        """Build the query structures now (otherwise on the first query); returns self."""
        self._bvh
        self._kernel_mesh
        return self

    def _points(self, points: Any, what: str = "points") -> np.ndarray:
        p = np.asarray(points, dtype=np.float64)
        if p.ndim == 1 and p.shape == (3,):
            p = p[None, :]
        if p.ndim != 2 or p.shape[1] != 3:
            raise InputError(f"{what} must have shape (n, 3), got {p.shape}")
        if not np.isfinite(p).all():
            raise InputError(f"{what} contain NaN or infinite values")
        return np.ascontiguousarray(p)

    def closest_points(self, points: Any, return_faces: bool = False
                       ) -> tuple[np.ndarray, ...]:
        """Closest surface points, outward normals and signed distances.

        Parameters
        ----------
        points : (n, 3) array, m, object frame.
        return_faces : also return the index of the closest face (n,).

        Returns
        -------
        closest : (n, 3) closest points on the surface, m (exact).
        normals : (n, 3) outward unit normals there: the face normal if the
            closest point is inside a face, else the angle-weighted
            pseudo-normal of the closest edge or vertex (Baerentzen & Aanaes),
            which makes the sign below exact for a watertight mesh.
        signed_distance : (n,) m, negative inside the object. For an
            ``approximate`` (open) mesh the sign comes from the convex hull.
        faces : (n,) int, only if ``return_faces``.
        """
        p = self._points(points)
        tris, fn7 = self._kernel_mesh
        closest, normals, sdist, face, _ = _k.closest_points(p, tris, fn7, *self._bvh)
        if self.approximate:
            sdist = np.where(self._hull_contains(p), -1.0, 1.0) * np.abs(sdist)
        if return_faces:
            return closest, normals, sdist, face
        return closest, normals, sdist

    def signed_distance(self, points: Any) -> np.ndarray:
        """Signed distance (n,) of points to the surface, m, negative inside."""
        return self.closest_points(points)[2]

    def _hull_contains(self, p: np.ndarray) -> np.ndarray:
        hull = self._hull
        normals = np.asarray(hull.face_normals)
        offsets = np.einsum("ij,ij->i", normals, hull.triangles[:, 0])
        out = np.empty(len(p), dtype=bool)
        for s in range(0, len(p), 4096):  # bounded memory for large batches
            out[s:s + 4096] = np.all(p[s:s + 4096] @ normals.T < offsets, axis=1)
        return out

    def contains(self, points: Any) -> np.ndarray:
        """Whether each point (n, 3) is strictly inside the object -> bool (n,).

        From the sign of the pseudo-normal at the closest feature (exact for
        watertight meshes; points on the surface are not inside); the convex
        hull for an ``approximate`` mesh. (coal cannot answer this: see
        :attr:`collision_geometry`.)
        """
        p = self._points(points)
        if self.approximate:
            return self._hull_contains(p)
        tris, fn7 = self._kernel_mesh
        return _k.closest_points(p, tris, fn7, *self._bvh)[2] < 0.0

    def ray_cast(self, origins: Any, directions: Any
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """First intersection of rays with the surface (either side of a face).

        Parameters
        ----------
        origins : (n, 3) ray origins, m. A ray starting on the surface hits
            it at distance 0: offset origins that lie on the surface.
        directions : (n, 3) directions (normalised here; must be non-zero),
            or one (3,) direction for all rays.

        Returns
        -------
        hit : (n,) bool.
        distance : (n,) m along the ray, ``inf`` where no hit.
        points : (n, 3) hit points, NaN where no hit.
        normals : (n, 3) outward unit face normals at the hits, NaN where no hit.
        """
        o = self._points(origins, "origins")
        d = np.asarray(directions, dtype=np.float64)
        if d.shape == (3,):
            d = np.broadcast_to(d, o.shape)
        d = self._points(d, "directions")
        if d.shape != o.shape:
            raise InputError(f"directions {d.shape} do not match origins {o.shape}")
        norm = np.linalg.norm(d, axis=1)
        if not (norm > 0).all():
            raise InputError("directions must be non-zero")
        d = np.ascontiguousarray(d / norm[:, None])
        tris, _ = self._kernel_mesh
        face, t = _k.ray_cast(o, d, tris, *self._bvh)
        hit = face >= 0
        pts = np.full_like(o, np.nan)
        nrm = np.full_like(o, np.nan)
        pts[hit] = o[hit] + t[hit, None] * d[hit]
        nrm[hit] = np.asarray(self.mesh.face_normals)[face[hit]]
        return hit, t, pts, nrm

    def sample_surface(self, n: int, seed: int | np.random.Generator | None = 0
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Area-weighted uniform random points on the surface with outward normals.

        Parameters
        ----------
        n : number of samples.
        seed : int, numpy ``Generator`` or None; the same seed gives the same samples.

        Returns
        -------
        points : (n, 3), m.  normals : (n, 3) outward unit face normals.
        """
        n = int(n)
        if n < 0:
            raise InputError(f"n must be >= 0, got {n}")
        rng = np.random.default_rng(seed)
        m = self.mesh
        cdf = np.cumsum(m.area_faces)
        face = np.searchsorted(cdf, rng.random(n) * cdf[-1], side="right")
        face = np.minimum(face, len(cdf) - 1)
        # uniform barycentric coordinates by folding the unit square
        u, v = rng.random((2, n))
        flip = u + v > 1.0
        u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
        tri = m.triangles[face]
        pts = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
        return pts, np.asarray(m.face_normals)[face].copy()

    # -- misc ----------------------------------------------------------------
    @property
    def is_watertight(self) -> bool:
        return bool(self.mesh.is_watertight)

    def __repr__(self) -> str:
        src = f", path={str(self.path)!r}" if self.path else ""
        return (f"GraspObject(name={self.name!r}, faces={len(self.mesh.faces)}, "
                f"mass={self.mass:.4g} kg, mu={self.mu:g}, extents={np.round(self.extents, 4).tolist()} m"
                f"{src})")


def load(path: str | os.PathLike, **kwargs: Any) -> GraspObject:
    """Shorthand for :meth:`GraspObject.load`."""
    return GraspObject.load(path, **kwargs)

