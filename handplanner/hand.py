"""Multi-fingered hands loaded from a URDF and a hand description file.

A hand is a URDF (kinematics, collision and visual geometry, loaded with
Pinocchio, mimic joints kept as mimics) plus a TOML *hand description* beside
it that says what the URDF cannot: which joints form which finger, where each
fingertip's contact sphere is, the approach direction, the coupled joints,
named preshapes, friction and force limits, and self-collision pairs to ignore.

Conventions: SI units (metres, radians, newtons).  The URDF's root link is the
hand's root frame ``h``.  A pose named ``transform_a_to_b`` is a
:class:`pinocchio.SE3` mapping coordinates in frame ``a`` to frame ``b``
(``p_b = transform_a_to_b * p_a``), i.e. the pose of ``a`` in ``b``.  Joint
values cross the public API as ``dict`` keyed by joint name; configuration
vectors ``q`` (Pinocchio order) are accepted by the hot-path methods and are
otherwise internal.
"""

from __future__ import annotations

import itertools
import math
import os
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import coal
import numpy as np
import pinocchio as pin
from numba import njit

from handplanner import _mesh_kernels as _mk

from handplanner.errors import HandDescriptionError, InputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

DESCRIPTION_FILE = "hand.toml"
_LIMIT_TOL = 1e-9


def robots_dir() -> Path:
    """Folder holding one subfolder per known hand.

    ``$HANDPLANNER_ROBOTS`` overrides the default, the ``robots/`` folder of the
    repository (the package is installed editable, so it sits beside
    ``handplanner/``).
    """
    env = os.environ.get("HANDPLANNER_ROBOTS")
    if env:
        return Path(env).expanduser()
    return Path(__file__).resolve().parent.parent / "robots"


def known_hands() -> list[str]:
    """Names of the hands in :func:`robots_dir` (subfolders with a description file)."""
    root = robots_dir()
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir() if (p / DESCRIPTION_FILE).is_file())


def _package_share(distribution: str) -> Path:
    """``share`` folder of a cmeel-packaged distribution such as example-robot-data.

    Such packages install robot files only, under ``<site>/cmeel.prefix/share``;
    the installed file list of the distribution tells where.
    """
    import importlib.metadata as md

    try:
        dist = md.distribution(distribution)
    except md.PackageNotFoundError as exc:
        raise HandDescriptionError(
            f"the Python distribution {distribution!r} named in a hand description is not installed"
        ) from exc
    for f in dist.files or ():
        parts = Path(str(f)).parts
        if "share" in parts:
            i = parts.index("share")
            return Path(dist.locate_file(Path(*parts[: i + 1])))
    raise HandDescriptionError(f"the distribution {distribution!r} has no share/ folder")


@dataclass(frozen=True)
class Finger:
    """One finger: its independent joints (base to tip) and its fingertip.

    The fingertip is a sphere of radius ``tip_radius`` (m) centred at the origin
    ``c`` of frame ``tip_frame``; touching an object whose outward normal at the
    contact is ``n``, the contact point is ``c - tip_radius * n``.
    ``link_lengths`` (m, from the data sheet) run from joint ``length_from`` to
    the far end of the stretched fingertip.
    ``pad_direction`` is the unit vector, in the tip frame, from the sphere's
    centre to the finger's pad (the side that closes onto objects).
    """

    name: str
    joints: tuple[str, ...]
    tip_frame: str
    tip_radius: float
    pad_direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    link_lengths: tuple[float, ...] = ()
    length_from: str | None = None


@dataclass(frozen=True)
class Preshape:
    """A named start configuration and the direction each joint closes in.

    Closing motion: ``q_j(t) = clip(start_j + t * closing_j, lower_j, upper_j)``
    with ``t >= 0`` in radians of joint travel and ``closing_j`` in {-1, 0, +1}.
    One ``t`` per finger lets each finger stop at its own contact.
    """

    name: str
    start: Mapping[str, float]
    closing: Mapping[str, int]
    hand: "Hand" = field(repr=False, compare=False)

    def q(self) -> np.ndarray:
        """Start configuration vector (Pinocchio order)."""
        return self.hand.configuration(self.start)

    def q_at(self, t: float | Mapping[str, float]) -> np.ndarray:
        """Configuration after closing by ``t`` (rad) for every finger, or by
        ``t[finger]`` per finger name (missing fingers stay at the start)."""
        return self.hand.close(self, t)


