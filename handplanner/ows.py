r"""The object wrench space (OWS) and its enclosing ellipsoid (section IV-A).

The OWS (eq. 4) holds every wrench that a unit disturbance, spread over any
number of surface points, can exert on the object; we sample it with unit
forces at surface points whose directions approximate a friction cone of
coefficient ``mu`` around the inward normal, torques about the reference r
(default: the centre of mass). With a mass, the mass wrench space of eq. 5
(gravity m*g in any direction, acting at the centre of mass) is merged in.

The paper's approximation, with its slips corrected:

1. Torque statistics of the samples: mean mu_T and covariance Sigma_T.
2. The scale that makes the covariance ellipsoid enclose EVERY sampled
   torque: sigma = max_j (t_j - mu_T)^T Sigma_T^{-1} (t_j - mu_T), and
   Q_T = (sigma * Sigma_T)^{-1} (the paper writes (sigma^2 Sigma)^{-1}: with
   sigma the largest squared Mahalanobis distance, only sigma itself touches
   the farthest sample; sigma^2 over- or under-encloses). The torque
   ellipsoid's semi-axes are t_i = sqrt(sigma * lambda_i) along the
   eigenvectors R of Sigma_T.
3. The "cylinder" Hull(OWS) = {|f| <= c} x {torque ellipsoid}, with
   c = max(1, m*g) the largest force. The smallest axis-aligned ellipsoid
   enclosing it, in the coordinates of the torque axes,
   Q = diag(k3, k3, k3, k4, k5, k6), must pass through the corner points
   (|f| = c, torque on its ellipsoid): c^2 k3 + t_i^2 k_{3+i} = 1 (eqs. 9-11;
   the paper's eq. 11 repeats eq. 10 where t_6 is meant). Its volume is
   proportional to 1/sqrt(det Q) = 1/sqrt(k3^3 prod_i (1 - c^2 k3)/t_i^2),
   largest det at d/dk3 [k3 (1 - c^2 k3)] = 0, i.e. k3 = 1/(2 c^2) (not the
   paper's "c^2/2", which has the wrong units), so

       Q = diag(1/(2c^2) I_3, R diag(1/(2 t_i^2)) R^T),  centre (0, mu_T).

   Equivalently the ellipsoid is {centre + A z : |z| <= 1} with
   A = diag(sqrt(2) c I_3, R diag(sqrt(2) t_i) R^T); A^{-1} maps it onto the
   unit ball (the paper's step 4, "linear transformation of ellipsoid and GWS").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .contacts import tangent_basis
from .errors import InputError, MeshError, as_number

#: Relative floor on the torque covariance's eigenvalues: objects whose
#: sampled torques span fewer than 3 dimensions (a sphere with frictionless
#: disturbances produces none) still get a proper, very thin ellipsoid.
EIGENVALUE_FLOOR = 1e-12


def _surface_points(points: np.ndarray, normals: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    """The OWS kernel's input, checked where it is built: finite points with
    unit normals. A point without a direction (a zero-length normal: an
    unreferenced vertex, one shared only by degenerate faces; or a
    non-finite one) is no push point of the surface and is dropped; a mesh
    left with none is refused (MeshError naming it)."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    normals = np.asarray(normals, dtype=float).reshape(-1, 3)
    length = np.linalg.norm(normals, axis=1)
    ok = np.isfinite(length) & (length > 1e-12) & np.all(np.isfinite(points), axis=1)
    if not ok.any():
        raise MeshError(f"ObjectWrenchSpace: {name} has no surface point with a defined normal "
                        f"({len(points)} points, every normal zero or not finite: degenerate faces?)")
    return np.ascontiguousarray(points[ok]), np.ascontiguousarray(normals[ok] / length[ok, None])


