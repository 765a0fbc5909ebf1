"""The shard actors of this process: started on free CPUs, and kept idle when their index is
dropped, for the next sharded index to reuse (a new actor costs a process).

Nothing here imports Ray until a shard is started: :func:`release_idle_shards` is a no-op in
a process that never started one.
"""

from __future__ import annotations

import gc
import math
import time

from indexes.errors import ShardUnavailableError
from indexes.sharded.cluster import connect, ray_module
from indexes.sharded.line import close_lines
from indexes.sharded.worker import ShardWorker

SHARD_START_S = 120.0
"""Seconds to wait for shard actors to start: a local worker starts in under a second, a
cluster node may first have to start Python and import numpy; beyond two minutes it is not coming."""
RELEASE_WAIT_S = 5.0
"""Seconds to wait for the CPUs of shards just given back: Ray frees a stopped actor's in well
under a second. Shards start only on CPUs free now (no waiting for a cluster to grow)."""

_idle: dict[float, list] = {}  # shard_cpus -> idle actors of a dropped index, reused by the next
_actor_class = None


def _take_idle(count: int, cpus: float) -> list:
    """Up to ``count`` idle shard actors of ``cpus`` CPUs, emptied and alive."""
    ray, taken, pool = ray_module(), [], _idle.get(cpus, [])
    while pool and len(taken) < count:
        actor = pool.pop()
        try:
            ray.get(actor.reset.remote(None), timeout=SHARD_START_S)
            taken.append(actor)
        except Exception:  # an idle shard that died meanwhile: start another
            pass
    return taken


def start_actors(count: int, cpus: float) -> list:
    """``count`` shard actors of ``cpus`` CPUs each: idle ones first, then new ones."""
    global _actor_class
    ray = connect()
    taken = _take_idle(count, cpus)
    if len(taken) < count:
        gc.collect()  # an index dropped inside a reference cycle (an exception's traceback) gives its shards back
        taken += _take_idle(count - len(taken), cpus)
    if len(taken) == count:
        return taken
    release_idle_shards()  # idle shards of other sizes hold CPUs the new ones may need
    needed = (count - len(taken)) * cpus
    total = ray.cluster_resources().get("CPU", 0.0)
    if needed > total + 1e-9:
        raise ShardUnavailableError(f"{count} shards of {cpus:g} CPU(s) need {count * cpus:g} CPUs; the Ray cluster"
                                    f" has {total:g} (lower shard_cpus or shards)")
    deadline = time.monotonic() + RELEASE_WAIT_S
    while ray.available_resources().get("CPU", 0.0) + 1e-9 < needed:
        if time.monotonic() > deadline:
            raise ShardUnavailableError(f"{count - len(taken)} more shard(s) of {cpus:g} CPU(s) need {needed:g} CPUs;"
                                        f" the Ray cluster has {ray.available_resources().get('CPU', 0.0):g} of"
                                        f" {total:g} free (other shards hold the rest: close indexes no longer used)")
        time.sleep(0.05)
    if _actor_class is None:
        _actor_class = ray.remote(max_restarts=0)(ShardWorker)
    fresh = [_actor_class.options(num_cpus=cpus).remote(max(1, math.floor(cpus))) for _ in range(count - len(taken))]
    ready, waiting = ray.wait([a.reset.remote(None) for a in fresh], num_returns=len(fresh), timeout=SHARD_START_S)
    if waiting:
        for actor in fresh + taken:
            ray.kill(actor)
        raise ShardUnavailableError(f"{len(waiting)} of {len(fresh)} shard actors did not start within"
                                    f" {SHARD_START_S:.0f} s ({cpus:g} CPUs each; the cluster has"
                                    f" {ray.available_resources().get('CPU', 0.0):g} free)")
    ray.get(ready)
    return taken + fresh


def release_idle_shards() -> None:
    """Stop the idle shards kept for reuse: they hold CPUs that Ray tasks of this process
    (a parallel ingest) would otherwise wait for. A no-op, without importing Ray, when none is idle."""
    if not any(_idle.values()):
        return
    ray = ray_module()
    for pool in _idle.values():
        for actor in pool:
            try:
                ray.kill(actor)
            except Exception:
                pass
        pool.clear()


def retire(actors: list, lines: list, cpus: float) -> None:
    """A dropped index's shards: their lines closed, emptied and kept for the next index."""
    close_lines(lines)
    try:
        ray = ray_module()
        if not ray.is_initialized():
            return
        for actor in actors:
            actor.reset.remote(None)
        _idle.setdefault(cpus, []).extend(actors)
    except Exception:  # interpreter shutdown, Ray gone: nothing to keep
        pass
    actors.clear()