class Hand:
    """A multi-fingered hand: Pinocchio model, coal collision model, fingertips.

    Fingertip kinematics: with ``oMt(q)`` the pose of tip frame ``t`` in the root
    frame ``h``, the contact sphere centre in the world is
    ``c_w = transform_hand_to_world * oMt(q).translation`` and its positional
    Jacobian is ``J_w = R_hw J_h(q)`` (3 x nv, columns in :attr:`joint_names`
    order), ``J_h`` being the LOCAL_WORLD_ALIGNED frame Jacobian in ``h``.
    Mimic joints (coupled distal joints) are Pinocchio mimics, so they have no
    column: their motion is folded into the joint they follow.

    Load with :meth:`Hand.load`.
    """

    def __init__(self, description_path: Path, desc: dict) -> None:
        self.description_path = description_path
        self._desc = desc
        self.name: str = str(desc.get("name", description_path.parent.name))
        self.urdf_path, self._package_dirs = self._resolve_urdf(desc)
        self._links, self._mimics, self._all_links = _parse_urdf(self.urdf_path)
        try:
            self.model: pin.Model = pin.buildModelFromUrdf(str(self.urdf_path), mimic=True)
        except Exception as exc:  # Pinocchio raises RuntimeError/ValueError on bad URDF
            raise HandDescriptionError(f"{self.urdf_path}: Pinocchio cannot load this URDF: {exc}") from exc
        self.data: pin.Data = self.model.createData()
        self._index_joints()
        self.root_frame: str = self._check_frame(desc.get("root_frame", self._root_link()), "root_frame")
        if self.root_frame != self._root_link():
            raise HandDescriptionError(
                f"{description_path}: root_frame {self.root_frame!r} is not the URDF's root link "
                f"{self._root_link()!r} (the root link is the hand's root frame)"
            )
        self.approach: np.ndarray = self._unit(desc.get("approach"), "approach")
        self.mu: float = self._positive(desc.get("mu"), "mu")
        self.max_finger_force: float = self._positive(desc.get("max_finger_force"), "max_finger_force")
        self.fingers: tuple[Finger, ...] = self._read_fingers(desc.get("fingers"))
        self._tip_ids = [self.model.getFrameId(f.tip_frame) for f in self.fingers]
        self._check_coupled(desc.get("coupled", {}))
        self.collision_model: pin.GeometryModel = self._load_geometry(pin.GeometryType.COLLISION)
        self._visual_model: pin.GeometryModel | None = None
        self._setup_self_collision(desc.get("self_collision", {}))
        self._preshapes = self._read_preshapes(desc.get("preshapes"))

    # ------------------------------------------------------------------ loading
    @classmethod
    def load(cls, name_or_path: str | os.PathLike) -> "Hand":
        """Load a hand by name (a subfolder of :func:`robots_dir`) or from a path
        to a description file or to the folder that holds one."""
        text = str(name_or_path)
        path = Path(text).expanduser()
        if path.is_dir():
            path = path / DESCRIPTION_FILE
        elif not path.exists() and os.sep not in text and "/" not in text and not text.endswith(".toml"):
            candidate = robots_dir() / text / DESCRIPTION_FILE
            if not candidate.is_file():
                raise HandDescriptionError(
                    f"unknown hand {text!r}: known hands are {known_hands()} (subfolders of {robots_dir()} "
                    f"with a {DESCRIPTION_FILE}); or pass a path to a description file"
                )
            path = candidate
        if not path.is_file():
            raise HandDescriptionError(f"hand description file {path} does not exist")
        try:
            with open(path, "rb") as f:
                desc = tomllib.load(f)
        except tomllib.TOMLDecodeError as exc:
            raise HandDescriptionError(f"{path}: not valid TOML: {exc}") from exc
        return cls(path.resolve(), desc)

    def _err(self, msg: str) -> HandDescriptionError:
        return HandDescriptionError(f"{self.description_path}: {msg}")

    def _resolve_urdf(self, desc: dict) -> tuple[Path, list[str]]:
        urdf = desc.get("urdf")
        base = self.description_path.parent
        dirs = [str(base)]
        if isinstance(urdf, str):
            path = (base / urdf).resolve()
        elif isinstance(urdf, dict) and "package" in urdf and "path" in urdf:
            share = _package_share(str(urdf["package"]))
            path = share / str(urdf.get("share_subdir", urdf["package"])) / str(urdf["path"])
            dirs.append(str(share))
        else:
            raise self._err(
                "'urdf' must be a path relative to the description file, or a table "
                "{ package = <pip distribution>, path = <path under share/<package>> }"
            )
        if not path.is_file():
            raise self._err(f"URDF file {path} does not exist")
        return path, dirs

    def _root_link(self) -> str:
        children = {c for (_p, c) in self._links.values()}
        parents = {p for (p, _c) in self._links.values()}
        roots = sorted(parents - children) or sorted(self._all_links - children)
        return roots[0]

    def _index_joints(self) -> None:
        m = self.model
        names, idx = [], []
        self._mimic_names = set(self._mimics)
        for j in range(1, m.njoints):
            jm = m.joints[j]
            nm = m.names[j]
            if jm.shortname() == "JointModelMimic":
                continue
            if jm.nq != 1 or jm.nv != 1:
                raise HandDescriptionError(
                    f"{self.urdf_path}: joint {nm!r} ({jm.shortname()}) is not a 1-DOF revolute/prismatic "
                    "joint; only those (and mimics) are supported"
                )
            names.append(nm)
            idx.append(jm.idx_q)
        order = np.argsort(idx)
        self.joint_names: tuple[str, ...] = tuple(names[i] for i in order)
        self._q_index: dict[str, int] = {names[i]: idx[i] for i in order}
        self.lower_q = np.array(m.lowerPositionLimit, dtype=float)
        self.upper_q = np.array(m.upperPositionLimit, dtype=float)
        self.lower: dict[str, float] = {n: float(self.lower_q[i]) for n, i in self._q_index.items()}
        self.upper: dict[str, float] = {n: float(self.upper_q[i]) for n, i in self._q_index.items()}
        for n in self.joint_names:
            if not (np.isfinite(self.lower[n]) and np.isfinite(self.upper[n]) and self.lower[n] <= self.upper[n]):
                raise HandDescriptionError(f"{self.urdf_path}: joint {n!r} has no finite limits")

    def _check_frame(self, name, what: str) -> str:
        if not isinstance(name, str) or not self.model.existFrame(name):
            raise self._err(f"{what}: frame {name!r} is not in the URDF {self.urdf_path.name}")
        return name

    def _check_joint(self, name, what: str) -> str:
        if name in self._mimic_names:
            raise self._err(
                f"{what}: joint {name!r} is a mimic of {self._mimics[name][0]!r}; set that joint instead"
            )
        if name not in self._q_index:
            raise self._err(f"{what}: unknown joint {name!r}; the hand's joints are {list(self.joint_names)}")
        return name

    def _unit(self, v, what: str) -> np.ndarray:
        try:
            a = np.asarray(v, dtype=float).reshape(3)
        except (TypeError, ValueError):
            raise self._err(f"{what} must be a 3-vector, got {v!r}") from None
        n = np.linalg.norm(a)
        if not np.isfinite(n) or n < 1e-12:
            raise self._err(f"{what} must be a non-zero finite 3-vector, got {v!r}")
        return a / n

    def _positive(self, v, what: str) -> float:
        if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise self._err(f"{what} must be a positive number, got {v!r}")
        return float(v)

    def _read_fingers(self, raw) -> tuple[Finger, ...]:
        if not isinstance(raw, list) or not raw:
            raise self._err("'fingers' must be a non-empty array of tables ([[fingers]])")
        out, seen = [], set()
        for k, f in enumerate(raw):
            name = f.get("name") if isinstance(f, dict) else None
            if not isinstance(name, str) or name in seen:
                raise self._err(f"finger #{k}: missing or duplicate 'name'")
            seen.add(name)
            joints = f.get("joints")
            if not isinstance(joints, list) or not joints:
                raise self._err(f"finger {name!r}: 'joints' must be a non-empty list of joint names")
            joints = tuple(self._check_joint(j, f"finger {name!r}") for j in joints)
            if "tip_frame" not in f:
                raise self._err(f"finger {name!r}: missing 'tip_frame'")
            tip = f["tip_frame"]
            if not isinstance(tip, str) or not self.model.existFrame(tip):
                raise self._err(f"finger {name!r}: fingertip frame {tip!r} is not in the URDF {self.urdf_path.name}")
            r = f.get("tip_radius")
            if not isinstance(r, (int, float)) or not (0 < r < 0.1):
                raise self._err(f"finger {name!r}: tip_radius must be in (0, 0.1) m, got {r!r}")
            pad = tuple(self._unit(f.get("pad_direction", (1.0, 0.0, 0.0)), f"finger {name!r}: pad_direction"))
            lengths = tuple(float(x) for x in f.get("link_lengths", ()))
            length_from = f.get("length_from", joints[0])
            self._check_joint(length_from, f"finger {name!r}: length_from")
            out.append(Finger(name, joints, tip, float(r), pad, lengths, length_from))
        used = [j for f in out for j in f.joints]
        dup = sorted({j for j in used if used.count(j) > 1})
        if dup:
            raise self._err(f"joints {dup} belong to more than one finger")
        return tuple(out)

    def _check_coupled(self, raw) -> None:
        """The description's coupled joints must be the URDF's mimic joints."""
        if not isinstance(raw, dict):
            raise self._err("'coupled' must be a table { mimic_joint = { joint = ..., multiplier = ... } }")
        for mimic, spec in raw.items():
            if mimic not in self._mimics:
                raise self._err(f"coupled joint {mimic!r} is not a mimic joint of the URDF {self.urdf_path.name}")
            src, mult, off = self._mimics[mimic]
            if spec.get("joint") != src or abs(float(spec.get("multiplier", 1.0)) - mult) > 1e-12 or abs(
                float(spec.get("offset", 0.0)) - off
            ) > 1e-12:
                raise self._err(
                    f"coupled joint {mimic!r}: description says {spec}, the URDF says it follows {src!r} "
                    f"with multiplier {mult} and offset {off}"
                )
        missing = sorted(set(self._mimics) - set(raw))
        if missing:
            raise self._err(f"the URDF's mimic joints {missing} are not listed under [coupled]")
        self.coupled: dict[str, tuple[str, float, float]] = dict(self._mimics)

    def _load_geometry(self, kind) -> pin.GeometryModel:
        try:
            return pin.buildGeomFromUrdf(self.model, str(self.urdf_path), kind, None, self._package_dirs)
        except Exception as exc:
            raise HandDescriptionError(f"{self.urdf_path}: cannot load the {kind} geometry: {exc}") from exc

    @property
    def visual_model(self) -> pin.GeometryModel:
        """Visual geometry (loaded on first use: meshes are slow to read)."""
        if self._visual_model is None:
            self._visual_model = self._load_geometry(pin.GeometryType.VISUAL)
        return self._visual_model

    # ------------------------------------------------------------ self-collision
    def _geometry_link(self, g: pin.GeometryObject) -> str:
        return self.model.frames[g.parentFrame].name

    def _setup_self_collision(self, raw) -> None:
        gm = self.collision_model
        self.geometry_links: tuple[str, ...] = tuple(self._geometry_link(g) for g in gm.geometryObjects)
        with_geom = set(self.geometry_links)
        parent_of = {child: parent for (parent, child) in self._links.values()}

        def geometric_parent(link: str) -> str | None:
            p = parent_of.get(link)
            while p is not None and p not in with_geom:
                p = parent_of.get(p)
            return p

        # Links joined by a joint touch by construction; links without geometry
        # (e.g. between the two intersecting base axes) are skipped so that the
        # nearest links with geometry count as adjacent.
        skip = {frozenset((l, geometric_parent(l))) for l in with_geom if geometric_parent(l)}
        ignore = raw.get("ignore", []) if isinstance(raw, dict) else None
        if not isinstance(ignore, list):
            raise self._err("[self_collision] ignore must be a list of [link, link] pairs")
        for pair in ignore:
            if not (isinstance(pair, list) and len(pair) == 2):
                raise self._err(f"[self_collision] ignore: {pair!r} is not a [link, link] pair")
            for l in pair:
                if l not in self._all_links:
                    raise self._err(f"[self_collision] ignore: unknown link {l!r}")
            skip.add(frozenset(pair))
        for i, j in itertools.combinations(range(len(gm.geometryObjects)), 2):
            a, b = self.geometry_links[i], self.geometry_links[j]
            if a != b and frozenset((a, b)) not in skip:
                gm.addCollisionPair(pin.CollisionPair(i, j))
        self.collision_data: pin.GeometryData = pin.GeometryData(gm)

    def self_collision(self, q: np.ndarray | Mapping[str, float]) -> list[tuple[str, str]]:
        """Link pairs in collision at ``q`` (empty list: no self-collision)."""
        q = self._as_q(q)
        pin.computeCollisions(self.model, self.data, self.collision_model, self.collision_data, q, False)
        out = []
        for k, res in enumerate(self.collision_data.collisionResults):
            if res.isCollision():
                p = self.collision_model.collisionPairs[k]
                pair = (self.geometry_links[p.first], self.geometry_links[p.second])
                if pair not in out:
                    out.append(pair)
        return out

    # -------------------------------------------------------------- preshapes
    def _read_preshapes(self, raw) -> dict[str, Preshape]:
        if not isinstance(raw, dict) or not raw:
            raise self._err("[preshapes] must define at least one named preshape")
        out = {}
        for name, spec in raw.items():
            where = f"preshape {name!r}"
            start = spec.get("start", {}) if isinstance(spec, dict) else None
            closing = spec.get("closing", {}) if isinstance(spec, dict) else None
            if not isinstance(start, dict) or not isinstance(closing, dict):
                raise self._err(f"{where}: needs tables 'start' and 'closing' keyed by joint name")
            for j, v in start.items():
                self._check_joint(j, where)
                if not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise self._err(f"{where}: start value of {j!r} must be a number, got {v!r}")
                lo, hi = self.lower[j], self.upper[j]
                if not (lo - _LIMIT_TOL <= v <= hi + _LIMIT_TOL):
                    raise self._err(f"{where}: start value {v} rad of joint {j!r} is outside its limits [{lo}, {hi}]")
            for j, d in closing.items():
                self._check_joint(j, where)
                if d not in (-1, 0, 1):
                    raise self._err(f"{where}: closing direction of {j!r} must be -1, 0 or +1, got {d!r}")
            full_start = self.joint_values(self.neutral())
            full_start.update({j: float(v) for j, v in start.items()})
            full_closing = {j: int(closing.get(j, 0)) for j in self.joint_names}
            out[name] = Preshape(name, full_start, full_closing, self)
        return out

    @property
    def preshapes(self) -> tuple[str, ...]:
        """Names of the preshapes."""
        return tuple(self._preshapes)

    def preshape(self, name: str) -> Preshape:
        """The preshape called ``name``."""
        try:
            return self._preshapes[name]
        except KeyError:
            raise InputError(f"hand {self.name!r} has no preshape {name!r}; it has {list(self._preshapes)}") from None

    def close(self, preshape: Preshape | str, t: float | Mapping[str, float]) -> np.ndarray:
        """q after closing ``preshape`` by ``t`` rad (all fingers) or ``t[finger]``.

        Joints of no finger (e.g. a palm joint) move with the largest ``t``.
        """
        ps = self.preshape(preshape) if isinstance(preshape, str) else preshape
        q = self.configuration(ps.start)
        if isinstance(t, Mapping):
            unknown = set(t) - {f.name for f in self.fingers}
            if unknown:
                raise InputError(f"close(): unknown fingers {sorted(unknown)}")
            per_joint = {j: float(t.get(f.name, 0.0)) for f in self.fingers for j in f.joints}
            t_other = max([float(v) for v in t.values()] or [0.0])
        else:
            per_joint, t_other = {}, float(t)
        for j in self.joint_names:
            d = ps.closing[j]
            if d:
                i = self._q_index[j]
                q[i] = q[i] + d * per_joint.get(j, t_other)
        return np.clip(q, self.lower_q, self.upper_q)

    # --------------------------------------------------------- configurations
    @property
    def nq(self) -> int:
        return self.model.nq

    def neutral(self) -> np.ndarray:
        """Zero joint values, clipped into the joint limits."""
        return np.clip(np.zeros(self.model.nq), self.lower_q, self.upper_q)

    def configuration(
        self, values: Mapping[str, float] | None = None, base: np.ndarray | Mapping[str, float] | None = None
    ) -> np.ndarray:
        """q from joint values by name (rad); unspecified joints take ``base``
        (default :meth:`neutral`).  Raises InputError for an unknown or mimic
        joint, a non-finite value or a value outside the joint's limits."""
        q = self.neutral() if base is None else self._as_q(base).copy()
        for j, v in (values or {}).items():
            if j in self._mimic_names:
                raise InputError(f"joint {j!r} is a mimic of {self._mimics[j][0]!r}: set {self._mimics[j][0]!r} instead")
            if j not in self._q_index:
                raise InputError(f"hand {self.name!r} has no joint {j!r}; its joints are {list(self.joint_names)}")
            v = float(v)
            lo, hi = self.lower[j], self.upper[j]
            if not math.isfinite(v) or not (lo - _LIMIT_TOL <= v <= hi + _LIMIT_TOL):
                raise InputError(f"joint {j!r}: value {v} rad is outside its limits [{lo:.4f}, {hi:.4f}] rad")
            q[self._q_index[j]] = min(max(v, lo), hi)
        return q

    def joint_values(self, q: np.ndarray) -> dict[str, float]:
        """Joint values by name (rad) of configuration ``q``; mimics excluded."""
        q = self._as_q(q)
        return {j: float(q[i]) for j, i in self._q_index.items()}

    def mimic_values(self, q: np.ndarray) -> dict[str, float]:
        """Values (rad) of the coupled (mimic) joints, derived from ``q``."""
        q = self._as_q(q)
        return {m: mult * float(q[self._q_index[src]]) + off for m, (src, mult, off) in self._mimics.items()}

    def joint_index(self, name: str) -> int:
        """Index of joint ``name`` in q (and in Jacobian columns)."""
        return self._q_index[name]

    def _as_q(self, q) -> np.ndarray:
        if isinstance(q, Mapping):
            return self.configuration(q)
        q = np.asarray(q, dtype=float)
        if q.shape != (self.model.nq,):
            raise InputError(f"q must have shape ({self.model.nq},), got {q.shape}")
        return q

    # --------------------------------------------------------------- kinematics
    def fingertip_frames(self, q, transform_hand_to_world: pin.SE3 | None = None) -> list[pin.SE3]:
        """Pose of each fingertip frame (sphere centre) in the world."""
        q = self._as_q(q)
        pin.forwardKinematics(self.model, self.data, q)
        T = transform_hand_to_world if transform_hand_to_world is not None else pin.SE3.Identity()
        return [T * pin.updateFramePlacement(self.model, self.data, fid) for fid in self._tip_ids]

    def fingertip_positions(self, q, transform_hand_to_world: pin.SE3 | None = None) -> np.ndarray:
        """Centres of the fingertip spheres in the world, shape (n_fingers, 3), m."""
        q = self._as_q(q)
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, q)
        p = np.array([pin.updateFramePlacement(model, data, fid).translation for fid in self._tip_ids])
        if transform_hand_to_world is not None:
            p = p @ transform_hand_to_world.rotation.T + transform_hand_to_world.translation
        return p

    def fingertip_surface_frames(self, q, transform_hand_to_world: pin.SE3 | None = None) -> list[pin.SE3]:
        """Frames on each fingertip's pad: the tip frame moved by ``tip_radius``
        along ``pad_direction`` (the point that touches the object in a pinch)."""
        out = []
        for f, T in zip(self.fingers, self.fingertip_frames(q, transform_hand_to_world)):
            out.append(T * pin.SE3(np.eye(3), f.tip_radius * np.asarray(f.pad_direction)))
        return out

    def fingertip_jacobians(self, q, transform_hand_to_world: pin.SE3 | None = None) -> np.ndarray:
        """Positional Jacobians of the fingertip sphere centres in the world,
        shape (n_fingers, 3, nq); column k is d c / d q_k with q_k the joint
        ``joint_names[k]`` (mimic joints folded into the joint they follow)."""
        q = self._as_q(q)
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)
        J = np.array(
            [pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3] for fid in self._tip_ids]
        )
        if transform_hand_to_world is not None:
            J = np.einsum("ij,fjk->fik", transform_hand_to_world.rotation, J)
        return J

    def frame_placement(self, q, frame: str) -> pin.SE3:
        """Pose of URDF frame ``frame`` in the hand's root frame."""
        q = self._as_q(q)
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, self.model.getFrameId(frame))

    def _geometry_kinematics(self):
        """Arrays for :func:`_fk_geometries` (forward kinematics of the collision
        geometries in numba, without reading poses out of Pinocchio one by one),
        or None when the model has a joint this cannot reproduce.

        Every joint is a 1-DOF revolute or prismatic joint (mimics included:
        value ``mult * q[src] + offset``); its axis is probed from Pinocchio's own
        kinematics and the result checked against Pinocchio's geometry placements
        at random configurations (1e-10).
        """
        if hasattr(self, "_geom_kin"):
            return self._geom_kin
        self._geom_kin = None
        m, d = self.model, self.model.createData()
        nj = m.njoints
        jparent = np.zeros(nj, np.int64)
        jtype = np.zeros(nj, np.int64)  # 0 universe, 1 revolute, 2 prismatic
        jaxis = np.zeros((nj, 3))
        jR = np.tile(np.eye(3), (nj, 1, 1))
        jp = np.zeros((nj, 3))
        jq = np.zeros(nj, np.int64)
        jmult = np.ones(nj)
        joff = np.zeros(nj)
        name_q = {m.names[j]: m.joints[j].idx_q for j in range(1, nj)}
        q0 = np.zeros(m.nq)
        pin.forwardKinematics(m, d, q0)
        M0 = [pin.SE3(x) for x in d.oMi]
        for j in range(1, nj):
            jm = m.joints[j]
            jparent[j] = m.parents[j]
            jR[j] = m.jointPlacements[j].rotation
            jp[j] = m.jointPlacements[j].translation
            if jm.shortname() == "JointModelMimic":
                src, mult, off = self._mimics.get(m.names[j], (None, 1.0, 0.0))
                if src not in name_q or mult == 0.0:
                    return None
                jq[j], jmult[j], joff[j] = name_q[src], mult, off
            elif jm.nq == 1 and jm.nv == 1:
                jq[j] = jm.idx_q
            else:
                return None
            q1 = q0.copy()
            q1[jq[j]] = 1.0
            pin.forwardKinematics(m, d, q1)
            # joint motion at q0 and q1: jointPlacement^-1 * oMi[parent]^-1 * oMi[j]
            L0 = m.jointPlacements[j].inverse() * M0[m.parents[j]].inverse() * M0[j]
            L1 = m.jointPlacements[j].inverse() * d.oMi[m.parents[j]].inverse() * d.oMi[j]
            w = pin.log3(L0.rotation.T @ L1.rotation)
            dp = L1.translation - L0.translation
            if np.linalg.norm(w) > 1e-9:
                jtype[j], jaxis[j] = 1, w / jmult[j]
            elif np.linalg.norm(dp) > 1e-12:
                jtype[j], jaxis[j] = 2, dp / jmult[j]
            else:
                return None
        gos = self.collision_model.geometryObjects
        gjoint = np.array([g.parentJoint for g in gos], np.int64)
        gR = np.array([g.placement.rotation for g in gos]).reshape(-1, 3, 3)
        gp = np.array([g.placement.translation for g in gos]).reshape(-1, 3)
        kin = (jparent, jtype, jaxis, jR, jp, jq, jmult, joff, gjoint, gR, gp)
        # check against Pinocchio
        rng = np.random.default_rng(12345)
        gd = pin.GeometryData(self.collision_model)
        n = len(gos)
        for _ in range(5):
            q = rng.uniform(self.lower_q, self.upper_q)
            pin.updateGeometryPlacements(m, d, self.collision_model, gd, q)
            Rs, cs = np.empty((n, 3, 3)), np.empty((n, 3))
            _fk_geometries(q, *kin, np.eye(3), np.zeros(3), Rs, cs)
            for i in range(n):
                if not (np.allclose(Rs[i], gd.oMg[i].rotation, rtol=0, atol=1e-10)
                        and np.allclose(cs[i], gd.oMg[i].translation, rtol=0, atol=1e-10)):
                    return None
        self._geom_kin = kin
        return kin

    # ------------------------------------------------------------ hand / object
    def object_distance(self, geometry: coal.CollisionGeometry | object, **kw) -> "HandObjectDistance":
        """A reusable distance query between this hand and one object geometry
        (see :class:`HandObjectDistance`)."""
        return HandObjectDistance(self, geometry, **kw)

    def __repr__(self) -> str:
        return f"Hand({self.name!r}, {len(self.fingers)} fingers, {len(self.joint_names)} joints)"


