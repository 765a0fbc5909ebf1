"""The settings a command runs under, from its flags and the database it opens: the recipe and
store flags as :func:`engine.settings.load_settings` overrides, the preset an existing
database was created with, and the recipe it records (which later flags must agree with).
"""

from __future__ import annotations

import argparse

from engine.database import MotionDatabase


def feature_overrides(args: argparse.Namespace) -> dict:
    """The recipe and store flags of a command, as :func:`engine.settings.load_settings` takes them."""
    return {"feature": getattr(args, "feature", None), "distance": getattr(args, "distance", None),
            "joint_map": getattr(args, "joint_map", None), "keep_files": getattr(args, "keep_files", None) or None,
            "keyframe_rule": getattr(args, "keyframes", None), "keyframe_step_s": getattr(args, "step", None)}


def stored_preset(args: argparse.Namespace) -> str | None:
    """The preset an existing database (a file or a server URL) was created with (None for init
    or a missing file: opening it later says what is wrong)."""
    from pathlib import Path

    from engine.database import stored_preset as read_stored_preset
    from engine.store import is_server_location

    if args.command == "init" or args.db == ":memory:" or not (is_server_location(args.db) or Path(args.db).is_file()):
        return None
    return read_stored_preset(args.db)


def database_recipe(db: MotionDatabase) -> dict | None:
    """The recipe the database records; a database stored before recipes were recorded gives
    the feature its layout holds."""
    recorded = db.recipe()
    if recorded is None and db.layout is not None:
        return {"feature": db.layout.feature}
    return recorded