@dataclass(frozen=True)
class ObjectWrenchSpace:
    """A sampled object wrench space and its enclosing 6D ellipsoid.

    Attributes:
        samples: (m, 6) sampled disturbance wrenches (force [N per unit
            disturbance], torque [N m]) about ``reference``.
        reference: (3,) torque reference r [m], in the object frame.
        force_radius: c = max(1, m g), radius of the force sphere [N].
        torque_mean: (3,) mu_T [N m].
        torque_covariance: (3, 3) Sigma_T [N^2 m^2].
        sigma: enclosing scale of the covariance ellipsoid (dimensionless).
        torque_axes: (3, 3) R, columns the torque ellipsoid's principal axes.
        torque_semi_axes: (3,) t_i [N m].
    """

    samples: np.ndarray
    reference: np.ndarray
    force_radius: float
    torque_mean: np.ndarray
    torque_covariance: np.ndarray
    sigma: float
    torque_axes: np.ndarray
    torque_semi_axes: np.ndarray
    mu: float = 0.5
    mass: float | None = None
    sample_points: np.ndarray | None = field(default=None, repr=False)

    # ------------------------------------------------------------------
    @classmethod
    def from_mesh(
        cls,
        mesh,
        mu: float = 0.5,
        samples: int | None = None,
        reference: np.ndarray | None = None,
        mass: float | None = None,
        gravity: float = 9.81,
        seed: int | np.random.Generator = 0,
        cone_edges: int = 8,
        gravity_directions: int = 64,
    ) -> "ObjectWrenchSpace":
        """Sample the OWS of a mesh (section IV-A.1) and fit its ellipsoid.

        Args:
            mesh: a ``trimesh.Trimesh`` or a :class:`handplanner.GraspObject`.
            mu: disturbance friction: force directions lie in the cone of
                half-angle atan(mu) around the inward normal (its axis and
                ``cone_edges`` boundary rays).
            samples: None to use the mesh vertices (the paper's polygon
                corners, with area-weighted vertex normals); "faces" for every
                face's corners with that face's normal (exact for polyhedra:
                a push anywhere on a flat face is a convex combination of
                pushes at its corners); or a number of area-weighted surface
                samples (the same OWS for uneven meshes).
            reference: torque reference r (3,) [m]; default the centre of mass.
            mass: object mass [kg] to merge the gravity wrench space (eq. 5);
                None for no gravity.
            gravity: |g| [m/s^2].
            seed: seed or numpy Generator of the surface sampling.
            cone_edges: boundary rays of the disturbance cone.
            gravity_directions: force directions sampling the gravity sphere.
        """
        tri = getattr(mesh, "mesh", mesh)
        name = getattr(mesh, "name", None) or "mesh"
        vertices = np.asarray(getattr(tri, "vertices", np.zeros((0, 3))), dtype=float)
        faces = np.asarray(getattr(tri, "faces", np.zeros((0, 3))))
        if vertices.shape[0] == 0 or faces.shape[0] == 0:
            raise MeshError(f"ObjectWrenchSpace: {name} is empty (no vertices or faces)")
        if not np.all(np.isfinite(vertices)):
            raise MeshError(f"ObjectWrenchSpace: {name} has NaN or infinite vertices")
        if float(tri.area) <= 0.0:
            raise MeshError(f"ObjectWrenchSpace: {name} has zero surface area (degenerate faces)")
        mu = as_number(mu, "ObjectWrenchSpace: mu")
        if mass is not None:
            mass = as_number(mass, "ObjectWrenchSpace: mass")
        gravity = as_number(gravity, "ObjectWrenchSpace: gravity")
        if int(cone_edges) < 3 and mu > 0:
            raise InputError(f"ObjectWrenchSpace: cone_edges={cone_edges} must be >= 3")

        if reference is None:
            if hasattr(mesh, "center_of_mass"):
                reference = np.asarray(mesh.center_of_mass, dtype=float)
            else:
                reference = _center_of_mass(tri)
        reference = np.asarray(reference, dtype=float).reshape(-1)
        if reference.shape != (3,) or not np.all(np.isfinite(reference)):
            raise InputError(f"ObjectWrenchSpace: reference {reference.tolist()} must be 3 finite numbers")

        if samples is None:
            points = vertices
            normals = np.asarray(tri.vertex_normals, dtype=float)
        elif isinstance(samples, str):
            if samples != "faces":
                raise InputError(f"ObjectWrenchSpace: samples={samples!r} must be None, 'faces' or a count")
            points, normals = _face_corners(tri)
        else:
            n = int(samples)
            if n < 1:
                raise InputError(f"ObjectWrenchSpace: samples={samples} must be >= 1 or None")
            points, normals = _sample_surface(tri, n, seed)
        points, normals = _surface_points(points, normals, name)
        from . import _kernels

        wrenches = _kernels.ows_wrenches(
            np.ascontiguousarray(points, dtype=float),
            np.ascontiguousarray(normals, dtype=float),
            reference,
            mu,
            int(cone_edges),
        )
        force_radius = 1.0
        com = None
        if mass is not None and mass > 0 and gravity > 0:
            com = np.asarray(getattr(mesh, "center_of_mass", _center_of_mass(tri)), dtype=float)
            weight = mass * gravity
            g_dirs = fibonacci_sphere(int(gravity_directions))
            g_forces = weight * g_dirs
            g_torques = np.cross(np.broadcast_to(com - reference, g_forces.shape), g_forces)
            wrenches = np.vstack([wrenches, np.hstack([g_forces, g_torques])])
            force_radius = max(1.0, weight)
        return cls.from_samples(
            wrenches,
            reference,
            force_radius,
            mu=mu,
            mass=mass,
            sample_points=points,
            length_scale=float(np.max(tri.extents)),
            _validated=True,
        )

    @classmethod
    def from_samples(
        cls,
        samples: np.ndarray,
        reference: np.ndarray,
        force_radius: float | None = None,
        mu: float = 0.5,
        mass: float | None = None,
        sample_points: np.ndarray | None = None,
        length_scale: float | None = None,
        _validated: bool = False,
    ) -> "ObjectWrenchSpace":
        """Fit the enclosing ellipsoid (section IV-A.2-5) to given wrench samples.

        ``length_scale`` [m] (the object's size) sets the floor of the torque
        ellipsoid's semi-axes, c * length_scale * 1e-6, for objects whose
        sampled torques span fewer than three dimensions.
        """
        samples = np.asarray(samples, dtype=float)
        if samples.ndim != 2 or samples.shape[1] != 6 or samples.shape[0] < 1:
            raise InputError(f"ObjectWrenchSpace: samples must have shape (m, 6), got {samples.shape}")
        if not _validated:  # from_mesh builds finite samples of known force radius
            if not np.all(np.isfinite(samples)):
                raise InputError("ObjectWrenchSpace: samples contain NaN or inf")
            fmax = float(np.sqrt(np.max(np.einsum("ij,ij->i", samples[:, :3], samples[:, :3]))))
            if force_radius is None:
                force_radius = max(fmax, 1e-300)
            if fmax > force_radius * (1 + 1e-9):
                raise InputError(
                    f"ObjectWrenchSpace: force_radius={force_radius} is smaller than the largest sampled force {fmax}"
                )
        from . import _kernels

        samples = np.ascontiguousarray(samples)
        mean, cov = _kernels.torque_statistics(samples)
        lam, R = np.linalg.eigh(cov)
        # scale of the problem: torques of unit forces at the object's size
        if length_scale is None:
            length_scale = float(np.sqrt(np.max(np.diag(cov)))) / float(force_radius) or 1e-3
        floor = max(float(lam.max()) * EIGENVALUE_FLOOR, (float(force_radius) * length_scale * 1e-6) ** 2)
        lam = np.maximum(lam, floor)
        # largest squared Mahalanobis distance of a sample: the enclosing scale
        sigma = _kernels.max_quadratic_form(samples, mean, (R / lam) @ R.T)
        sigma = max(float(sigma), 1e-300)
        semi = np.sqrt(sigma * lam)
        if np.linalg.det(R) < 0:  # keep a proper rotation
            R = R.copy()
            R[:, 0] = -R[:, 0]
        return cls(
            samples=samples,
            reference=np.asarray(reference, dtype=float),
            force_radius=float(force_radius),
            torque_mean=mean,
            torque_covariance=cov,
            sigma=sigma,
            torque_axes=R,
            torque_semi_axes=semi,
            mu=float(mu),
            mass=mass,
            sample_points=sample_points,
        )

    # ------------------------------------------------------------------
    @cached_property
    def center(self) -> np.ndarray:
        """(6,) the ellipsoid's centre (0, mu_T)."""
        return np.concatenate([np.zeros(3), self.torque_mean])

    @cached_property
    def linear_map(self) -> np.ndarray:
        """(6, 6) A with ellipsoid = {center + A z : |z| <= 1} (A symmetric)."""
        A = np.zeros((6, 6))
        A[:3, :3] = np.sqrt(2.0) * self.force_radius * np.eye(3)
        R = self.torque_axes
        A[3:, 3:] = R @ np.diag(np.sqrt(2.0) * self.torque_semi_axes) @ R.T
        return A

    @cached_property
    def inverse_map(self) -> np.ndarray:
        """(6, 6) A^{-1}: maps the ellipsoid (minus its centre) onto the unit ball."""
        Ainv = np.zeros((6, 6))
        Ainv[:3, :3] = np.eye(3) / (np.sqrt(2.0) * self.force_radius)
        R = self.torque_axes
        Ainv[3:, 3:] = R @ np.diag(1.0 / (np.sqrt(2.0) * self.torque_semi_axes)) @ R.T
        return Ainv

    @cached_property
    def ellipsoid(self) -> np.ndarray:
        """(6, 6) Q of the ellipsoid (w - center)^T Q (w - center) <= 1."""
        return self.inverse_map.T @ self.inverse_map

    @cached_property
    def torque_ellipsoid(self) -> np.ndarray:
        """(3, 3) Q_T = (sigma Sigma_T)^{-1} of the enclosing torque ellipsoid."""
        R = self.torque_axes
        return R @ np.diag(1.0 / self.torque_semi_axes**2) @ R.T

    def ellipsoid_support(self, directions: np.ndarray) -> np.ndarray:
        """h_E(u) = center.u + |A u| for (m, 6) directions."""
        u = np.atleast_2d(np.asarray(directions, dtype=float))
        return u @ self.center + np.linalg.norm(u @ self.linear_map, axis=1)

    def hull_support(self, directions: np.ndarray) -> np.ndarray:
        """h(u) = max_j <s_j, u> of the convex hull of the samples."""
        u = np.atleast_2d(np.asarray(directions, dtype=float))
        return np.max(u @ self.samples.T, axis=1)

    def moved(self, reference: np.ndarray) -> "ObjectWrenchSpace":
        """The same disturbances with torques about another reference point."""
        from .wrench import moved_reference_map

        T = moved_reference_map(self.reference, reference)
        return ObjectWrenchSpace.from_samples(
            self.samples @ T.T, reference, self.force_radius, self.mu, self.mass, self.sample_points
        )

    def __len__(self) -> int:
        return len(self.samples)


