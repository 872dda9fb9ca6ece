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

import hashlib
import itertools
import math
import os
from functools import cached_property
from pathlib import Path
from typing import Mapping

import numpy as np
import pinocchio as pin

from handplanner.description import DESCRIPTION_FILE, is_partial, known_hands, read_description, robots_dir
from handplanner.errors import HandDescriptionError, InputError
from handplanner.fingers import Finger, Preshape
from handplanner.geometry_kinematics import geometry_kinematics
from handplanner.hand_ref import HandRef
from handplanner.urdf import package_share, read_urdf_tree

_LIMIT_TOL = 1e-9
#: Joint stiffness of the impedance controller of a hand whose description
#: gives none [N m / rad]: a hand-sized finger joint that deflects 0.2 rad
#: under 1 N m (a 10 N fingertip force 0.1 m from the joint).
DEFAULT_JOINT_STIFFNESS = 5.0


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
        tree, _, self._all_links = read_urdf_tree(self.urdf_path)
        self._links = {j: (v["parent"], v["child"]) for j, v in tree.items()}
        self._mimics = {j: v["mimic"] for j, v in tree.items() if v["mimic"] is not None}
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
        #: Preload of a grasp's squeeze [N]: its largest contact force (the
        #: description's ``squeeze_force``, default half ``max_finger_force``).
        self.squeeze_force: float = self._positive(desc.get("squeeze_force", 0.5 * self.max_finger_force),
                                                   "squeeze_force")
        if self.squeeze_force > self.max_finger_force:
            raise self._err(f"squeeze_force {self.squeeze_force} N exceeds max_finger_force {self.max_finger_force} N")
        self.joint_stiffness: dict[str, float] = self._read_stiffness(desc.get("joint_stiffness"))
        effort = np.asarray(self.model.effortLimit, float)
        #: URDF effort limits by joint name [N m] (inf where the URDF gives none).
        self.torque_limits: dict[str, float] = {
            j: (float(effort[i]) if i < len(effort) and effort[i] > 0 and np.isfinite(effort[i]) else math.inf)
            for j, i in self._q_index.items()
        }
        self.fingers: tuple[Finger, ...] = self._read_fingers(desc.get("fingers"))
        #: The opposing finger (the description's ``thumb``, default the
        #: finger named "thumb"), or None for a hand without one.
        self.thumb: str | None = desc.get("thumb", "thumb" if any(f.name == "thumb" for f in self.fingers) else None)
        if self.thumb is not None and self.thumb not in {f.name for f in self.fingers}:
            raise self._err(f"thumb {self.thumb!r} is not one of the fingers {[f.name for f in self.fingers]}")
        self._tip_ids = [self._tip_centre_frame(f) for f in self.fingers]
        self.data = self.model.createData()  # (after the tip centre frames)
        self._check_coupled(desc.get("coupled", {}))
        self.collision_model: pin.GeometryModel = self._load_geometry(pin.GeometryType.COLLISION)
        self._visual_model: pin.GeometryModel | None = None
        self._setup_self_collision(desc.get("self_collision", {}))
        self._preshapes = self._read_preshapes(desc.get("preshapes"))

    # ------------------------------------------------------------------ loading
    @classmethod
    def load(cls, name_or_path: str | os.PathLike) -> "Hand":
        """Load a hand by name (a subfolder of :func:`robots_dir`), from a path
        to a description file or to the folder that holds one, or from a
        bare URDF (a path ending in ``.urdf``: :meth:`from_urdf`, with the
        ``hand.toml`` beside it laid over the generated description when
        that file describes this URDF)."""
        text = str(name_or_path)
        path = Path(text).expanduser()
        if path.suffix.lower() == ".urdf":
            beside = path.parent / DESCRIPTION_FILE
            written = read_description(beside) if beside.is_file() else {}
            if not (isinstance(written.get("urdf"), str) and (beside.parent / written["urdf"]).resolve() == path.resolve()):
                return cls.from_urdf(path)
            path, desc = beside, written  # the description of this URDF: complete, or completed from it
        else:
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
            desc = read_description(path)
        if is_partial(desc) and isinstance(desc.get("urdf"), str):
            # a description of a few values: the rest is generated from its URDF
            return cls._generated_from(path.parent / desc["urdf"], desc, path.resolve())
        return cls(path.resolve(), desc)

    @classmethod
    def from_urdf(cls, urdf_path: str | os.PathLike, overrides: Mapping | str | os.PathLike | None = None) -> "Hand":
        """A hand from its URDF alone: the description is generated
        (:func:`handplanner.describe.describe_urdf`: fingers, tips, thumb,
        approach, closing directions, preshapes), and ``overrides`` (a
        description dict, or the path of a hand.toml) is laid over it
        (:func:`handplanner.description.merge_description`: what it gives wins).
        With overrides from a file, that file is the hand's description
        path (its :class:`HandRef` reloads it); dict overrides are not on
        disk, so such a hand's reference refuses to load."""
        urdf = Path(urdf_path).expanduser()
        if overrides is None or isinstance(overrides, Mapping):
            return cls._generated_from(urdf, None if overrides is None else dict(overrides), urdf.resolve())
        where = Path(overrides).expanduser().resolve()
        return cls._generated_from(urdf, read_description(where), where)

    @classmethod
    def _generated_from(cls, urdf: Path, written: dict | None, description_path: Path) -> "Hand":
        """The generated description of ``urdf`` with ``written`` laid over it."""
        from handplanner.describe import describe_urdf
        from handplanner.description import merge_description

        if not urdf.is_file():
            raise HandDescriptionError(f"URDF file {urdf} does not exist")
        desc = describe_urdf(urdf)
        if written is not None:
            written = {k: v for k, v in written.items() if k != "urdf"}  # (the URDF is this one)
            desc = merge_description(desc, written)
        desc["urdf"] = str(urdf.resolve())
        hand = cls(description_path, desc)
        hand._generated = True
        return hand

    def _err(self, msg: str) -> HandDescriptionError:
        return HandDescriptionError(f"{self.description_path}: {msg}")

    def _resolve_urdf(self, desc: dict) -> tuple[Path, list[str]]:
        urdf = desc.get("urdf")
        base = self.description_path.parent
        dirs = [str(base)]
        if isinstance(urdf, str):
            path = (base / urdf).resolve()
        elif isinstance(urdf, dict) and "package" in urdf and "path" in urdf:
            share = package_share(str(urdf["package"]))
            path = share / str(urdf.get("share_subdir", urdf["package"])) / str(urdf["path"])
            dirs.append(str(share))
        else:
            raise self._err(
                "'urdf' must be a path relative to the description file, or a table "
                "{ package = <pip distribution>, path = <path under share/<package>> }"
            )
        if not path.is_file():
            raise self._err(f"URDF file {path} does not exist")
        # package://NAME/... resolves under any folder above the URDF too
        dirs += [str(p) for p in path.parents]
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

    def _read_stiffness(self, raw) -> dict[str, float]:
        """``joint_stiffness``: one value for every joint or a table by joint
        name [N m / rad] (unlisted joints take :data:`DEFAULT_JOINT_STIFFNESS`)."""
        if raw is None:
            return {j: DEFAULT_JOINT_STIFFNESS for j in self.joint_names}
        if isinstance(raw, dict):
            unknown = sorted(set(raw) - set(self.joint_names))
            if unknown:
                raise self._err(f"joint_stiffness: unknown joints {unknown}; the hand's joints are {list(self.joint_names)}")
            return {j: self._positive(raw.get(j, DEFAULT_JOINT_STIFFNESS), f"joint_stiffness.{j}") for j in self.joint_names}
        k = self._positive(raw, "joint_stiffness")
        return {j: k for j in self.joint_names}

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
            offset = f.get("tip_offset", (0.0, 0.0, 0.0))
            try:
                offset = tuple(float(x) for x in np.asarray(offset, float).reshape(3))
            except (TypeError, ValueError):
                raise self._err(f"finger {name!r}: tip_offset must be a 3-vector [m], got {offset!r}") from None
            if not all(math.isfinite(x) for x in offset):
                raise self._err(f"finger {name!r}: tip_offset must be finite, got {offset!r}")
            abduction = f.get("abduction", next((j for j in joints if "abduction" in j), None))
            if abduction is not None and abduction not in joints:
                raise self._err(f"finger {name!r}: abduction joint {abduction!r} is not one of its joints {list(joints)}")
            out.append(Finger(name, joints, tip, float(r), pad, lengths, length_from, offset, abduction))
        used = [j for f in out for j in f.joints]
        dup = sorted({j for j in used if used.count(j) > 1})
        if dup:
            raise self._err(f"joints {dup} belong to more than one finger")
        return tuple(out)

    def _tip_centre_frame(self, f: Finger) -> int:
        """The frame at finger f's sphere centre: its tip frame, or (a
        ``tip_offset``) a frame added there, "<finger>_tip_centre"."""
        fid = self.model.getFrameId(f.tip_frame)
        if not any(f.tip_offset):
            return fid
        fr = self.model.frames[fid]
        placement = fr.placement * pin.SE3(np.eye(3), np.asarray(f.tip_offset, float))
        return self.model.addFrame(pin.Frame(f"{f.name}_tip_centre", fr.parentJoint, fid, placement,
                                             pin.FrameType.OP_FRAME))

    @property
    def description(self) -> dict:
        """The description this hand was built from (hand.toml schema; for a
        hand from :meth:`from_urdf`, the generated one with its overrides, and
        ``derived``: where the palm and tips came from). A copy."""
        import copy

        return copy.deepcopy(self._desc)

    @property
    def tip_frame_ids(self) -> tuple[int, ...]:
        """Pinocchio frame ids of the fingertip sphere centres, one per finger."""
        return tuple(self._tip_ids)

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
        q = self.as_q(q)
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
            kind = spec.get("kind", "power" if "power" in name.lower() else "precision")
            if kind not in ("precision", "power"):
                raise self._err(f"{where}: kind must be \"precision\" or \"power\", got {kind!r}")
            full_start = self.joint_values(self.neutral())
            full_start.update({j: float(v) for j, v in start.items()})
            full_closing = {j: int(closing.get(j, 0)) for j in self.joint_names}
            out[name] = Preshape(name, full_start, full_closing, self, kind)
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
        q0, d, finger_of = ps._closing_arrays
        if isinstance(t, Mapping):
            names = [f.name for f in self.fingers]
            unknown = set(t) - set(names)
            if unknown:
                raise InputError(f"close(): unknown fingers {sorted(unknown)}")
            t_other = max([float(v) for v in t.values()] or [0.0])
            t_finger = np.array([float(t.get(n, 0.0)) for n in names] + [t_other])
            t_joint = t_finger[finger_of]  # -1: the joints of no finger, t_other
        else:
            t_joint = float(t)
        return np.clip(q0 + d * t_joint, self.lower_q, self.upper_q)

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
        q = self.neutral() if base is None else self.as_q(base).copy()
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
        q = self.as_q(q)
        return {j: float(q[i]) for j, i in self._q_index.items()}

    def mimic_values(self, q: np.ndarray) -> dict[str, float]:
        """Values (rad) of the coupled (mimic) joints, derived from ``q``."""
        q = self.as_q(q)
        return {m: mult * float(q[self._q_index[src]]) + off for m, (src, mult, off) in self._mimics.items()}

    def joint_index(self, name: str) -> int:
        """Index of joint ``name`` in q (and in Jacobian columns)."""
        return self._q_index[name]

    def as_q(self, q) -> np.ndarray:
        """``q`` as a configuration vector (Pinocchio order): a dict of joint
        values by name, or a vector of shape (nq,) checked."""
        if isinstance(q, Mapping):
            return self.configuration(q)
        q = np.asarray(q, dtype=float)
        if q.shape != (self.model.nq,):
            raise InputError(f"q must have shape ({self.model.nq},), got {q.shape}")
        return q

    # --------------------------------------------------------------- kinematics
    def fingertip_frames(self, q, transform_hand_to_world: pin.SE3 | None = None) -> list[pin.SE3]:
        """Pose of each fingertip frame (sphere centre) in the world."""
        q = self.as_q(q)
        pin.forwardKinematics(self.model, self.data, q)
        T = transform_hand_to_world if transform_hand_to_world is not None else pin.SE3.Identity()
        return [T * pin.updateFramePlacement(self.model, self.data, fid) for fid in self._tip_ids]

    def fingertip_positions(self, q, transform_hand_to_world: pin.SE3 | None = None) -> np.ndarray:
        """Centres of the fingertip spheres in the world, shape (n_fingers, 3), m."""
        q = self.as_q(q)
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
        q = self.as_q(q)
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)
        J = np.array(
            [pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3] for fid in self._tip_ids]
        )
        if transform_hand_to_world is not None:
            J = np.einsum("ij,fjk->fik", transform_hand_to_world.rotation, J)
        return J

    def contact_jacobians(self, q, points: np.ndarray, links, transform_hand_to_world: pin.SE3 | None = None) -> np.ndarray:
        """Positional Jacobians of contact points, shape (k, 3, nv).

        ``points`` (k, 3) are in the world frame of ``transform_hand_to_world``
        (default the hand's root frame), each fixed to link ``links[i]`` (a
        link name, or a finger name for that finger's fingertip). With
        ``(v_o, w)`` the LOCAL_WORLD_ALIGNED Jacobian of the link's joint, a
        point ``p`` moves with ``J_p = J_v - [p - o]_x J_w``; rotated into the
        world, ``J_w = R_hw J_p``. Column k is joint ``joint_names[k]`` (mimic
        joints folded in), so the joint torques that make the fingers push
        forces ``f_i`` (world frame, on the object) are ``tau = sum_i J_i^T f_i``.
        """
        q = self.as_q(q)
        pts = np.asarray(points, float).reshape(-1, 3)
        links = list(links)
        if len(links) != len(pts):
            raise InputError(f"contact_jacobians: {len(pts)} points but {len(links)} links")
        T = transform_hand_to_world if transform_hand_to_world is not None else pin.SE3.Identity()
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)
        tip_of = {f.name: f.tip_frame for f in self.fingers}
        out = np.empty((len(pts), 3, model.nv))
        for i, (p, link) in enumerate(zip(pts, links)):
            frame = tip_of.get(link, link)
            if not model.existFrame(frame):
                raise InputError(f"contact_jacobians: {link!r} is neither a finger nor a link of hand {self.name!r}")
            joint = model.frames[model.getFrameId(frame)].parentJoint
            J = pin.getJointJacobian(model, data, joint, pin.LOCAL_WORLD_ALIGNED)
            p_h = T.rotation.T @ (p - T.translation)
            r = p_h - data.oMi[joint].translation
            Jp = J[:3] - np.cross(r[:, None], J[3:], axis=0)
            out[i] = T.rotation @ Jp
        return out

    def frame_placement(self, q, frame: str) -> pin.SE3:
        """Pose of URDF frame ``frame`` in the hand's root frame."""
        q = self.as_q(q)
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, self.model.getFrameId(frame))

    @cached_property
    def geometry_kinematics(self):
        """Arrays for :func:`handplanner._distance_kernels.fk_geometries`, or
        None when the model has a joint they cannot reproduce
        (:func:`handplanner.geometry_kinematics.geometry_kinematics`;
        computed once per hand)."""
        return geometry_kinematics(self.model, self.collision_model, self._mimics, self.lower_q, self.upper_q)

    @cached_property
    def finger_geometries(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For each collision geometry (computed once per hand): its finger's
        index (-1 for the palm), whether it is that finger's fingertip
        sphere, and whether it moves with the fingertip (the distal link,
        whose rim may meet a surface a fraction of a millimetre before the
        sphere does)."""
        model = self.model
        joint_finger = {}
        for k, f in enumerate(self.fingers):
            for j in f.joints:
                joint_finger[model.getJointId(j)] = k
        finger = np.full(len(self.collision_model.geometryObjects), -1)
        tip = np.zeros(len(finger), dtype=bool)
        tip_side = np.zeros(len(finger), dtype=bool)
        tips = {f.tip_frame: k for k, f in enumerate(self.fingers)}
        tip_joints = {model.frames[model.getFrameId(f.tip_frame)].parentJoint for f in self.fingers}
        for i, g in enumerate(self.collision_model.geometryObjects):
            j = g.parentJoint
            tip_side[i] = j in tip_joints
            while j > 0 and j not in joint_finger:
                j = model.parents[j]  # mimic (distal) joints hang below a finger joint
            finger[i] = joint_finger.get(j, -1)
            tip[i] = tips.get(self.geometry_links[i], -2) == finger[i]
        for a in (finger, tip, tip_side):
            a.setflags(write=False)
        return finger, tip, tip_side

    # ------------------------------------------------------------ identity
    def description_sha256(self) -> str:
        """Hex sha256 of the description file and the URDF, as they are on
        disk now; for a hand from :meth:`from_urdf`, of the URDF and the
        description it was given (generated, with any overrides)."""
        h = hashlib.sha256()
        if getattr(self, "_generated", False):
            import json

            h.update(Path(self.urdf_path).read_bytes())
            h.update(json.dumps({k: v for k, v in self._desc.items() if k not in ("urdf", "derived")},
                                sort_keys=True, default=str).encode())
            return h.hexdigest()
        for p in (self.description_path, self.urdf_path):
            h.update(Path(p).read_bytes())
        return h.hexdigest()

    @property
    def ref(self) -> HandRef:
        """This hand as a :class:`HandRef` (name, description path, sha256 of its files now)."""
        return HandRef(self.name, str(self.description_path), self.description_sha256())

    @classmethod
    def from_ref(cls, ref: HandRef) -> "Hand":
        """The hand a :class:`HandRef` names: from its ``description`` where
        that file exists here, else the known hand of its ``name`` (a
        worker's own installation).

        Raises :class:`HandDescriptionError` when its files are not the ones
        hashed (another description, a changed URDF or hand.toml).
        """
        found = Path(ref.description)
        hand = cls.load(found if found.exists() else ref.name)
        sha = hand.description_sha256()
        if sha != ref.sha256:
            raise HandDescriptionError(
                f"hand {ref.name!r} at {hand.description_path} has another description (sha256 {sha[:12]}... "
                f"!= {ref.sha256[:12]}...): its URDF or hand.toml is not the one planned with")
        return hand

    def __repr__(self) -> str:
        return f"Hand({self.name!r}, {len(self.fingers)} fingers, {len(self.joint_names)} joints)"
