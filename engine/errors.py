"""The project's own exception family.

Every error a user can cause (bad input, bad configuration, a broken or busy database) is a
:class:`MotionError`. The command line turns one into a single line on stderr and exit code 2
(input, usage or configuration) or 1 (a run that failed); library callers can catch the
specific subclass. Subclasses also derive from the closest built-in type so that generic
``except ValueError`` code keeps working.
"""

from __future__ import annotations


class MotionError(Exception):
    """Base of every error raised on purpose by this project."""

    exit_code = 2


class InvalidMotionError(MotionError, ValueError):
    """A motion that cannot be used: empty, wrong shape, NaN or infinite values."""


class QueryError(InvalidMotionError):
    """A query option that is not valid; the message names it and its value."""


class SkeletonError(MotionError, ValueError):
    """A skeleton definition that is inconsistent (unknown parent, cycle, bad axes)."""


class SkeletonMismatchError(MotionError, ValueError):
    """A motion whose skeleton or feature layout does not match the database's."""


class UnknownMotionError(MotionError, KeyError):
    """A motion id that is not in the database."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else "unknown motion"


class FormatError(MotionError, ValueError):
    """A motion file that cannot be read; the message names the file and line."""


class ConfigError(MotionError, ValueError):
    """A configuration value or key that is not valid; the message lists valid ones."""


class UnknownBackendError(ConfigError):
    """A search back-end name that is not registered."""


class BackendUnavailableError(MotionError, ImportError):
    """A registered back-end whose library cannot be imported."""


class MissingDependencyError(MotionError, ImportError):
    """An optional library a command needs (matplotlib for pictures) is not installed; the
    message says how to install it."""


class IndexFileError(MotionError):
    """An index file that is missing, corrupt, stale or from another database."""


class DatabaseError(MotionError):
    """A database file that cannot be used."""

    exit_code = 1


class DatabaseNotFoundError(DatabaseError, FileNotFoundError):
    """The database file does not exist (and creating it was not asked for); on a server, the
    database does not exist or holds no motion database yet."""

    exit_code = 2


class BadLocationError(DatabaseError):
    """A database location that cannot be used as given (a malformed ``postgresql://`` URL)."""

    exit_code = 2


class DatabaseUnreachableError(DatabaseError):
    """The database server cannot be reached (refused, unknown host, timed out, connection lost)."""


class DatabaseAuthError(DatabaseError):
    """The database server refused the login (unknown role, wrong or missing password)."""

    exit_code = 2


class NotADatabaseError(DatabaseError):
    """The file exists but is not a motion database (or is corrupt)."""

    exit_code = 2


class SchemaVersionError(DatabaseError):
    """The database was written by a newer (or unknown) version of the schema."""

    exit_code = 2


class DuplicateMotionError(MotionError):
    """A motion whose content hash is stored already (perhaps by another writer a moment ago):
    nothing was stored; :attr:`motion_id` is the stored one."""

    def __init__(self, message: str, motion_id: int) -> None:
        super().__init__(message)
        self.motion_id = motion_id


class SourceUnavailableError(MotionError, FileNotFoundError):
    """A motion's source file cannot be handed out: its bytes were not kept in the database and
    it names no file (a generated clip, an upload to the server), or the file at its recorded
    path is gone (HTTP 404 from ``biped serve``)."""


class SourceChangedError(SourceUnavailableError):
    """A motion's source file cannot be handed out: its bytes were not kept and the file at its
    recorded path holds other bytes now (HTTP 410 from ``biped serve``)."""


class DatabaseBusyError(DatabaseError):
    """Another process holds the write lock longer than the configured wait."""


class CorruptDatabaseError(DatabaseError):
    """SQLite reports the database file as damaged (a malformed page): nothing is read from or
    written to it; ``biped check`` says what is damaged."""

    exit_code = 2


class DatabaseReadOnlyError(DatabaseError):
    """A write to a database that this process may only read (the file, or the folder that
    must hold its write-ahead log, is not writable): nothing was changed."""


class WorkerDiedError(MotionError, RuntimeError):
    """Issue 18: the worker process (or Ray task) that was reading a file died before it
    answered (killed, out of memory, a crash): that file is not stored; the other files go on."""

    exit_code = 1