class HandObjectDistance:
    """Distances from every hand collision geometry to one object (m).

    ``d_i = dist(G_i(q), O)`` for collision geometry ``G_i``, with the object
    placed by ``transform_hand_to_object`` (object frame <- hand root frame).
    With ``max_distance`` = m (default ``inf``: every value exact):

    **A convex triangle mesh** is queried through the convex hull of its
    vertices, by a numba GJK for primitive hand geometries (spheres, capsules,
    cylinders, boxes) whose support function on the hull hill-climbs a
    bounded-degree triangulation of the hull (warm-started from the previous
    call's support vertex):

    - ``0 < d_i < m``: the exact distance from ``G_i`` to the hull (GJK to
      1e-9 m; spheres and capsules as points and segments, minus the radius).
    - ``d_i == m``: the distance is ``>= m`` (a lower bound: an AABB test on
      the hull, or GJK stopped as soon as its lower bound reached m).
    - ``d_i <= 0``: ``G_i`` intersects the hull; the value is minus the
      penetration depth, exact for a sphere or capsule (radius minus the
      distance of its centre or segment to the hull, or for a sphere whose
      centre is inside, minus the radius plus the centre's depth below the
      hull's facet planes), coal's EPA on the hull (to its tolerance, 1e-6 m)
      for boxes, cylinders and capsules whose segment is inside.  With
      ``penetration=False`` those last ones get 0 instead (a witness of the
      intersection, >= minus the depth), which skips EPA.

    Other hand geometries (meshes, inflated primitives), and the rare GJK that
    does not converge in 128 iterations, use coal's GJK/EPA on the hull
    (exact, every distance).

    **A non-convex triangle mesh** (``trimesh.Trimesh``, ``(vertices, faces)``
    or a :class:`~handplanner.objects.GraspObject`) is queried by numba kernels
    on an AABB tree of its triangles for primitive hand geometries:

    - ``0 < d_i < m``: the exact distance from ``G_i`` to the mesh surface
      (closed form for spheres, capsules and cylinders touched on their lateral
      surface; GJK to 1e-9 m for boxes and cylinder caps).
    - ``d_i == m``: the distance is ``>= m`` (a lower bound; the search stops
      there).
    - ``d_i <= 0``: ``G_i`` touches or crosses the surface (the search stops at
      the first triangle that proves it: the value is a witness, not a
      penetration depth).
    - A geometry wholly inside a watertight mesh gets ``-(distance to the
      surface)``, exact above ``-m``, else ``-m``.

    Other hand geometries (meshes) on a non-convex mesh use coal: GJK on the
    convex hull (a lower bound), then coal's BVH distance for those nearer
    than ``max_distance``.

    **A coal geometry** (primitive, ``Convex`` or BVH) is queried with coal,
    exactly, in one stage (a BVH knows no inside); ``max_distance`` is ignored.

    Poses of the hand geometries come from a numba forward kinematics checked
    against Pinocchio's at construction (Pinocchio's own placements otherwise).

    Args:
        hand: the hand.
        geometry: a mesh (see above) or a coal geometry.
        convex: whether the mesh is convex; ``None`` asks trimesh.
        penetration: convex meshes only: compute the penetration depth of
            intersecting boxes, cylinders and capsules (coal's EPA; default), or
            report 0 for them.
    """

    def __init__(self, hand: Hand, geometry, convex: bool | None = None, penetration: bool = True) -> None:
        self.hand = hand
        self.penetration = bool(penetration)
        self._coal_status = 2 if self.penetration else 1  # statuses 1..this go to coal
        self._mesh_geometry: coal.CollisionGeometry | None = None
        self.hull_geometry: coal.CollisionGeometry | None = None
        self._n = n = len(hand.collision_model.geometryObjects)
        self.geometry_names = tuple(g.name for g in hand.collision_model.geometryObjects)
        self.geometry_links = hand.geometry_links
        self._req = coal.DistanceRequest()
        self._res = coal.DistanceResult()
        self._out = np.empty(n)
        self._kernel = None
        self._hull_kernel = None
        self._kin = hand._geometry_kinematics()
        self._Rs, self._cs = np.empty((n, 3, 3)), np.empty((n, 3))
        self._setup_primitives()
        if isinstance(geometry, coal.CollisionGeometry):
            self.hull_geometry = geometry  # primitive, Convex or BVH: exact in one stage
            self.convex = True
            self._verts = None
        else:
            verts, faces, is_convex, mesh = _mesh_arrays(geometry)
            self._verts, self._faces = verts, faces
            self.convex = bool(is_convex if convex is None else convex)
            hull = _bounded_hull(verts)
            self.hull_geometry = hull.geometry
            if self.convex:
                self._hull = hull
                self._hints = np.zeros(n, np.int64)  # support vertex of the last call, per geometry
                self._hull_kernel = True
            else:
                self._kernel = True
                self._setup_mesh(verts, faces, mesh)
        gm = pin.GeometryModel()
        for g in hand.collision_model.geometryObjects:
            gm.addGeometryObject(pin.GeometryObject(g))
        self._obj = gm.addGeometryObject(pin.GeometryObject("object", 0, 0, pin.SE3.Identity(), self.hull_geometry))
        if self._kernel is None and self._hull_kernel is None:
            coal_pairs = range(n)
        else:
            coal_pairs = np.flatnonzero(self._kinds == _K_OTHER)
        for i in coal_pairs:
            gm.addCollisionPair(pin.CollisionPair(int(i), self._obj))
        self._coal_pairs = [int(i) for i in coal_pairs]
        self.geometry_model = gm
        self.geometry_data = pin.GeometryData(gm)
        self._mesh_tf = coal.Transform3s()
        self._identity_tf = coal.Transform3s()

    def _setup_mesh(self, verts, faces, mesh) -> None:
        """AABB tree of the triangles and, for a watertight mesh, pseudo-normals."""
        tris = verts[faces]
        bvh = _mk.build_bvh(tris.min(axis=1), tris.max(axis=1), tris.mean(axis=1), _mk.LEAF_SIZE)
        self._bvh = bvh[:6]
        self._tris = np.ascontiguousarray(tris[bvh[6]].reshape(-1, 9))
        self._bounds = np.array([verts.min(axis=0), verts.max(axis=0)])
        self._watertight = bool(mesh is not None and mesh.is_watertight and mesh.is_winding_consistent)
        self._order = bvh[6]
        self._fn7 = None
        if self._watertight:  # pseudo-normals, original face order, for the inside test
            self._fn7 = _mk.feature_normals(
                np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64),
                np.asarray(mesh.face_normals, float), np.asarray(mesh.face_angles, float),
                np.asarray(mesh.faces_unique_edges), len(mesh.edges_unique))
            if mesh.volume < 0:  # inward winding: flip the normals
                self._fn7 = -self._fn7

    @property
    def mesh_geometry(self) -> coal.BVHModelOBBRSS | None:
        """coal BVH of the mesh (built on first use), None for a coal geometry."""
        if self._mesh_geometry is None and self._verts is not None:
            self._mesh_geometry = _bvh(self._verts, self._faces)
        return self._mesh_geometry

    def _setup_primitives(self) -> None:
        """Kind, parameters and enclosing capsule (in the geometry frame) of each geometry."""
        n = self._n
        kinds = np.full(n, _K_OTHER, np.int64)
        prms = np.zeros((n, 3))
        seg_local = np.zeros((n, 2, 3))
        rhos = np.zeros(n)
        for i, go in enumerate(self.hand.collision_model.geometryObjects):
            g = go.geometry
            if isinstance(g, coal.Sphere):
                kinds[i], prms[i, 0], rhos[i] = _K_SPHERE, g.radius, g.radius
            elif isinstance(g, (coal.Cylinder, coal.Capsule)):
                kinds[i] = _K_CYLINDER if isinstance(g, coal.Cylinder) else _K_CAPSULE
                prms[i, :2] = g.radius, g.halfLength
                seg_local[i, 0, 2], seg_local[i, 1, 2] = -g.halfLength, g.halfLength
                rhos[i] = g.radius
            elif isinstance(g, coal.Box):
                h = np.asarray(g.halfSide, float)
                k = int(np.argmax(h))
                kinds[i], prms[i] = _K_BOX, h
                seg_local[i, 0, k], seg_local[i, 1, k] = -h[k], h[k]
                rhos[i] = float(np.sqrt(np.sum(np.delete(h, k) ** 2)))
            if kinds[i] != _K_OTHER and g.getSweptSphereRadius() != 0.0:
                kinds[i] = _K_OTHER  # inflated primitives: left to coal
        self._kinds, self._prms, self._seg_local, self._rhos = kinds, prms, seg_local, rhos
        self._prim = kinds != _K_OTHER

    def _poses(self, q: np.ndarray, transform_hand_to_object: pin.SE3):
        """Rotation (n, 3, 3) and origin (n, 3) of every hand geometry in the object
        frame, and the segments (n, 6) of their enclosing capsules."""
        Rho, pho = transform_hand_to_object.rotation, transform_hand_to_object.translation
        Rs, cs = self._Rs, self._cs
        if self._kin is not None:
            _fk_geometries(q, *self._kin, Rho, pho, Rs, cs)
        else:
            hand, gd = self.hand, self.geometry_data
            pin.forwardKinematics(hand.model, hand.data, q)
            pin.updateGeometryPlacements(hand.model, hand.data, self.geometry_model, gd)
            M = np.array([m.homogeneous for m in gd.oMg[: self._n]])
            Rs[:] = np.einsum("ij,gjk->gik", Rho, M[:, :3, :3])
            cs[:] = M[:, :3, 3] @ Rho.T + pho
        return Rs, cs, _capsule_segments(Rs, cs, self._seg_local)

    def compute(self, q, transform_hand_to_object: pin.SE3, max_distance: float = math.inf) -> np.ndarray:
        """Distance (m) from each collision geometry (order of
        ``hand.collision_model``) to the object; see the class docstring."""
        hand = self.hand
        q = hand._as_q(q)
        gd = self.geometry_data
        out = self._out
        if self._hull_kernel is not None:
            Rs, cs, seg = self._poses(q, transform_hand_to_object)
            h = self._hull
            status = _links_hull_distance(self._kinds, Rs, cs, self._prms, seg, self._rhos, float(max_distance),
                                          h.points, h.adj_start, h.adj, h.seeds, h.planes, h.plane_clusters,
                                          h.bmin, h.bmax, self._hints, out)
            for i in np.flatnonzero((status > 0) & (status <= self._coal_status)):  # coal, see _links_hull_distance
                out[i] = self._coal_hull_distance(int(i), Rs[i], cs[i])
            return out.copy()
        if self._kernel is not None:
            Rs, cs, seg = self._poses(q, transform_hand_to_object)
            limit = np.full(self._n, float(max_distance))
            out[:] = _links_mesh_distance(self._kinds, Rs, cs, self._prms, seg,
                                          self._rhos, self._prim, limit, self._tris, *self._bvh)
            if self._watertight:
                self._inside(out, Rs, cs, seg, max_distance)
        if self._coal_pairs:
            transform_object_to_hand = transform_hand_to_object.inverse()
            pin.forwardKinematics(hand.model, hand.data, q)
            pin.updateGeometryPlacements(hand.model, hand.data, self.geometry_model, gd)
            gd.oMg[self._obj] = transform_object_to_hand
            pin.computeDistances(self.geometry_model, gd)
            for k, i in enumerate(self._coal_pairs):
                out[i] = gd.distanceResults[k].min_distance
            if self._verts is not None and not self.convex:
                for i in self._coal_pairs:
                    if out[i] < max_distance:
                        out[i] = self._coal_distance(i, self.mesh_geometry, transform_object_to_hand)
        return out.copy()

    def _coal_hull_distance(self, i: int, R: np.ndarray, c: np.ndarray) -> float:
        """coal's distance (GJK/EPA) from geometry i, posed (R, c) in the object
        frame, to the hull."""
        self._res.clear()
        g = self.hand.collision_model.geometryObjects[i].geometry
        return coal.distance(g, coal.Transform3s(R, c), self.hull_geometry, self._identity_tf, self._req, self._res)

    def _inside_mask(self, points: np.ndarray) -> np.ndarray:
        """Whether each point is inside the (watertight) mesh."""
        if not self._watertight or len(points) == 0:
            return np.zeros(len(points), bool)
        sd = _mk.closest_points(np.ascontiguousarray(points), self._tris, self._fn7, *self._bvh, self._order)[2]
        return sd < 0.0

    def _inside(self, out, Rs, cs, seg, max_distance) -> None:
        """Geometries apart from the surface whose centre is inside the mesh are
        wholly inside: report minus their distance to the surface (exact above
        ``-max_distance``, else ``-max_distance``)."""
        lo, hi = self._bounds
        cand = np.flatnonzero(self._prim & (out > 0.0) & np.all((cs > lo) & (cs < hi), axis=1))
        if cand.size == 0:
            return
        inside = cand[self._inside_mask(cs[cand])]
        if inside.size == 0:
            return
        todo = np.zeros(self._n, bool)
        todo[inside] = True
        d = _links_mesh_distance(self._kinds, Rs, cs, self._prms, np.ascontiguousarray(seg.reshape(-1, 6)),
                                 self._rhos, todo, np.full(self._n, float(max_distance)), self._tris, *self._bvh)
        out[inside] = -d[inside]

    def _coal_distance(self, i: int, geometry, transform_object_to_hand: pin.SE3) -> float:
        self._mesh_tf.setRotation(transform_object_to_hand.rotation)
        self._mesh_tf.setTranslation(transform_object_to_hand.translation)
        self._res.clear()
        oMg = self.geometry_data.oMg[i]
        tf = coal.Transform3s(oMg.rotation, oMg.translation)
        g = self.geometry_model.geometryObjects[i].geometry
        return coal.distance(g, tf, geometry, self._mesh_tf, self._req, self._res)

    def minimum(self, q, transform_hand_to_object: pin.SE3) -> tuple[float, str]:
        """Smallest hand-object distance (m) and the link that achieves it."""
        d = self.compute(q, transform_hand_to_object)
        i = int(np.argmin(d))
        return float(d[i]), self.geometry_links[i]


