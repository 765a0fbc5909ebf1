"""``biped windows DB``: turn on segment search by cutting the windows of every stored motion
that has none (docs/segments.md)."""

from __future__ import annotations

import argparse

from engine.cli.output import print_json
from engine.cli.parser import common_options, database_command, one_line
from engine.database import MotionDatabase

_DESCRIPTION = one_line("""
Turn on segment search (docs/segments.md): every stored motion that has no windows is cut into
overlapping windows, each with its own codebook, in one transaction; later adds window their motions
too. The window spec comes from --window/--hop, else [segments] in the config, else the defaults (2
s windows every 0.5 s); a database that has windows keeps its spec.
""")


def define_parsers(commands) -> None:
    windows = database_command(commands, "windows", description=_DESCRIPTION,
                               help="cut the windows of segment search for every stored motion that has none")
    windows.add_argument("--window", type=float, metavar="SECONDS", help="window length (default 2.0)")
    windows.add_argument("--hop", type=float, metavar="SECONDS", help="seconds between window starts (default 0.5)")
    windows.add_argument("--json", action="store_true", help="print the result as JSON")
    common_options(windows)


def run(db: MotionDatabase, args: argparse.Namespace) -> int:
    """Cut the windows of every stored motion that has none, under --window/--hop when given."""
    from dataclasses import replace

    overrides = {key: value for key, value in (("window_s", args.window), ("hop_s", args.hop)) if value is not None}
    db.settings = replace(db.settings, segments=replace(db.settings.segments, windows=True, **overrides))
    made = db.make_windows()
    spec = db.segments.recorded()
    result = {"windows_made": made, "windows": db.store.window_count(), "window_s": spec.window_s if spec else None,
              "hop_s": spec.hop_s if spec else None}
    if args.json:
        print_json(result)
    else:
        print(f"made {made} window(s); {result['windows']} in all, {spec.window_s:g} s every {spec.hop_s:g} s"
              if spec else "no motions to window")
    return 0
