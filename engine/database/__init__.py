"""The motion database: a store searched through a codeword index kept equal to it.

* :mod:`.api` — :class:`MotionDatabase` (the library API, a facade over the modules below);
* :mod:`.query` — :class:`QueryRequest` (a query's options, checked once), its execution,
  :class:`Hit`, :class:`QueryResult`;
* :mod:`.sources` — :class:`SourceFile`: where a stored motion's file comes from;
* :mod:`.info` — the summary ``biped info`` prints;
* :mod:`.writes` — the one write path: motions and files encoded for the database's state, then committed;
* :mod:`.index_cache` — the index lifecycle (load, save, rebuild, freshness) and the one place
  where index-layer errors become engine errors;
* :mod:`.calibration` — ``radius = "auto"``;
* :mod:`.check` — ``biped check``: consistency check and repair, all through the store.
"""

from engine.database.api import MotionDatabase, read_stored, stored_preset
from engine.database.check import CheckReport, Finding, check_database
from engine.ingest.encoding import MAX_ABS_STATE, motion_content_hash
from engine.database.query import Hit, QueryRequest, QueryResult
from engine.database.sources import SourceFile

__all__ = ["MAX_ABS_STATE", "CheckReport", "Finding", "Hit", "MotionDatabase", "QueryRequest", "QueryResult", "SourceFile", "check_database",
           "motion_content_hash", "read_stored", "stored_preset"]