# ---------------------------------------------------------------- helpers
def _mesh_arrays(geometry):
    """(vertices, faces, is_convex, trimesh.Trimesh or None) of a mesh-like object."""
    import trimesh

    from handplanner.objects import GraspObject

    if isinstance(geometry, GraspObject):
        geometry = geometry.mesh
    if isinstance(geometry, trimesh.Trimesh):
        return (np.asarray(geometry.vertices, float), np.asarray(geometry.faces, np.int64),
                bool(geometry.is_convex), geometry)
    try:
        verts, faces = geometry
        verts = np.asarray(verts, float).reshape(-1, 3)
        faces = np.asarray(faces, np.int64).reshape(-1, 3)
    except (TypeError, ValueError):
        raise InputError("object geometry must be a trimesh.Trimesh, a GraspObject, a (vertices, faces) pair "
                         "or a coal geometry") from None
    mesh = trimesh.Trimesh(verts, faces, process=False)
    return verts, faces, bool(mesh.is_convex), mesh


def _bvh(verts: np.ndarray, faces: np.ndarray) -> coal.BVHModelOBBRSS:
    bvh = coal.BVHModelOBBRSS()
    bvh.beginModel(len(faces), len(verts))
    bvh.addVertices(verts)
    bvh.addTriangles(faces)
    bvh.endModel()
    return bvh


