"""Parallel verification: :func:`handplanner.simulate.simulate`'s grasps spread over processes.

``simulate(grasps, workers=k)`` runs here: ``k`` spawned worker processes
(no fork of MuJoCo, numba or Pinocchio state), each given the distinct
objects and hands once (objects pickled, hands as their
:class:`~handplanner.hand_ref.HandRef`, loaded and checked in the worker),
each compiling one :class:`~handplanner.mujoco_scene.Scene` per hand and
object it meets. Grasps go out in chunks of up to CHUNK and their results
come back in order. A grasp's simulation depends only on the grasp, its scene's model and
the arguments (every grasp starts from ``mj_resetData``), so the results are
those of a serial run; only ``elapsed`` differs. The convex decompositions
are made (or read from the cache) in the calling process first, so that
workers never decompose the same mesh twice.
"""

from __future__ import annotations

import multiprocessing
import pickle
import tempfile
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Callable, Sequence

from .errors import SimulationError
from .mujoco_scene import Scene, SimulationOptions, object_parts

GUARD = ("simulate(workers=k) spawns worker processes, which import the main script again: a script that "
         "uses workers must keep its top-level code under 'if __name__ == \"__main__\":' (multiprocessing's "
         "'safe importing of the main module')")

#: The worker process's objects, hands, scenes and arguments (set by _init).
_STATE: dict = {}


#: Grasps sent to a worker at once (at most).
CHUNK = 8

#: Compiled scenes kept at once, in a worker or a serial run (a database's
#: objects come one after another; a scene holds its MuJoCo model and data).
SCENES_KEPT = 4


def cached_scene(scenes: dict, key, build) -> Scene:
    """``scenes[key]``, built by ``build()`` when missing; the oldest of
    more than SCENES_KEPT is dropped."""
    if key not in scenes:
        if len(scenes) >= SCENES_KEPT:
            scenes.pop(next(iter(scenes)))
        scenes[key] = build()
    return scenes[key]


def _init(path: str) -> None:
    from .hand import Hand
    from .hand_ref import HandRef

    with open(path, "rb") as fh:
        objects, hands, simulate_one, scene_kwargs, grasp_kwargs = pickle.load(fh)
    _STATE.clear()
    _STATE.update(objects=objects, hands=[Hand.from_ref(HandRef.from_dict(h)) for h in hands], scenes={},
                  simulate_one=simulate_one, scene_kwargs=scene_kwargs, grasp_kwargs=grasp_kwargs)


def _run(task: tuple[int, int, object]):
    oi, hi, grasp = task
    scene = cached_scene(_STATE["scenes"], (oi, hi),
                         lambda: Scene(_STATE["hands"][hi], _STATE["objects"][oi], **_STATE["scene_kwargs"]))
    return _STATE["simulate_one"](grasp, scene=scene, **_STATE["grasp_kwargs"])


def run(items: Sequence[tuple[object, object, object]], workers: int, simulate_one: Callable, scene_kwargs: dict,
        grasp_kwargs: dict, progress: Callable | None = None) -> list:
    """Simulate ``items`` ((grasp, object, hand) each) in ``workers``
    processes: ``simulate_one(grasp, scene=..., **grasp_kwargs)`` (a
    module-level function, :func:`handplanner.simulate.simulate_grasp`) of
    each, in order. ``scene_kwargs`` go to ``Scene`` (mass, options);
    ``progress(i, grasp, result)`` is called here, in order."""
    if getattr(multiprocessing.current_process(), "_inheriting", False):
        # a spawned worker re-running an unguarded script: stop here, before
        # a pool of its own (which would hang this worker and its parent)
        raise SimulationError(GUARD)
    objects = list({id(o): o for _, o, _ in items}.values())  # the distinct ones, in order
    hands = list({id(h): h for _, _, h in items}.values())
    oidx = {id(o): i for i, o in enumerate(objects)}
    hidx = {id(h): i for i, h in enumerate(hands)}
    tasks = [(oidx[id(o)], hidx[id(h)], g) for g, o, h in items]
    opt = scene_kwargs.get("options") or SimulationOptions()
    for o in objects:  # decomposed (or read from the cache) once, here
        object_parts(o, opt)
    ctx = multiprocessing.get_context("spawn")
    out: list = []
    # the workers' data through a file, not the spawn pipe: Python writes a
    # process's start-up data to its pipe while it holds the pipe's other
    # end, so more than the pipe's 64 kB to a worker that died starting
    # (an unguarded script) would block here for ever
    with tempfile.NamedTemporaryFile(prefix="handplanner-sim-", suffix=".pickle") as fh:
        pickle.dump((objects, [h.ref.to_dict() for h in hands], simulate_one, scene_kwargs, grasp_kwargs), fh)
        fh.flush()
        _pool_run(ctx, fh.name, workers, tasks, items, out, progress)
    return out


def _pool_run(ctx, path: str, workers: int, tasks: list, items, out: list, progress) -> None:
    try:
        with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init, initargs=(path,)) as pool:
            # grasps go out in chunks: a 6-direction test is short next to
            # the round trip of one task
            chunk = max(1, min(CHUNK, len(tasks) // (4 * workers)))
            for r in pool.map(_run, tasks, chunksize=chunk):
                out.append(r)
                if progress is not None:
                    progress(len(out) - 1, items[len(out) - 1][0], r)
    except (BrokenProcessPool, BrokenPipeError, EOFError) as exc:
        raise SimulationError(
            f"simulate(workers={workers}): a worker process died after {len(out)} of {len(tasks)} grasps "
            f"({type(exc).__name__}: {exc}); {GUARD}, or the machine ran out of memory") from None