def fibonacci_sphere(n: int) -> np.ndarray:
    """n nearly uniform unit vectors (deterministic Fibonacci lattice)."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + 5**0.5) * i
    rho = np.sqrt(1 - z * z)
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)


def _center_of_mass(tri) -> np.ndarray:
    try:
        if tri.is_volume:
            return np.asarray(tri.center_mass, dtype=float)
    except Exception:  # noqa: BLE001 - fall back to the area centroid
        pass
    return np.asarray(tri.centroid, dtype=float)


def _sample_surface(tri, n: int, seed) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted surface samples with their face normals."""
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    triangles = np.asarray(tri.triangles, dtype=float)
    areas = np.asarray(tri.area_faces, dtype=float)
    cdf = np.cumsum(areas)
    face = np.searchsorted(cdf, rng.random(n) * cdf[-1], side="right")
    face = np.minimum(face, len(areas) - 1)
    r1, r2 = rng.random(n), rng.random(n)
    flip = r1 + r2 > 1
    r1[flip], r2[flip] = 1 - r1[flip], 1 - r2[flip]
    t = triangles[face]
    points = t[:, 0] + r1[:, None] * (t[:, 1] - t[:, 0]) + r2[:, None] * (t[:, 2] - t[:, 0])
    return points, np.asarray(tri.face_normals, dtype=float)[face]


