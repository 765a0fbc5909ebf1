"""The argument parser every ``biped`` sub-command is built on, and the option groups several
commands share: the database argument, the common flags (config, back-end, preset, quiet), the
flags of how a motion file is read (feature, keyframes, rig) and a time range. A flag that
reads files is refused where no file is read, by :func:`refuse_file_flags`.
"""

from __future__ import annotations

import argparse
import sys

from engine.errors import MotionError
from engine.settings.presets import PRESETS

DB_HELP = "a database file, or a PostgreSQL database: postgresql://USER@HOST:PORT/DATABASE"


class Parser(argparse.ArgumentParser):
    """argparse with our error line: ``PROG: error: ...`` and exit code 2, no usage block, so a
    usage error reads like every other error. ``PROG`` is the command's first word (``biped``),
    for every sub-command."""

    def error(self, message: str):  # type: ignore[override]
        prog = (self.prog or "biped").split()[0]
        sys.stderr.write(f"{prog}: error: {message}\n")
        sys.exit(2)


def one_line(text: str) -> str:
    """A help paragraph written across lines, as the one line argparse re-wraps."""
    return " ".join(text.split())


def database_command(commands, name: str, help: str, description: str | None = None) -> argparse.ArgumentParser:
    """The parser of a sub-command that works on a database: its DB positional (a database
    file or a server URL) comes first."""
    parser = commands.add_parser(name, help=help, description=description)
    parser.add_argument("db", metavar="DB", help=DB_HELP)
    return parser


def common_options(parser: argparse.ArgumentParser) -> None:
    """--config, --backend, --preset and --quiet: the flags of every command that opens a database."""
    parser.add_argument("--config", metavar="FILE", help="TOML settings file (default: $BIPED_CONFIG)")
    parser.add_argument("--backend", metavar="NAME", help="codeword search back-end (default: fastscan)")
    parser.add_argument("--preset", choices=PRESETS,
                        help="settings bundle: paper or mocap (default: the database's own, else paper)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def feature_options(parser: argparse.ArgumentParser) -> None:
    """--feature, --keyframes, --step and the rig flags: how a motion file becomes vectors."""
    from engine.settings.feature import FEATURE_KINDS
    from engine.settings.keyframes import KEYFRAME_RULES

    parser.add_argument("--feature", choices=FEATURE_KINDS,
                        help="feature kind (default: the database's own, else from config: angles)")
    parser.add_argument("--keyframes", choices=KEYFRAME_RULES, help="keyframe rule for dense files (default fixed)")
    parser.add_argument("--step", type=float, metavar="SECONDS", help="seconds between keyframes of dense files")
    rig_options(parser)


def rig_options(parser: argparse.ArgumentParser) -> None:
    """--joint-map and --amc-fps: rigs and ASF/AMC files (docs/rigs.md)."""
    parser.add_argument("--joint-map", metavar="FILE",
                        help="TOML file mapping body points to joints, for a rig names and topology miss")
    parser.add_argument("--amc-fps", type=float, metavar="FPS",
                        help="frame rate of AMC motions, which do not say (default 120, CMU's)")


def time_range_options(parser: argparse.ArgumentParser, what: str) -> None:
    """--from and --to: a stretch of a motion, in seconds on its own clock."""
    parser.add_argument("--from", dest="from_s", type=float, metavar="S", help=f"{what} from this time (seconds)")
    parser.add_argument("--to", dest="to_s", type=float, metavar="S", help=f"{what} up to this time (seconds)")


_FILE_FLAGS = (("keyframes", "--keyframes"), ("step", "--step"), ("amc_fps", "--amc-fps"), ("joint_map", "--joint-map"))


def refuse_file_flags(args: argparse.Namespace, files: bool, what: str) -> None:
    """Flags that change how a motion file is read mean nothing without one: refused, so that
    every flag given either takes effect or is an error."""
    given = [flag for dest, flag in _FILE_FLAGS if getattr(args, dest, None) is not None]
    if given and not files:
        raise MotionError(f"{', '.join(given)} {'is' if len(given) == 1 else 'are'} for motion files; {what}")
