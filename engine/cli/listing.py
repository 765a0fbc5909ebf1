"""``biped list``, ``biped info`` and ``biped remove``: the stored motions, a database's counts
and settings, and deleting one motion."""

from __future__ import annotations

import argparse

from engine.cli.output import print_csv, print_json, print_table
from engine.cli.parser import common_options, database_command
from engine.database import MotionDatabase


def define_parsers(commands) -> None:
    listing = database_command(commands, "list", help="list the stored motions")
    listing.add_argument("--label", help="only the motions with this label")
    shown = listing.add_mutually_exclusive_group()
    shown.add_argument("--json", action="store_true")
    shown.add_argument("--csv", action="store_true", help="CSV: a header row, then one row a motion")
    common_options(listing)

    info = database_command(commands, "info", help="counts, layout and settings of a database")
    info.add_argument("--json", action="store_true")
    common_options(info)

    remove = database_command(commands, "remove", help="delete a motion")
    remove.add_argument("id", type=int, metavar="ID")
    common_options(remove)


def run_list(db: MotionDatabase, args: argparse.Namespace) -> int:
    from engine.store import shown_text

    rows = db.list()
    if args.label is not None:
        rows = [r for r in rows if r.label == args.label]
    if args.csv:
        print_csv(["id", "name", "label", "keyframes", "codewords", "file", "added_at"],
                  [[r.id, r.name, r.label, r.n_keyframes, r.n_codewords, shown_text(r.file), r.added_at] for r in rows])
        return 0
    if args.json:  # a file name that is not UTF-8 is shown with \xNN escapes, as in the table
        print_json([{**r.__dict__, "file": shown_text(r.file)} for r in rows])
        return 0
    print_table(["id", "name", "label", "keyframes", "codewords", "file"],
                [[str(r.id), r.name, r.label, str(r.n_keyframes), str(r.n_codewords), shown_text(r.file)] for r in rows])
    return 0


def run_info(db: MotionDatabase, args: argparse.Namespace) -> int:
    import json

    info = db.info()
    if args.json:
        print_json(info)
        return 0
    for key, value in info.items():
        print(f"{key:12} {json.dumps(value) if isinstance(value, (dict, list)) else value}")
    return 0


def run_remove(db: MotionDatabase, args: argparse.Namespace) -> int:
    db.remove(args.id)
    print(f"removed motion {args.id}")
    return 0
