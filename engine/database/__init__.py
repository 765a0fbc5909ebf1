"""The motion database: a store searched through a codeword index kept equal to it.

* :mod:`.api` — :class:`MotionDatabase`, :class:`Hit`, :class:`QueryResult`, :class:`SourceFile` (the library API);
* :mod:`.writes` — the one write path: motions and files encoded for the database's state, then committed;
* :mod:`.index_cache` — the index lifecycle (load, save, rebuild, freshness) and the one place
  where index-layer errors become engine errors;
* :mod:`.calibration` — ``radius = "auto"``;
* :mod:`.check` — ``biped check``: consistency check and repair, all through the store.
"""

from engine.database.api import Hit, MotionDatabase, QueryResult, SourceFile, read_stored, stored_preset
from engine.database.check import CheckReport, Finding, check_database
from engine.ingest.encoding import MAX_ABS_STATE, motion_content_hash

__all__ = ["MAX_ABS_STATE", "CheckReport", "Finding", "Hit", "MotionDatabase", "QueryResult", "SourceFile", "check_database",
           "motion_content_hash", "read_stored", "stored_preset"]
