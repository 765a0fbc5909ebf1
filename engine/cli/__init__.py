"""The ``biped`` command: create, fill, query and inspect a motion database.

Tables go to stdout, errors and progress to stderr. Exit codes: 0 success, 1 a run that
failed (e.g. the database is busy), 2 bad usage, configuration or input. ``--json`` prints
one JSON document instead of a table.

Each command is a module of this package with its parser (``define_parsers``) beside its
``run``; :func:`build_parser` assembles them and :func:`main` opens the database a command
works on, under its flags and the recipe the database records. A command's heavy imports
stay inside it, so that start-up stays quick.
"""

from __future__ import annotations

import argparse
from typing import Sequence

from engine.cli import add, check, init, listing, query, render, rig, serve, windows
from engine.cli.flag_settings import database_recipe, feature_overrides, stored_preset
from engine.cli.parser import Parser
from engine.cli.running import run_guarded
from engine.database import MotionDatabase
from engine.settings import load_settings
from engine.threads import limited

# in the order `biped --help` lists them
_COMMAND_MODULES = (init, add, query, render, windows, listing, rig, serve, check)

# commands that open no session: render reads a stored motion itself, rig a file only
_WITHOUT_DATABASE = {"render": render.run, "rig": rig.run}
# flags refused before any settings are read or any database opened
_FLAG_CHECKS = {"add": add.check_flags, "query": query.check_flags}
# commands that work on the database's location, not on an open session
_ON_LOCATION = {"init": init.run, "check": check.run}
# commands that run on an open database, under its recipe
_ON_DATABASE = {"add": add.run, "query": query.run, "list": listing.run_list, "info": listing.run_info,
                "remove": listing.run_remove, "windows": windows.run, "serve": serve.run}


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="biped", description="Retrieve biped motion clips by example.")
    parser.add_argument("--version", action="version", version=f"biped {_version()}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in _COMMAND_MODULES:
        module.define_parsers(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_guarded("biped", args.quiet, limited(lambda: _run(args)))


def _run(args: argparse.Namespace) -> int:
    if args.command in _WITHOUT_DATABASE:
        return _WITHOUT_DATABASE[args.command](args)
    if args.command in _FLAG_CHECKS:
        _FLAG_CHECKS[args.command](args)
    preset = stored_preset(args)
    settings = load_settings(args.config, backend=args.backend, preset=args.preset, database_preset=preset)
    if args.command in _ON_LOCATION:
        return _ON_LOCATION[args.command](args, load_settings(settings=settings, **feature_overrides(args)))
    with MotionDatabase.open(args.db, settings) as db:
        # the database's recipe under the flags: a flag or config key that asks for another is refused
        db.settings = load_settings(settings=settings, database_preset=preset,
                                    recorded=database_recipe(db), **feature_overrides(args))
        db.check_recipe()
        return _ON_DATABASE[args.command](db, args)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("biped-retrieval")
    except PackageNotFoundError:
        return "unknown"
