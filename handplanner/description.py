"""Hand description files (``hand.toml``): reading, merging and writing.

A hand description says what a URDF cannot (fingers, fingertip spheres,
approach, preshapes, friction and force limits; the schema is
:mod:`handplanner.hand`'s). This module reads one with errors that name the
file (:func:`read_description`), tells a partial one (a few values laid over
a generated description, :func:`is_partial`), lays a written description
over a generated one (:func:`merge_description`) and writes one as TOML
(:func:`description_toml`); :func:`robots_dir` is where the known hands'
descriptions are. It imports no model code.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import numpy as np

from handplanner.errors import HandDescriptionError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["DESCRIPTION_FILE", "robots_dir", "known_hands", "read_description", "is_partial", "merge_description",
           "description_toml"]

#: The description file's name, beside the URDF or in a hand's folder.
DESCRIPTION_FILE = "hand.toml"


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


def read_description(path: Path) -> dict:
    """A hand description file's TOML, with errors that name the file."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except OSError as exc:
        raise HandDescriptionError(f"{path}: cannot read the hand description: {exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise HandDescriptionError(f"{path}: not valid TOML: {exc}") from exc


def is_partial(desc: dict) -> bool:
    """A description is partial (the rest is generated from its URDF,
    :meth:`Hand.from_urdf`) when it has no preshapes, no fingers, or a
    finger without its joints (a patch of a generated finger); a complete
    one with a missing or misspelt value is an error, not completed."""
    fingers = desc.get("fingers")
    return ("preshapes" not in desc or not isinstance(fingers, list) or not fingers
            or any(not isinstance(f, dict) or "joints" not in f for f in fingers))


def merge_description(generated: dict, written: dict) -> dict:
    """``generated`` with the values of a written description laid over it.

    Top-level values are replaced. ``preshapes`` are merged by name (a
    written preshape replaces the generated one of its name; new names are
    added). ``fingers``: when every written finger's name is a generated
    finger's, each patches that finger (its keys replace the generated
    ones); otherwise the written list replaces the generated one.
    A patched ``tip_frame`` drops the generated ``tip_offset`` and
    ``pad_direction``, patched ``joints`` the generated ``abduction``,
    ``link_lengths`` and ``length_from`` (unless the patch gives them).
    ``coupled`` and ``self_collision`` are replaced whole.
    """
    out = {k: v for k, v in generated.items() if k != "derived"}
    for key, value in written.items():
        if key == "preshapes" and isinstance(value, dict):
            merged = dict(out.get("preshapes", {}))
            merged.update(value)
            out["preshapes"] = merged
        elif key == "fingers" and isinstance(value, list):
            names = {f["name"] for f in out.get("fingers", [])}
            if value and all(isinstance(f, dict) and f.get("name") in names for f in value):
                patch = {f["name"]: f for f in value}
                merged_fingers = []
                for f in out["fingers"]:
                    p = patch.get(f["name"], {})
                    base = dict(f)
                    # values derived from a patched tip frame or joint list go with it
                    if "tip_frame" in p:
                        for k in ("tip_offset", "pad_direction"):
                            if k not in p:
                                base.pop(k, None)
                    if "joints" in p:
                        for k in ("abduction", "link_lengths", "length_from"):
                            if k not in p:
                                base.pop(k, None)
                    merged_fingers.append({**base, **p})
                out["fingers"] = merged_fingers
            else:
                out["fingers"] = value
        else:
            out[key] = value
    return out


def _toml_string(text: str) -> str:
    """A TOML basic string: quotes, backslashes and control characters
    escaped (\\uXXXX), every other character as it is."""
    out = []
    for ch in text:
        if ch in ('"', "\\"):
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_key(key: str) -> str:
    import re

    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else _toml_string(key)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        x = float(v)
        if not math.isfinite(x):
            raise HandDescriptionError(f"description_toml: a value {x} is not finite")
        return repr(x)
    if isinstance(v, str):
        return _toml_string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise HandDescriptionError(f"description_toml: cannot write {type(v).__name__} {v!r} as TOML")


def description_toml(desc: dict) -> str:
    """A description dict as ``hand.toml`` text (comments say what was
    derived; ``tomllib.loads`` of the text gives the dict back without them)."""
    derived = desc.get("derived", {})
    lines = [f"# Hand description generated from {desc.get('urdf')} by handplanner.describe",
             "# (edit and save as hand.toml beside the URDF: what it gives overrides the generated values)."]
    if derived:
        lines.append(f"# palm: link {derived.get('palm')!r}; palm joints (set by each preshape, not closing): "
                     f"{derived.get('palm_joints')}")
    scalars = [k for k, v in desc.items() if k != "derived" and not isinstance(v, dict)
               and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v))]
    for k in scalars:
        lines.append(f"{_toml_key(k)} = {_toml_value(desc[k])}")
    for f in desc.get("fingers", []):
        lines.append("")
        lines.append("[[fingers]]" + (f"  # tip sphere: {derived['tips'][f['name']]}"
                                       if f.get("name") in derived.get("tips", {}) else ""))
        for k, v in f.items():
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")

    def table(prefix: str, d: dict) -> None:
        flat = {k: v for k, v in d.items() if not isinstance(v, dict) or prefix == "coupled"}
        lines.append("")
        lines.append(f"[{prefix}]")
        for k, v in flat.items():
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
        for k, v in d.items():
            if isinstance(v, dict) and prefix != "coupled":
                table(f"{prefix}.{_toml_key(k)}", v)

    for k, v in desc.items():
        if k != "derived" and isinstance(v, dict):
            table(_toml_key(k), v)
    return "\n".join(lines) + "\n"