def _face_corners(tri) -> tuple[np.ndarray, np.ndarray]:
    """Each face's corners with the face's normal, duplicates removed."""
    faces = np.asarray(tri.faces)
    points = np.asarray(tri.vertices, dtype=float)[faces.reshape(-1)]
    normals = np.repeat(np.asarray(tri.face_normals, dtype=float), 3, axis=0)
    key = np.hstack([np.repeat(faces.reshape(-1, 1), 1, axis=1), np.round(normals * 1e9)])
    _, keep = np.unique(key, axis=0, return_index=True)
    keep = np.sort(keep)
    return points[keep], normals[keep]


def disturbance_samples(obj, n: int, mu: float = 0.5, seed: int = 0) -> np.ndarray:
    """(n, 6) random unit OWS disturbances: a unit force at a random surface
    point (area-weighted), its direction uniform in the cone of half-angle
    atan(mu) around the inward normal, with its torque about the centre of
    mass [N m per N]."""
    rng = np.random.default_rng(seed)
    pts, normals = obj.sample_surface(int(n), seed=rng)
    half = math.atan(float(mu))
    cos_t = 1.0 - rng.random(n) * (1.0 - math.cos(half))
    sin_t = np.sqrt(1.0 - cos_t**2)
    phi = rng.random(n) * 2 * math.pi
    axis = -np.asarray(normals, float)
    e1, e2 = tangent_basis(axis)
    f = cos_t[:, None] * axis + sin_t[:, None] * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
    tau = np.cross(np.asarray(pts, float) - np.asarray(obj.center_of_mass, float), f)
    return np.hstack([f, tau])
