"""``biped init DB``: create an empty motion database under the settings the flags ask for."""

from __future__ import annotations

import argparse

from engine.cli.parser import common_options, database_command
from engine.database import MotionDatabase


def define_parsers(commands) -> None:
    init = database_command(commands, "init", help="create an empty motion database")
    common_options(init)


def run(args: argparse.Namespace, settings) -> int:
    with MotionDatabase.open(args.db, settings, create=True) as db:
        print(f"created {db.store.path}")  # a server URL without its password
    return 0
