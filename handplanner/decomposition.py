"""Convex decomposition of object meshes for collision, cached on disk.

MuJoCo collides convex geometry: a non-convex object is split into convex
pieces by CoACD (the ``sim`` extra), once per mesh, threshold, seed and
CoACD version, and cached in :func:`cache_dir` by the mesh's hash.
"""

from __future__ import annotations

import hashlib
import logging
import os
import tempfile
import threading
import time
import zipfile
from pathlib import Path

import numpy as np

from .errors import SimulationError

__all__ = ["cache_dir", "mesh_hash", "convex_parts"]

log = logging.getLogger("handplanner")
#: Seconds between the progress lines of a running decomposition.
PROGRESS_EVERY = 30.0


def cache_dir() -> Path:
    """Where convex decompositions are cached: $HANDPLANNER_CACHE or
    ~/.cache/handplanner, subfolder ``coacd``."""
    base = os.environ.get("HANDPLANNER_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "handplanner")
    return Path(base) / "coacd"


def mesh_hash(vertices: np.ndarray, faces: np.ndarray) -> str:
    """sha256 of a mesh's float64 vertices [m] (scale included) and int64 faces."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(faces, dtype=np.int64).tobytes())
    return h.hexdigest()


def convex_parts(mesh, threshold: float = 0.05, seed: int = 0, name: str | None = None
                 ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Convex pieces (vertices [m], faces) of a watertight mesh for collision.

    A convex mesh is returned as it is; otherwise CoACD's decomposition
    (concavity ``threshold``, ``seed``), cached on disk by mesh hash,
    threshold and seed. Deterministic for a given seed. A decomposition
    (seconds to minutes) is announced on the ``handplanner`` logger (INFO,
    which the CLI prints), naming ``name`` and the cache, with a line every
    PROGRESS_EVERY seconds while it runs.
    """
    v = np.asarray(mesh.vertices, float)
    f = np.asarray(mesh.faces, np.int64)
    if getattr(mesh, "is_convex", False):
        return [(v, f)]
    # pinocchio before coacd: the first to load wins the symbols they share,
    # and with coacd's, Pinocchio's URDF parser reads "0.05" as "not a float"
    import pinocchio  # noqa: F401

    try:
        import coacd
    except ImportError:
        raise SimulationError(
            'the object is not convex and its convex decomposition needs CoACD: install the sim extra, '
            'pip install -e ".[sim]"') from None
    version = getattr(coacd, "__version__", None) or _dist_version("coacd")
    key = f"{mesh_hash(v, f)}-t{threshold:g}-s{seed}-coacd{version}"
    path = cache_dir() / f"{key}.npz"
    if path.is_file():
        try:
            with np.load(path) as z:
                n = int(z["n"])
                return [(z[f"v{i}"], z[f"f{i}"]) for i in range(n)]
        except (OSError, ValueError, KeyError, zipfile.BadZipFile):
            pass  # a damaged cache file: decompose again and replace it
    coacd.set_log_level("error")
    what = f"{name} ({len(f)} faces)" if name else f"the object ({len(f)} faces)"
    log.info("decomposing %s into convex parts with CoACD, once: cached in %s", what, path.parent)
    t0 = time.monotonic()
    done = threading.Event()

    def heartbeat() -> None:  # CoACD releases the GIL while it works
        while not done.wait(PROGRESS_EVERY):
            log.info("... still decomposing %s: %.0f s", what, time.monotonic() - t0)

    beat = threading.Thread(target=heartbeat, daemon=True)
    beat.start()
    try:
        parts = coacd.run_coacd(coacd.Mesh(v, f), threshold=float(threshold), seed=int(seed))
    finally:
        done.set()
    log.info("decomposed %s into %d convex parts in %.1f s", what, len(parts), time.monotonic() - t0)
    out = [(np.asarray(pv, float), np.asarray(pf, np.int64)) for pv, pf in parts]
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".tmp.npz", delete=False) as fh:
        np.savez(fh, n=len(out), **{f"v{i}": pv for i, (pv, _) in enumerate(out)},
                 **{f"f{i}": pf for i, (_, pf) in enumerate(out)})
    os.replace(fh.name, path)  # atomic: readers see the old file or the whole new one
    return out


def _dist_version(name: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return "unknown"