@dataclass(frozen=True)
class _Hull:
    """Convex hull of a point set: its vertices, a triangulation of its boundary
    in which no vertex has more than O(log n) neighbours per facet (big planar
    facets, such as a cylinder's caps, are split hierarchically rather than as a
    fan), the vertex adjacency of that triangulation (CSR), the facet planes
    ``n . x <= b`` (rows ``n, b``), the bounding box and the coal ``Convex``."""

    points: np.ndarray
    triangles: np.ndarray
    adj_start: np.ndarray
    adj: np.ndarray
    seeds: np.ndarray
    planes: np.ndarray
    plane_clusters: tuple
    bmin: np.ndarray
    bmax: np.ndarray
    geometry: coal.CollisionGeometry


_N_SEEDS = 64


def _bounded_hull(verts: np.ndarray) -> _Hull:
    """Hull of ``verts`` whose support function can hill-climb (see :class:`_Hull`).

    Hill-climbing over the vertex graph of a triangulated convex surface finds
    the maximum of any linear function: the graph holds every edge of the
    polytope (a planar triangle cannot bend over one), and at a vertex that is
    not a maximiser some polytope edge increases the function strictly.  Chords
    inside a facet only add shortcuts.
    """
    from scipy.spatial import ConvexHull

    h = ConvexHull(np.asarray(verts, float))
    used = np.unique(h.simplices)
    remap = np.full(len(verts), -1, np.int64)
    remap[used] = np.arange(len(used))
    pts = np.ascontiguousarray(np.asarray(verts, float)[used])
    simp = remap[h.simplices]
    eq = h.equations
    a, b, c = pts[simp[:, 0]], pts[simp[:, 1]], pts[simp[:, 2]]
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), eq[:, :3]) < 0.0
    simp[flip] = simp[flip][:, [0, 2, 1]]  # outward winding
    # qhull's triangulated output gives the triangles of one merged facet one hyperplane
    planes, group = np.unique(eq, axis=0, return_inverse=True)
    group = group.ravel()
    order = np.argsort(group, kind="stable")
    bounds = np.searchsorted(group[order], np.arange(len(planes) + 1))
    tris = []
    for f in range(len(planes)):
        grp = simp[order[bounds[f]:bounds[f + 1]]]
        cyc = _facet_cycle(grp) if len(grp) >= 3 else None
        if cyc is None:
            tris.extend(grp.tolist())
            continue
        stack = [(0, len(cyc) - 1)]  # fan-free triangulation: split each arc at its middle
        while stack:
            i, j = stack.pop()
            if j - i >= 2:
                mid = (i + j) // 2
                tris.append((cyc[i], cyc[mid], cyc[j]))
                stack.append((i, mid))
                stack.append((mid, j))
    tris = np.array(tris, np.int64).reshape(-1, 3)
    e = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    e = np.unique(np.concatenate([e, e[:, ::-1]]), axis=0)  # sorted by first vertex
    adj_start = np.searchsorted(e[:, 0], np.arange(len(pts) + 1)).astype(np.int64)
    adj = np.ascontiguousarray(e[:, 1], dtype=np.int64)
    pv = coal.StdVec_Vec3s()
    pv.extend(list(pts))
    try:  # with neighbour lists, coal's GJK/EPA support hill-climbs too
        if np.max(np.diff(adj_start)) >= 255:  # coal's cap on a vertex's neighbour count
            raise RuntimeError
        tv = coal.StdVec_Triangle()
        tv.extend([coal.Triangle(int(i), int(j), int(k)) for i, j, k in tris])
        geometry = coal.Convex(pv, tv)
    except RuntimeError:
        geometry = coal.Convex.convexHull(pv, False, None)
    nb = np.ascontiguousarray(np.column_stack([planes[:, :3], -planes[:, 3]]))
    # seeds: supports of _N_SEEDS directions spread over the sphere (Fibonacci lattice)
    k = np.arange(_N_SEEDS) + 0.5
    z = 1.0 - 2.0 * k / _N_SEEDS
    phi = np.pi * (1.0 + 5.0 ** 0.5) * k
    dirs = np.column_stack([np.sqrt(1.0 - z * z) * np.cos(phi), np.sqrt(1.0 - z * z) * np.sin(phi), z])
    seeds = np.unique(np.argmax(pts @ dirs.T, axis=0)).astype(np.int64)
    # facet planes clustered by the nearest of those directions, for _inner_depth
    centre = pts.mean(axis=0)
    cl = np.argmax(nb[:, :3] @ dirs.T, axis=1)
    order = np.argsort(cl, kind="stable")
    nb, cl = np.ascontiguousarray(nb[order]), cl[order]
    start = np.searchsorted(cl, np.arange(_N_SEEDS + 1)).astype(np.int64)
    eps = np.zeros(_N_SEEDS)
    minb = np.full(_N_SEEDS, np.inf)
    b0 = nb[:, 3] - nb[:, :3] @ centre  # distance from the centre to each plane
    for k in range(_N_SEEDS):
        if start[k + 1] > start[k]:
            eps[k] = np.max(np.linalg.norm(nb[start[k]:start[k + 1], :3] - dirs[k], axis=1)) * (1 + 1e-12) + 1e-15
            minb[k] = np.min(b0[start[k]:start[k + 1]])
    clusters = (centre, np.ascontiguousarray(dirs), start, eps, minb)
    return _Hull(pts, tris, adj_start, adj, seeds, nb, clusters, pts.min(axis=0), pts.max(axis=0), geometry)


def _facet_cycle(grp: np.ndarray) -> list[int] | None:
    """Boundary of a facet made of the outward-wound triangles ``grp``, as one
    vertex cycle, or None if it is not a single simple loop."""
    edges: dict[tuple[int, int], None] = {}
    for t in grp.tolist():
        for k in range(3):
            u, v = t[k], t[(k + 1) % 3]
            if (v, u) in edges:
                del edges[(v, u)]
            else:
                edges[(u, v)] = None
    nxt: dict[int, int] = {}
    for u, v in edges:
        if u in nxt:
            return None
        nxt[u] = v
    if not nxt:
        return None
    start = next(iter(nxt))
    cyc = [start]
    while True:
        v = nxt.get(cyc[-1])
        if v is None:
            return None
        if v == start:
            break
        cyc.append(v)
        if len(cyc) > len(nxt):
            return None
    return cyc if len(cyc) == len(nxt) else None


