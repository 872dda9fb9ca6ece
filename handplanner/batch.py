"""Batch planning: one object as a task, and the executors that run tasks.

A task is ``plan_object(path, sha256, params)``: plan one mesh with the
build's parameters and return a plain, picklable dict (never raise: a broken
mesh or a planner error comes back as ``{"ok": False, "error": ...}``). The
result depends only on the file's content and the parameters (the seed is
:func:`object_seed` of the build seed and the file's sha256), so every
executor gives the same grasps.

The executors share one signature, ``run_*(tasks, params, store, ...)``:
they run every ``(path, sha256)`` of ``tasks`` and call ``store(result)`` in
the calling process as each result arrives (the database's single writer),
and return the tasks they could not run, as ``[(path, reason), ...]``
(a worker process that died, a lost cluster worker): those are not the
object's fault, so they are not recorded as failures and a re-run retries
them.

- :func:`run_serial`: in this process.
- :func:`run_processes`: a pool of spawned worker processes on this machine.
- :func:`run_dask`: a Dask distributed scheduler (``tcp://HOST:8786``, or a
  ``distributed.Client``); its workers must have handplanner installed and
  read the object files at the same paths. Each result is checked against
  the writer's view (handplanner version, hand description, file content)
  before it is stored.
"""

from __future__ import annotations

import hashlib
import os
import socket
import threading
import time
from typing import Any, Callable, Sequence

from .errors import InputError
from .hand_ref import HandRef

Task = tuple[str, str]  # (path, sha256 of the file)
Store = Callable[[dict], None]


class ClusterError(InputError):
    """The Dask scheduler cannot be reached, has no workers, or is not usable."""


