"""Reading a URDF's joint tree, with errors that name the file and the joint.

:func:`read_urdf_tree` is what :class:`handplanner.hand.Hand` and
:mod:`handplanner.describe` read a URDF's structure with (Pinocchio's own
errors would not name the joint or link at fault); :func:`package_share`
finds the robot files of a cmeel-packaged distribution (example-robot-data).
This module imports no model code.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from handplanner.errors import HandDescriptionError

__all__ = ["read_urdf_tree", "package_share"]


def package_share(distribution: str) -> Path:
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


def _urdf_error(urdf: Path, msg: str) -> HandDescriptionError:
    return HandDescriptionError(f"{urdf}: {msg}")


def read_urdf_tree(urdf: Path) -> tuple[dict, dict, set[str]]:
    """Joints ``{name: {type, parent, child, mimic}}`` (mimic: None or
    (followed joint, multiplier, offset)), children ``{link: [joint, ...]}``
    and link names, read from the URDF's XML with errors that name the file
    and the joint or link (Pinocchio's would not): a tree of revolute,
    prismatic and fixed joints, each actuated one with finite limits and a
    non-zero axis, mimics of actuated joints."""
    try:
        root = ET.parse(urdf).getroot()
    except ET.ParseError as exc:
        raise _urdf_error(urdf, f"malformed URDF (XML error: {exc})") from exc
    except OSError as exc:
        raise _urdf_error(urdf, f"cannot read the URDF: {exc}") from exc
    if root.tag != "robot":
        raise _urdf_error(urdf, f"malformed URDF (root element is <{root.tag}>, not <robot>)")
    links = {l.get("name") for l in root.findall("link")}
    joints, children = {}, {l: [] for l in links}
    for j in root.findall("joint"):
        name, kind = j.get("name"), j.get("type")
        p, c = j.find("parent"), j.find("child")
        if p is None or c is None or p.get("link") not in links or c.get("link") not in links:
            raise _urdf_error(urdf, f"malformed URDF (joint {name!r} has a missing or unknown parent/child link)")
        if kind == "continuous":
            raise _urdf_error(urdf, f"joint {name!r} is continuous (it has no limits): a hand joint needs a range; "
                                    "make it revolute with <limit lower=... upper=...>, or fixed")
        if kind not in ("revolute", "prismatic", "fixed"):
            raise _urdf_error(urdf, f"joint {name!r} is of type {kind!r}: a hand has revolute, prismatic and fixed joints only")
        if name in joints:
            raise _urdf_error(urdf, f"malformed URDF (two joints are named {name!r})")
        m = j.find("mimic")
        if kind != "fixed" and m is None:  # (a mimic's range follows its joint's)
            lim = j.find("limit")
            if lim is None or lim.get("lower") is None or lim.get("upper") is None:
                raise _urdf_error(urdf, f"joint {name!r} ({kind}) has no <limit lower=... upper=...>")
            try:
                lower, upper = float(lim.get("lower")), float(lim.get("upper"))
            except ValueError:
                raise _urdf_error(urdf, f"joint {name!r}: its <limit> lower and upper must be numbers") from None
            if not (math.isfinite(lower) and math.isfinite(upper) and lower <= upper):
                raise _urdf_error(urdf, f"joint {name!r}: limits lower={lower} > upper={upper} (or not finite)")
            ax = j.find("axis")
            if ax is not None:
                try:
                    axis = np.array([float(v) for v in ax.get("xyz", "1 0 0").split()])
                except ValueError:
                    axis = np.zeros(0)
                if axis.shape != (3,) or not np.isfinite(axis).all() or np.linalg.norm(axis) < 1e-9:
                    raise _urdf_error(urdf, f"joint {name!r}: <axis xyz={ax.get('xyz')!r}> is not a non-zero 3-vector")
        try:
            mimic = None if m is None else (m.get("joint"), float(m.get("multiplier", 1.0)), float(m.get("offset", 0.0)))
        except ValueError:
            raise _urdf_error(urdf, f"joint {name!r}: malformed <mimic> (multiplier and offset must be numbers)") from None
        child = c.get("link")
        other = next((k for k, v in joints.items() if v["child"] == child), None)
        if other is not None:
            raise _urdf_error(urdf, f"malformed URDF: link {child!r} is the child of joints {other!r} and {name!r}")
        joints[name] = {"type": kind, "parent": p.get("link"), "child": child, "mimic": mimic}
        children[p.get("link")].append(name)
    for name, v in joints.items():
        if v["mimic"] is not None:
            src = v["mimic"][0]
            if src == name or src not in joints or joints[src]["type"] == "fixed" or joints[src]["mimic"] is not None:
                raise _urdf_error(urdf, f"mimic joint {name!r} follows {src!r}, which is not another actuated joint of the URDF")
    # a tree: every link reached once from a root (no loop)
    child_links = {v["child"] for v in joints.values()}
    seen, stack = set(), [l for l in links if l not in child_links]
    while stack:
        l = stack.pop()
        seen.add(l)
        stack += [joints[j]["child"] for j in children[l]]
    loop = sorted(links - seen)
    if loop:
        raise _urdf_error(urdf, f"malformed URDF: links {loop} are on a loop of joints (a URDF is a tree)")
    return joints, children, links