# ------------------------------------------------- forward kinematics in numba
@njit(cache=True)
def _fk_geometries(q, jparent, jtype, jaxis, jR, jp, jq, jmult, joff, gjoint, gR, gp, Rho, pho, Rs, cs):
    """Poses (Rs, cs) of the collision geometries in the frame where the hand's
    root frame is at (Rho, pho); arrays from :meth:`Hand._geometry_kinematics`."""
    nj = jparent.shape[0]
    oR = np.empty((nj, 3, 3))
    op = np.empty((nj, 3))
    oR[0] = Rho
    op[0] = pho
    A = np.empty((3, 3))
    M = np.empty((3, 3))
    for j in range(1, nj):
        P = oR[jparent[j]]
        pp = op[jparent[j]]
        for r in range(3):
            for k in range(3):
                A[r, k] = P[r, 0] * jR[j, 0, k] + P[r, 1] * jR[j, 1, k] + P[r, 2] * jR[j, 2, k]
            op[j, r] = pp[r] + P[r, 0] * jp[j, 0] + P[r, 1] * jp[j, 1] + P[r, 2] * jp[j, 2]
        th = jmult[j] * q[jq[j]] + joff[j]
        ux, uy, uz = jaxis[j, 0], jaxis[j, 1], jaxis[j, 2]
        if jtype[j] == 1:  # Rodrigues
            s, co = math.sin(th), math.cos(th)
            t = 1.0 - co
            M[0, 0], M[0, 1], M[0, 2] = co + t * ux * ux, t * ux * uy - s * uz, t * ux * uz + s * uy
            M[1, 0], M[1, 1], M[1, 2] = t * ux * uy + s * uz, co + t * uy * uy, t * uy * uz - s * ux
            M[2, 0], M[2, 1], M[2, 2] = t * ux * uz - s * uy, t * uy * uz + s * ux, co + t * uz * uz
            for r in range(3):
                for k in range(3):
                    oR[j, r, k] = A[r, 0] * M[0, k] + A[r, 1] * M[1, k] + A[r, 2] * M[2, k]
        else:  # prismatic
            for r in range(3):
                op[j, r] += th * (A[r, 0] * ux + A[r, 1] * uy + A[r, 2] * uz)
                for k in range(3):
                    oR[j, r, k] = A[r, k]
    for g in range(gjoint.shape[0]):
        P = oR[gjoint[g]]
        pp = op[gjoint[g]]
        for r in range(3):
            for k in range(3):
                Rs[g, r, k] = P[r, 0] * gR[g, 0, k] + P[r, 1] * gR[g, 1, k] + P[r, 2] * gR[g, 2, k]
            cs[g, r] = pp[r] + P[r, 0] * gp[g, 0] + P[r, 1] * gp[g, 1] + P[r, 2] * gp[g, 2]


@njit(cache=True)
def _capsule_segments(Rs, cs, seg_local):
    """End points (n, 6) of the enclosing capsules' segments, posed by (Rs, cs)."""
    n = Rs.shape[0]
    seg = np.empty((n, 6))
    for g in range(n):
        for e in range(2):
            for r in range(3):
                seg[g, 3 * e + r] = (cs[g, r] + Rs[g, r, 0] * seg_local[g, e, 0] + Rs[g, r, 1] * seg_local[g, e, 1]
                                     + Rs[g, r, 2] * seg_local[g, e, 2])
    return seg


# ------------------------------------------------- hand geometry vs convex hull
@njit(cache=True, inline="always")
def _hull_support(P, adj_start, adj, seeds, h, dx, dy, dz):
    """Index of a vertex of the hull maximising d . x: steepest ascent over the
    vertex graph (exact: see :func:`_bounded_hull`), from the best of vertex h
    and the seed vertices (the supports of a fixed set of directions, so that
    a turn of d costs a few steps, not a walk across the hull)."""
    best = P[h, 0] * dx + P[h, 1] * dy + P[h, 2] * dz
    for k in range(seeds.shape[0]):
        j = seeds[k]
        s = P[j, 0] * dx + P[j, 1] * dy + P[j, 2] * dz
        if s > best:
            best = s
            h = j
    while True:
        nb = h
        for k in range(adj_start[h], adj_start[h + 1]):
            j = adj[k]
            s = P[j, 0] * dx + P[j, 1] * dy + P[j, 2] * dz
            if s > best:
                best = s
                nb = j
        if nb == h:
            return h
        h = nb


@njit(cache=True, inline="always")
def _core_support(kind, R, c, prm, sg, dx, dy, dz):
    """Support point in direction d of the primitive (box, cylinder) or of its
    core (sphere: the centre; capsule: the segment sg)."""
    if kind == _K_SPHERE:
        return c[0], c[1], c[2]
    if kind == _K_CAPSULE:
        if (sg[3] - sg[0]) * dx + (sg[4] - sg[1]) * dy + (sg[5] - sg[2]) * dz >= 0.0:
            return sg[3], sg[4], sg[5]
        return sg[0], sg[1], sg[2]
    return _support(kind, R, c, prm, dx, dy, dz)


@njit(cache=True)
def _gjk_hull(kind, R, c, prm, sg, best, P, adj_start, adj, seeds, hints, g, Y, t9):
    """GJK distance from the primitive (or its core, see _core_support) to the
    hull, to _GJK_TOL; 0 if they intersect; a value >= best (a lower bound) as
    soon as the distance is known to be >= best; -1 if GJK did not converge in
    _GJK_MAX_ITER iterations.  hints[g]: the hull's support vertex, updated."""
    h = hints[g]
    vx, vy, vz = c[0] - P[h, 0], c[1] - P[h, 1], c[2] - P[h, 2]
    n = 0
    lb = 0.0
    for _it in range(_GJK_MAX_ITER):
        vv = vx * vx + vy * vy + vz * vz
        if vv <= 1e-28:
            hints[g] = h
            return 0.0
        px, py, pz = _core_support(kind, R, c, prm, sg, -vx, -vy, -vz)
        h = _hull_support(P, adj_start, adj, seeds, h, vx, vy, vz)
        wx, wy, wz = px - P[h, 0], py - P[h, 1], pz - P[h, 2]
        vw = vx * wx + vy * wy + vz * wz
        nv = math.sqrt(vv)
        lb = max(lb, vw / nv)  # the distance is >= v.w / |v| for every iterate
        if lb >= best:
            hints[g] = h
            return lb  # lower bound already >= best
        if nv - lb <= _GJK_TOL:
            hints[g] = h
            return nv
        Y[n, 0], Y[n, 1], Y[n, 2] = wx, wy, wz
        n, vx, vy, vz = _simplex_closest(Y, n + 1, t9)
        if n == 4:
            hints[g] = h
            return 0.0
    hints[g] = h
    return -1.0


@njit(cache=True)
def _inner_depth(planes, centre, dirs, cstart, ceps, cminb, c):
    """min over the facet planes of b - n . c (for c inside the hull: its
    distance to the boundary).  The planes are grouped by the nearest
    direction d_k to their normal, |n - d_k| <= eps_k; with u = c - centre,
    b - n . c >= min_k(b - n . centre) - d_k . u - eps_k |u| bounds a whole group,
    so groups are scanned in the order of that bound until it passes the best."""
    ux, uy, uz = c[0] - centre[0], c[1] - centre[1], c[2] - centre[2]
    nu = math.sqrt(ux * ux + uy * uy + uz * uz)
    m = dirs.shape[0]
    lb = np.empty(m)
    for k in range(m):
        lb[k] = cminb[k] - (dirs[k, 0] * ux + dirs[k, 1] * uy + dirs[k, 2] * uz) - ceps[k] * nu
    best = np.inf
    for k in np.argsort(lb):
        if lb[k] >= best:
            break
        for f in range(cstart[k], cstart[k + 1]):
            best = min(best, planes[f, 3] - planes[f, 0] * c[0] - planes[f, 1] * c[1] - planes[f, 2] * c[2])
    return best


@njit(cache=True)
def _links_hull_distance(kinds, Rs, cs, prms, seg, rhos, limit, P, adj_start, adj, seeds, planes, clusters,
                         bmin, bmax, hints, out):
    """Distance of each primitive to the convex hull into ``out``: exact when
    below ``limit``, else ``limit`` (the distance is >= limit); minus the
    penetration depth for an intersecting sphere.  Returns a status per
    geometry: 1 where the caller must ask coal (a GJK that did not converge, or
    a non-primitive geometry), 2 for an intersecting box, cylinder or capsule
    core (out = 0: coal's EPA gives the depth), else 0."""
    n = kinds.shape[0]
    status = np.zeros(n, np.int64)
    Y = np.empty((4, 3))
    t9 = np.empty(9)
    centre, dirs, cstart, ceps, cminb = clusters
    for g in range(n):
        kind = kinds[g]
        if kind == _K_OTHER:
            status[g] = 1
            continue
        R = Rs[g]
        c = cs[g]
        prm = prms[g]
        sg = seg[g]
        rho = rhos[g]
        ax, ay, az, bx, by, bz = sg[0], sg[1], sg[2], sg[3], sg[4], sg[5]
        sx, sy, sz = bx - ax, by - ay, bz - az
        lb = _node_bound(bmin, bmax, min(ax, bx) - rho, min(ay, by) - rho, min(az, bz) - rho,
                         max(ax, bx) + rho, max(ay, by) + rho, max(az, bz) + rho,
                         ax, ay, az, sx, sy, sz, sx * sx + sy * sy + sz * sz, rho)
        if kind == _K_BOX:
            lb = max(lb, _obb_aabb_gap(R, c, prm, bmin, bmax))
        if lb >= limit:
            out[g] = limit
            continue
        core = kind == _K_SPHERE or kind == _K_CAPSULE
        r = rho if core else 0.0
        d = _gjk_hull(kind, R, c, prm, sg, limit + r, P, adj_start, adj, seeds, hints, g, Y, t9)
        if d < 0.0:  # GJK did not converge: coal decides
            status[g] = 1
        elif d > 0.0:
            out[g] = min(d - r, limit)
        elif kind == _K_SPHERE:  # centre inside: depth below the facet planes
            out[g] = -(r + max(_inner_depth(planes, centre, dirs, cstart, ceps, cminb, c), 0.0))
        else:
            out[g] = 0.0
            status[g] = 2
    return status


# ------------------------------------------------- hand geometry vs triangle mesh
# Exact distance from a primitive hand geometry (sphere, capsule, cylinder, box) to a
# triangle mesh, with an AABB tree of the mesh (handplanner._mesh_kernels.build_bvh).
# Each primitive G is enclosed in a capsule cap(S, rho) (segment S, radius rho; equal
# to G for a sphere or a capsule), so dist(S, T) - rho <= dist(G, T) for every
# triangle T.  That bound prunes tree nodes and triangles; it is exact for a sphere
# and a capsule, and for a cylinder (radius rho) whenever a closest pair of (S, T)
# has its point strictly inside S (the offset by rho perpendicular to the axis then
# lands on the lateral surface).  Otherwise (boxes, cylinder caps) GJK on the
# primitive and the triangle decides, to 1e-9 m; for boxes, separating-axis gaps
# (box axes, world axes, triangle normal) tighten the bounds.
_K_SPHERE, _K_CYLINDER, _K_BOX, _K_CAPSULE, _K_OTHER = 0, 1, 2, 3, -1
_GJK_TOL = 1e-9  # m: GJK stops when its upper and lower bounds are this close
_GJK_MAX_ITER = 128


@njit(cache=True, inline="always")
def _clamp01(x):
    return 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)