def file_sha256(path: str | os.PathLike) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def object_seed(seed: int, sha256: str) -> int:
    """The planning seed of one object: a 63-bit integer derived from the
    build seed and the mesh file's sha256 (independent of order and worker)."""
    digest = hashlib.sha256(f"handplanner-db:{int(seed)}:{sha256}".encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1


def _version() -> str:
    from . import __version__

    return __version__


# Hands are loaded once per worker thread: a Hand keeps Pinocchio/coal data
# that one planning call mutates, and a Dask worker may run several threads.
_LOCAL = threading.local()


def worker_hand(ref: HandRef, hand=None):
    """The hand of ``ref`` for this thread: ``hand`` if given (already loaded
    by the caller), else the cached one while its files are unchanged, else
    loaded (and checked) by :meth:`Hand.from_ref`."""
    from .hand import Hand

    cache = getattr(_LOCAL, "hands", None)
    if cache is None:
        cache = _LOCAL.hands = {}
    if hand is None and ref in cache:
        try:
            if cache[ref].description_sha256() == ref.sha256:
                return cache[ref]
        except OSError:
            pass  # moved or removed: load again (and report that)
    cache[ref] = hand if hand is not None else Hand.from_ref(ref)
    return cache[ref]


def _init_worker(hand: dict) -> None:
    worker_hand(HandRef.from_dict(hand))  # load once per worker process


def plan_object(path: str, sha256: str, params: dict) -> dict:
    """Plan one object; never raises (errors are returned).

    What is the worker's problem, not the object's (the package or the hand
    cannot be imported or loaded, the file cannot be read here or differs
    from the writer's, memory runs out) comes back with ``lost=True``: not
    recorded as a failure, so that a re-run retries it.
    """
    t0 = time.perf_counter()
    seed = object_seed(params["seed"], sha256)
    base = {"path": path, "sha256": sha256, "seed": seed, "version": _version(), "host": socket.gethostname()}

    def lost(message: str) -> dict:
        return {**base, "ok": False, "lost": True, "seconds": time.perf_counter() - t0, "error": message}

    try:
        from .objects import GraspObject
        from .planner import plan

        hand = worker_hand(HandRef.from_dict(params["hand"]))
    except Exception as exc:  # noqa: BLE001 - the worker's installation or hand files, not the object
        return lost(f"cannot load hand {params['hand']['name']!r} on {base['host']}: {type(exc).__name__}: {exc}")
    try:
        local_sha = file_sha256(path)
    except OSError as exc:
        return lost(f"{path}: not readable on {base['host']} ({exc.strerror or exc})")
    if local_sha != sha256:
        # this worker's copy is not the file the writer hashed
        return lost(f"{path}: the file on {base['host']} differs from the writer's (sha256 {local_sha[:12]}"
                    f"... != {sha256[:12]}...)")
    try:
        obj = GraspObject.load(path, scale=params["scale"])
        # the run's task space (a spec, or a stored space's dict): resolved on this object by plan()
        task = params.get("tws")
        kwargs = dict(time_budget=params["time"], seed=seed, mu=params["mu"], preshapes=params["preshapes"],
                      evaluations=params["evaluations"], rank_by="qm_bf" if task is None else task)
        table = params.get("on_table")
        if table is None:
            result = plan(obj, hand, params["grasps"], **kwargs)
            grasps, evaluated, valid, message = [g.to_dict() for g in result], result.evaluated, result.valid, \
                result.message
        else:  # on a table: each of the likeliest stable poses planned, the pose's grasps in rank order
            from .stable_poses import likeliest
            from .world import World

            grasps, evaluated, valid, messages = [], 0, 0, []
            for k in likeliest(obj.stable_poses(), table["coverage"], table["max_poses"]):
                world = World.on_table(obj, k)
                result = plan(obj, hand, params["grasps"], scene=world, approach=table.get("approach"), **kwargs)
                for g in result:
                    grasps.append({**g.to_dict(), "stable_pose": k, "stable_probability": world.stable_probability,
                                   "world": world.to_dict()})
                evaluated, valid = evaluated + result.evaluated, valid + result.valid
                if result.message:
                    messages.append(f"stable pose {k}: {result.message}")
            message = "; ".join(messages)
        info = {
            "name": obj.name, "mass": float(obj.mass), "volume": float(obj.volume),
            "center_of_mass": [float(v) for v in obj.center_of_mass],
            "inertia": [[float(v) for v in row] for row in obj.inertia],
            "extents": [float(v) for v in obj.extents], "mu": getattr(obj, "mu", None),
        }
        return {**base, "ok": True, "object": info, "grasps": grasps, "evaluated": evaluated, "valid": valid,
                "message": message, "seconds": time.perf_counter() - t0}
    except MemoryError:
        return lost(f"{path}: out of memory on {base['host']}")
    except Exception as exc:  # noqa: BLE001 - one object's failure must not stop the build
        return {**base, "ok": False, "error": f"{type(exc).__name__}: {exc}", "seconds": time.perf_counter() - t0}


def check_result(r: dict, params: dict) -> str | None:
    """Why a worker's result must not be stored (None if it may): another
    handplanner version on the worker, or what the worker reported as lost
    (another hand description, a file it could not read as the writer did)."""
    if r.get("lost"):
        return r["error"]
    if r.get("version") != params["version"]:
        return (f"{r['path']}: the worker on {r.get('host')} runs handplanner {r.get('version')}, "
                f"the writer {params['version']}")
    return None


# ---------------------------------------------------------------------------
# executors: run_*(tasks, params, store, ...) -> [(path, reason) not run]
# ---------------------------------------------------------------------------
def run_serial(tasks: Sequence[Task], params: dict, store: Store, hand=None) -> list[tuple[str, str]]:
    """Run the tasks one after another in this process (``hand``: the
    already loaded hand of ``params["hand"]``, to skip loading it again)."""
    if hand is not None:
        worker_hand(HandRef.from_dict(params["hand"]), hand)
    for path, sha in tasks:
        store(plan_object(path, sha, params))
    return []


def run_processes(tasks: Sequence[Task], params: dict, store: Store, workers: int) -> list[tuple[str, str]]:
    """Run the tasks in ``workers`` spawned processes of this machine."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    lost: list[tuple[str, str]] = []
    ctx = multiprocessing.get_context("spawn")  # no fork of numba/pinocchio state
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker,
                             initargs=(params["hand"],)) as pool:
        futures = {pool.submit(plan_object, path, sha, params): path for path, sha in tasks}
        try:
            for f in as_completed(futures):
                try:
                    r = f.result()
                except Exception as exc:  # noqa: BLE001 - a worker process died (e.g. out of memory)
                    lost.append((futures[f], f"worker process lost: {type(exc).__name__}: {exc}"))
                    continue
                store(r)
        except BaseException:
            for f in futures:
                f.cancel()
            raise
    return lost


def connect_dask(scheduler: Any, timeout: float = 10.0):
    """A ``distributed.Client`` for ``scheduler`` (an address such as
    ``tcp://HOST:8786``, or a Client, returned as is)."""
    try:
        from distributed import Client
    except ImportError:
        raise ClusterError("scheduler: a Dask cluster needs Dask distributed: pip install 'handplanner[cluster]'") from None
    if isinstance(scheduler, Client):
        return scheduler
    from distributed.comm.addressing import parse_address, parse_host_port

    address = str(scheduler)
    try:
        scheme, location = parse_address(address)
        host, port = parse_host_port(location) if scheme in ("tcp", "tls") else (None, None)
    except (ValueError, TypeError) as exc:
        raise ClusterError(f"scheduler={address!r}: not a Dask scheduler address such as tcp://HOST:8786 "
                           f"({exc})") from None
    if host is not None:
        # a plain socket first: a refused or unroutable address fails in
        # `timeout` without a half-made Client
        try:
            socket.create_connection((host, port), timeout=timeout).close()
        except OSError as exc:
            raise ClusterError(f"scheduler={address!r}: cannot connect to a Dask scheduler "
                               f"({exc.strerror or exc})") from None
    try:
        return Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ClusterError(f"scheduler={address!r}: cannot connect to a Dask scheduler ({exc})") from None


def run_dask(tasks: Sequence[Task], params: dict, store: Store, client: Any,
             worker_timeout: float = 120.0) -> list[tuple[str, str]]:
    """Run the tasks on a Dask distributed cluster (``client``: a
    ``distributed.Client``, see :func:`connect_dask`); results stream back
    here as they finish. Waits up to ``worker_timeout`` seconds for a first
    worker. Returns the tasks that were lost (a killed worker, a worker
    without handplanner).
    """
    from distributed import as_completed

    lost: list[tuple[str, str]] = []
    futures: dict = {}
    handled: set = set()
    try:
        try:
            client.wait_for_workers(1, timeout=worker_timeout)
        except TimeoutError:
            raise ClusterError(f"Dask scheduler {client.scheduler.address}: no worker joined within "
                               f"{worker_timeout:.0f} s") from None
        try:
            for path, sha in tasks:
                # pure=False: never reuse a result cached under the same arguments
                futures[client.submit(plan_object, path, sha, params, pure=False)] = path
            for f in as_completed(list(futures), loop=client.loop):
                try:
                    r = f.result()
                except (OSError, TimeoutError):
                    raise  # the scheduler is gone: below
                except Exception as exc:  # noqa: BLE001 - KilledWorker, a worker without handplanner, ...
                    lost.append((futures[f], f"Dask task lost: {type(exc).__name__}: {exc}"))
                    handled.add(f)
                    continue
                finally:
                    f.release()
                store(r)
                handled.add(f)
        except (OSError, TimeoutError) as exc:
            # what was stored stays stored; the rest is retried by a re-run
            lost.extend((p, f"Dask scheduler lost: {type(exc).__name__}: {exc}")
                        for f, p in futures.items() if f not in handled)
    finally:
        pending = [f for f in futures if not f.done()]
        if pending:
            try:
                client.cancel(pending)
            except Exception:  # noqa: BLE001 - the scheduler may be gone already
                pass
    return lost
