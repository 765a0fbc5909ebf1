"""Exact search sharded over Ray actors: registered as the back-end ``sharded``.

* :mod:`~indexes.sharded.cluster`: starting or joining Ray (the project's one ``ray.init``);
* :mod:`~indexes.sharded.worker`: the shard, an actor holding an exact index of its part;
* :mod:`~indexes.sharded.pool`: the shard actors of this process, started and kept for reuse;
* :mod:`~indexes.sharded.driver`: :class:`~indexes.sharded.driver.ShardedIndex`, what the engine sees;
* :mod:`~indexes.sharded.wire`: a search's request and answer as bytes;
* :mod:`~indexes.sharded.line`: the TCP line that carries them to each shard.

Importing the package imports none of them, and none imports Ray until shards start.
"""