@njit(cache=True, inline="always")
def _seg_seg2(p1x, p1y, p1z, q1x, q1y, q1z, p2x, p2y, p2z, q2x, q2y, q2z):
    """Squared distance of segments p1q1 and p2q2 and the parameter on the first
    (Ericson, Real-Time Collision Detection 5.1.9)."""
    d1x, d1y, d1z = q1x - p1x, q1y - p1y, q1z - p1z
    d2x, d2y, d2z = q2x - p2x, q2y - p2y, q2z - p2z
    rx, ry, rz = p1x - p2x, p1y - p2y, p1z - p2z
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    if a <= 1e-30 and e <= 1e-30:
        s = 0.0
        t = 0.0
    elif a <= 1e-30:
        s = 0.0
        t = _clamp01(f / e)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= 1e-30:
            t = 0.0
            s = _clamp01(-c / a)
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            denom = a * e - b * b
            s = _clamp01((b * f - c * e) / denom) if denom > 1e-14 * a * e else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = _clamp01(-c / a)
            elif t > 1.0:
                t = 1.0
                s = _clamp01((b - c) / a)
    dx = p1x + d1x * s - (p2x + d2x * t)
    dy = p1y + d1y * s - (p2y + d2y * t)
    dz = p1z + d1z * s - (p2z + d2z * t)
    return dx * dx + dy * dy + dz * dz, s


@njit(cache=True, inline="always")
def _seg_tri(ax, ay, az, bx, by, bz, t):
    """Distance from segment ab to triangle t (9 floats) and the parameter in [0, 1]
    of a closest point on ab (0 when they intersect, at the crossing)."""
    Ax, Ay, Az = t[0], t[1], t[2]
    e1x, e1y, e1z = t[3] - Ax, t[4] - Ay, t[5] - Az
    e2x, e2y, e2z = t[6] - Ax, t[7] - Ay, t[8] - Az
    nx = e1y * e2z - e1z * e2y
    ny = e1z * e2x - e1x * e2z
    nz = e1x * e2y - e1y * e2x
    da = (ax - Ax) * nx + (ay - Ay) * ny + (az - Az) * nz
    db = (bx - Ax) * nx + (by - Ay) * ny + (bz - Az) * nz
    if da * db <= 0.0 and da != db:
        s = da / (da - db)
        px, py, pz = ax + s * (bx - ax), ay + s * (by - ay), az + s * (bz - az)
        inside = True
        for k in range(3):
            ux, uy, uz = t[3 * k], t[3 * k + 1], t[3 * k + 2]
            k2 = (k + 1) % 3
            vx, vy, vz = t[3 * k2] - ux, t[3 * k2 + 1] - uy, t[3 * k2 + 2] - uz
            wx, wy, wz = px - ux, py - uy, pz - uz
            cx = vy * wz - vz * wy
            cy = vz * wx - vx * wz
            cz = vx * wy - vy * wx
            if cx * nx + cy * ny + cz * nz < 0.0:
                inside = False
                break
        if inside:
            return 0.0, s
    qx, qy, qz, _r = _mk._closest_on_triangle(ax, ay, az, t)
    best = (qx - ax) ** 2 + (qy - ay) ** 2 + (qz - az) ** 2
    best_s = 0.0
    qx, qy, qz, _r = _mk._closest_on_triangle(bx, by, bz, t)
    d2 = (qx - bx) ** 2 + (qy - by) ** 2 + (qz - bz) ** 2
    if d2 < best:
        best = d2
        best_s = 1.0
    for k in range(3):
        k2 = (k + 1) % 3
        d2, s = _seg_seg2(ax, ay, az, bx, by, bz, t[3 * k], t[3 * k + 1], t[3 * k + 2],
                          t[3 * k2], t[3 * k2 + 1], t[3 * k2 + 2])
        if d2 < best:
            best = d2
            best_s = s
    return math.sqrt(best), best_s


@njit(cache=True, inline="always")
def _support(kind, R, c, prm, dx, dy, dz):
    """Support point of the primitive (pose R, c; parameters prm) in direction d."""
    lx = R[0, 0] * dx + R[1, 0] * dy + R[2, 0] * dz
    ly = R[0, 1] * dx + R[1, 1] * dy + R[2, 1] * dz
    lz = R[0, 2] * dx + R[1, 2] * dy + R[2, 2] * dz
    if kind == _K_BOX:
        x = prm[0] if lx >= 0.0 else -prm[0]
        y = prm[1] if ly >= 0.0 else -prm[1]
        z = prm[2] if lz >= 0.0 else -prm[2]
    else:  # cylinder (radius prm[0], half length prm[1]); spheres and capsules need no GJK
        rr = math.sqrt(lx * lx + ly * ly)
        if rr > 0.0:
            x = prm[0] * lx / rr
            y = prm[0] * ly / rr
        else:
            x = 0.0
            y = 0.0
        z = prm[1] if lz >= 0.0 else -prm[1]
    return (c[0] + R[0, 0] * x + R[0, 1] * y + R[0, 2] * z,
            c[1] + R[1, 0] * x + R[1, 1] * y + R[1, 2] * z,
            c[2] + R[2, 0] * x + R[2, 1] * y + R[2, 2] * z)


@njit(cache=True)
def _simplex_closest(Y, n, t9):
    """Closest point to the origin of the simplex Y[:n]; Y reduced in place to the
    smallest sub-simplex holding it.  Returns (n, vx, vy, vz); n == 4 means the
    origin is inside the tetrahedron."""
    if n == 1:
        return 1, Y[0, 0], Y[0, 1], Y[0, 2]
    if n == 2:
        ex, ey, ez = Y[1, 0] - Y[0, 0], Y[1, 1] - Y[0, 1], Y[1, 2] - Y[0, 2]
        ee = ex * ex + ey * ey + ez * ez
        u = -(Y[0, 0] * ex + Y[0, 1] * ey + Y[0, 2] * ez) / ee if ee > 0.0 else 0.0
        if u <= 0.0:
            return 1, Y[0, 0], Y[0, 1], Y[0, 2]
        if u >= 1.0:
            Y[0, :] = Y[1, :]
            return 1, Y[0, 0], Y[0, 1], Y[0, 2]
        return 2, Y[0, 0] + u * ex, Y[0, 1] + u * ey, Y[0, 2] + u * ez
    if n == 3:
        for i in range(3):
            for k in range(3):
                t9[3 * i + k] = Y[i, k]
        qx, qy, qz, reg = _mk._closest_on_triangle(0.0, 0.0, 0.0, t9)
        return _reduce_tri(Y, 0, 1, 2, reg), qx, qy, qz
    # tetrahedron: the origin is inside unless it is beyond some face
    faces = ((0, 1, 2, 3), (0, 1, 3, 2), (0, 2, 3, 1), (1, 2, 3, 0))
    best = np.inf
    bi = -1
    breg = 0
    bx = by = bz = 0.0
    inside = True
    for f in range(4):
        i, j, k, l = faces[f]
        e1x, e1y, e1z = Y[j, 0] - Y[i, 0], Y[j, 1] - Y[i, 1], Y[j, 2] - Y[i, 2]
        e2x, e2y, e2z = Y[k, 0] - Y[i, 0], Y[k, 1] - Y[i, 1], Y[k, 2] - Y[i, 2]
        nx = e1y * e2z - e1z * e2y
        ny = e1z * e2x - e1x * e2z
        nz = e1x * e2y - e1y * e2x
        so = -(Y[i, 0] * nx + Y[i, 1] * ny + Y[i, 2] * nz)
        sl = (Y[l, 0] - Y[i, 0]) * nx + (Y[l, 1] - Y[i, 1]) * ny + (Y[l, 2] - Y[i, 2]) * nz
        if not (so * sl > 0.0):
            inside = False
        for q in range(3):
            t9[q] = Y[i, q]
            t9[3 + q] = Y[j, q]
            t9[6 + q] = Y[k, q]
        qx, qy, qz, reg = _mk._closest_on_triangle(0.0, 0.0, 0.0, t9)
        d2 = qx * qx + qy * qy + qz * qz
        if d2 < best:
            best = d2
            bi = f
            breg = reg
            bx, by, bz = qx, qy, qz
    if inside:
        return 4, 0.0, 0.0, 0.0
    i, j, k, _l = faces[bi]
    return _reduce_tri(Y, i, j, k, breg), bx, by, bz


@njit(cache=True, inline="always")
def _reduce_tri(Y, i, j, k, reg):
    """Keep in Y the vertices of triangle (Y[i], Y[j], Y[k]) of feature ``reg``."""
    if reg == _mk.FACE:
        keep = (i, j, k)
        m = 3
    elif reg == _mk.VA:
        keep = (i, i, i)
        m = 1
    elif reg == _mk.VB:
        keep = (j, j, j)
        m = 1
    elif reg == _mk.VC:
        keep = (k, k, k)
        m = 1
    elif reg == _mk.EAB:
        keep = (i, j, j)
        m = 2
    elif reg == _mk.EBC:
        keep = (j, k, k)
        m = 2
    else:
        keep = (k, i, i)
        m = 2
    a0, a1, a2 = Y[keep[0], 0], Y[keep[0], 1], Y[keep[0], 2]
    b0, b1, b2 = Y[keep[1], 0], Y[keep[1], 1], Y[keep[1], 2]
    c0, c1, c2 = Y[keep[2], 0], Y[keep[2], 1], Y[keep[2], 2]
    Y[0, 0], Y[0, 1], Y[0, 2] = a0, a1, a2
    Y[1, 0], Y[1, 1], Y[1, 2] = b0, b1, b2
    Y[2, 0], Y[2, 1], Y[2, 2] = c0, c1, c2
    return m


@njit(cache=True)
def _gjk_triangle(kind, R, c, prm, t, best, Y, t9):
    """GJK distance from the primitive to triangle t (0 if they intersect); returns
    a value >= best (a lower bound) as soon as the distance is known to be >= best."""
    vx, vy, vz = c[0] - t[0], c[1] - t[1], c[2] - t[2]
    n = 0
    for _it in range(_GJK_MAX_ITER):
        vv = vx * vx + vy * vy + vz * vz
        if vv <= 1e-28:
            return 0.0
        px, py, pz = _support(kind, R, c, prm, -vx, -vy, -vz)
        # triangle support in direction v
        s0 = t[0] * vx + t[1] * vy + t[2] * vz
        s1 = t[3] * vx + t[4] * vy + t[5] * vz
        s2 = t[6] * vx + t[7] * vy + t[8] * vz
        m = 0 if (s0 >= s1 and s0 >= s2) else (1 if s1 >= s2 else 2)
        wx, wy, wz = px - t[3 * m], py - t[3 * m + 1], pz - t[3 * m + 2]
        vw = vx * wx + vy * wy + vz * wz
        nv = math.sqrt(vv)
        if vw > 0.0 and vw >= best * nv:
            return vw / nv  # lower bound already >= best
        if vv - vw <= _GJK_TOL * nv:
            return nv
        Y[n, 0], Y[n, 1], Y[n, 2] = wx, wy, wz
        n, vx, vy, vz = _simplex_closest(Y, n + 1, t9)
        if n == 4:
            return 0.0
    return math.sqrt(vx * vx + vy * vy + vz * vz)


