"""``biped check DB``: the store's integrity check and the database's own consistency checks,
reported as problems and notes; ``--repair`` fixes what it can (``--dry-run`` only says what).
It works on the database itself: no session is opened and no index is built first."""

from __future__ import annotations

import argparse

from engine.cli.output import print_json
from engine.cli.parser import common_options, database_command, one_line
from engine.errors import MotionError

_DESCRIPTION = one_line("""
Run the store's integrity check (SQLite's, or PostgreSQL's schema and constraints) and the
database's own consistency checks (whole motions, no orphan rows, array shapes and dtypes, codebook
parameters, index files current and equal to the database by content) and report problems and notes.
--repair quantizes broken codebooks again, removes motions that cannot be made whole and orphan
rows, rebuilds index files, and checks again. Exit code 0 when no problem is left, 1 when some is
(notes, such as a stale index that the next open rebuilds, do not count), 2 when DB is not a motion
database.
""")


def define_parsers(commands) -> None:
    check = database_command(commands, "check", help="check a database and its index files; --repair fixes what it can",
                             description=_DESCRIPTION)
    check.add_argument("--repair", action="store_true", help="fix what can be fixed, saying what was done")
    check.add_argument("--dry-run", action="store_true",
                       help="with --repair: print what the repair would do, and change nothing")
    check.add_argument("--json", action="store_true", help="print the report as JSON")
    common_options(check)


def run(args: argparse.Namespace, settings) -> int:
    """Check (and with --repair, repair) the database; exit code 1 while a problem is left."""
    from engine.database import check_database

    if args.dry_run and not args.repair:
        raise MotionError("--dry-run goes with --repair: biped check DB --repair --dry-run")
    report = check_database(args.db, repair=args.repair, settings=settings,
                            backends=(args.backend,) if args.backend else (), dry_run=args.dry_run)
    if args.json:
        print_json(report.to_dict())
    else:
        _print_report(report, repaired=args.repair)
    return 0 if report.healthy else 1


def _print_report(report, repaired: bool) -> None:
    """The report as a user reads it: a summary line, each finding and action, then the verdict."""
    integrity = "ok" if report.integrity == ["ok"] else "FAILED"
    print(f"{report.path}: {report.motions} motion(s), {report.codewords} codeword(s), generation {report.generation};"
          f" {report.system} integrity check {integrity}")
    for finding in report.findings:
        print(f"{finding.severity}: {finding.message}")
    for action in report.actions:
        print(f"{'repair (dry run)' if report.dry_run else 'repair'}: {action}")
    if report.dry_run:
        print("dry run: nothing was changed")
    elif repaired:
        for finding in report.problems:
            print(f"still a problem: {finding.message}")
    problems = len(report.problems)
    if not problems:
        print("healthy" + (" after repair" if repaired and report.actions else ""))
    else:
        hint = "" if repaired else f"; to fix what can be fixed: biped check {report.path} --repair"
        print(f"{problems} problem(s){hint}")