@njit(cache=True, inline="always")
def _node_bound(bmin, bmax, lox, loy, loz, hix, hiy, hiz, ax, ay, az, sx, sy, sz, ss, rho):
    """Lower bound of the distance from the capsule (segment a + u s, radius rho,
    AABB lo..hi) to the box bmin..bmax: the larger of the AABB-AABB distance and
    the distance from the segment to the box's circumscribed sphere, minus rho."""
    d2 = 0.0
    if hix < bmin[0]:
        d2 += (bmin[0] - hix) ** 2
    elif lox > bmax[0]:
        d2 += (lox - bmax[0]) ** 2
    if hiy < bmin[1]:
        d2 += (bmin[1] - hiy) ** 2
    elif loy > bmax[1]:
        d2 += (loy - bmax[1]) ** 2
    if hiz < bmin[2]:
        d2 += (bmin[2] - hiz) ** 2
    elif loz > bmax[2]:
        d2 += (loz - bmax[2]) ** 2
    mx = 0.5 * (bmin[0] + bmax[0])
    my = 0.5 * (bmin[1] + bmax[1])
    mz = 0.5 * (bmin[2] + bmax[2])
    hr = 0.5 * math.sqrt((bmax[0] - bmin[0]) ** 2 + (bmax[1] - bmin[1]) ** 2 + (bmax[2] - bmin[2]) ** 2)
    u = _clamp01(((mx - ax) * sx + (my - ay) * sy + (mz - az) * sz) / ss) if ss > 0.0 else 0.0
    lb2 = math.sqrt((ax + u * sx - mx) ** 2 + (ay + u * sy - my) ** 2 + (az + u * sz - mz) ** 2) - hr - rho
    return max(math.sqrt(d2), lb2)


@njit(cache=True, inline="always")
def _obb_aabb_gap(R, c, hs, bmin, bmax):
    """Separating-axis lower bound of the distance between the box (pose R, c,
    half sides hs) and the axis-aligned box bmin..bmax: the largest gap between
    their projections on the world axes and on the box's axes."""
    gap = 0.0
    for k in range(3):
        e = abs(R[k, 0]) * hs[0] + abs(R[k, 1]) * hs[1] + abs(R[k, 2]) * hs[2]
        g = max(bmin[k] - (c[k] + e), (c[k] - e) - bmax[k])
        if g > gap:
            gap = g
    for j in range(3):
        ax, ay, az = R[0, j], R[1, j], R[2, j]
        m = 0.5 * ((bmin[0] + bmax[0]) * ax + (bmin[1] + bmax[1]) * ay + (bmin[2] + bmax[2]) * az)
        rad = 0.5 * (abs(ax) * (bmax[0] - bmin[0]) + abs(ay) * (bmax[1] - bmin[1]) + abs(az) * (bmax[2] - bmin[2]))
        cc = c[0] * ax + c[1] * ay + c[2] * az
        g = max((m - rad) - (cc + hs[j]), (cc - hs[j]) - (m + rad))
        if g > gap:
            gap = g
    return gap


@njit(cache=True, inline="always")
def _obb_tri_gap(R, c, hs, t):
    """Separating-axis lower bound of the distance between the box and triangle t,
    on the box's axes and the triangle's normal."""
    gap = 0.0
    for j in range(3):
        ax, ay, az = R[0, j], R[1, j], R[2, j]
        p0 = t[0] * ax + t[1] * ay + t[2] * az
        p1 = t[3] * ax + t[4] * ay + t[5] * az
        p2 = t[6] * ax + t[7] * ay + t[8] * az
        cc = c[0] * ax + c[1] * ay + c[2] * az
        g = max(min(p0, p1, p2) - (cc + hs[j]), (cc - hs[j]) - max(p0, p1, p2))
        if g > gap:
            gap = g
    e1x, e1y, e1z = t[3] - t[0], t[4] - t[1], t[5] - t[2]
    e2x, e2y, e2z = t[6] - t[0], t[7] - t[1], t[8] - t[2]
    nx = e1y * e2z - e1z * e2y
    ny = e1z * e2x - e1x * e2z
    nz = e1x * e2y - e1y * e2x
    nn = math.sqrt(nx * nx + ny * ny + nz * nz)
    if nn > 0.0:
        nx, ny, nz = nx / nn, ny / nn, nz / nn
        rad = (abs(nx * R[0, 0] + ny * R[1, 0] + nz * R[2, 0]) * hs[0]
               + abs(nx * R[0, 1] + ny * R[1, 1] + nz * R[2, 1]) * hs[1]
               + abs(nx * R[0, 2] + ny * R[1, 2] + nz * R[2, 2]) * hs[2])
        g = abs((c[0] - t[0]) * nx + (c[1] - t[1]) * ny + (c[2] - t[2]) * nz) - rad
        if g > gap:
            gap = g
    return gap


@njit(cache=True)
def _links_mesh_distance(kinds, Rs, cs, prms, seg, rhos, todo, limit, tris,
                         node_min, node_max, node_left, node_right, node_start, node_count):
    """Distance of each primitive ``todo[g]`` to the mesh, exact when below
    ``limit[g]``; otherwise ``limit[g]`` (the distance is then >= limit[g]).

    kinds (n,), Rs (n, 3, 3) and cs (n, 3) poses in the mesh frame, prms (n, 3)
    (sphere: r; cylinder/capsule: r, half length; box: half sides), seg (n, 6)
    and rhos (n,) the enclosing capsules.
    """
    n = kinds.shape[0]
    out = np.full(n, np.nan)
    stack = np.empty(256, dtype=np.int64)
    stack_lb = np.empty(256)
    Y = np.empty((4, 3))
    t9 = np.empty(9)
    for g in range(n):
        if not todo[g]:
            continue
        kind = kinds[g]
        R = Rs[g]
        c = cs[g]
        prm = prms[g]
        ax, ay, az, bx, by, bz = seg[g, 0], seg[g, 1], seg[g, 2], seg[g, 3], seg[g, 4], seg[g, 5]
        rho = rhos[g]
        lox, loy, loz = min(ax, bx) - rho, min(ay, by) - rho, min(az, bz) - rho
        hix, hiy, hiz = max(ax, bx) + rho, max(ay, by) + rho, max(az, bz) + rho
        sx, sy, sz = bx - ax, by - ay, bz - az
        ss = sx * sx + sy * sy + sz * sz
        best = limit[g]
        stack[0] = 0
        stack_lb[0] = -np.inf
        sp = 1
        while sp > 0:
            sp -= 1
            node = stack[sp]
            if stack_lb[sp] >= best:
                continue
            cnt = node_count[node]
            if cnt > 0:
                st = node_start[node]
                for i in range(st, st + cnt):
                    tr = tris[i]
                    D, s = _seg_tri(ax, ay, az, bx, by, bz, tr)
                    d = D - rho
                    if d >= best:
                        continue
                    if kind == _K_BOX and _obb_tri_gap(R, c, prm, tr) >= best:
                        continue
                    if kind == _K_BOX or (kind == _K_CYLINDER and not (0.0 < s < 1.0)):
                        d = _gjk_triangle(kind, R, c, prm, tr, best, Y, t9)
                    if d < best:
                        best = d
                if best <= 0.0:
                    break  # touching or crossing the surface: no need for the minimum
            else:
                l = node_left[node]
                r = node_right[node]
                lb_l = _node_bound(node_min[l], node_max[l], lox, loy, loz, hix, hiy, hiz,
                                   ax, ay, az, sx, sy, sz, ss, rho)
                lb_r = _node_bound(node_min[r], node_max[r], lox, loy, loz, hix, hiy, hiz,
                                   ax, ay, az, sx, sy, sz, ss, rho)
                if kind == _K_BOX:
                    lb_l = max(lb_l, _obb_aabb_gap(R, c, prm, node_min[l], node_max[l]))
                    lb_r = max(lb_r, _obb_aabb_gap(R, c, prm, node_min[r], node_max[r]))
                # push the farther child first: the nearer is searched first
                if lb_l < lb_r:
                    far, far_lb, near, near_lb = r, lb_r, l, lb_l
                else:
                    far, far_lb, near, near_lb = l, lb_l, r, lb_r
                if far_lb < best:
                    stack[sp] = far
                    stack_lb[sp] = far_lb
                    sp += 1
                if near_lb < best:
                    stack[sp] = near
                    stack_lb[sp] = near_lb
                    sp += 1
        out[g] = best
    return out



def _parse_urdf(urdf: Path):
    """Joint tree ``{joint: (parent_link, child_link)}``, mimic joints
    ``{joint: (followed_joint, multiplier, offset)}`` and link names, read from the URDF XML
    with errors that name the file (Pinocchio's would not)."""
    try:
        root = ET.parse(urdf).getroot()
    except ET.ParseError as exc:
        raise HandDescriptionError(f"{urdf}: malformed URDF (XML error: {exc})") from exc
    if root.tag != "robot":
        raise HandDescriptionError(f"{urdf}: malformed URDF (root element is <{root.tag}>, not <robot>)")
    links = {l.get("name") for l in root.findall("link")}
    joints, mimics = {}, {}
    for j in root.findall("joint"):
        name = j.get("name")
        p, c = j.find("parent"), j.find("child")
        if p is None or c is None or p.get("link") not in links or c.get("link") not in links:
            raise HandDescriptionError(f"{urdf}: malformed URDF (joint {name!r} has a missing or unknown parent/child link)")
        joints[name] = (p.get("link"), c.get("link"))
        m = j.find("mimic")
        if m is not None:
            mimics[name] = (m.get("joint"), float(m.get("multiplier", 1.0)), float(m.get("offset", 0.0)))
    for name, (src, _m, _o) in mimics.items():
        if src not in joints:
            raise HandDescriptionError(f"{urdf}: mimic joint {name!r} follows unknown joint {src!r}")
    return joints, mimics, links
