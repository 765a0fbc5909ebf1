"""``biped render``: draw a stored motion, a motion file or a generated clip as a stick figure,
a PNG strip of its keyframes or an animated GIF. It searches nothing, so it opens no session:
a stored motion is read straight from the database."""

from __future__ import annotations

import argparse

from engine.cli.flag_settings import feature_overrides
from engine.cli.output import print_json
from engine.cli.parser import refuse_file_flags, time_range_options
from engine.errors import MotionError
from engine.settings import load_settings


def define_parsers(commands) -> None:
    from engine.settings.keyframes import KEYFRAME_RULES
    from engine.synthetic import KINDS

    render = commands.add_parser("render", help="draw a motion as a stick figure (PNG strip of keyframes, or GIF)",
                                 description="Draw a stored motion (DB ID), a motion file (FILE) or a generated"
                                 " clip (--synthetic KIND) as a stick figure, side view, on a ground line, at one"
                                 " scale: a PNG strip of its keyframes, or an animated GIF with --gif.")
    render.add_argument("source", nargs="?", metavar="DB|FILE", help="a database (then give ID) or a motion file")
    render.add_argument("id", nargs="?", type=int, metavar="ID", help="id of the stored motion to draw")
    render.add_argument("--synthetic", metavar="KIND", choices=KINDS, help="draw a generated clip instead")
    render.add_argument("--seed", type=int, default=0, help="seed of the generated clip (default 0)")
    render.add_argument("--out", required=True, metavar="PATH", help="picture to write (PNG; GIF with --gif)")
    render.add_argument("--gif", action="store_true", help="an animated GIF instead of a strip (implied by --out X.gif)")
    render.add_argument("--frames", type=int, default=12, help="keyframes in the strip, evenly chosen (default 12)")
    render.add_argument("--fps", type=float, default=15.0, help="GIF frames per second (default 15)")
    render.add_argument("--names", action="store_true", help="write the joint names (off by default)")
    render.add_argument("--keyframes", choices=KEYFRAME_RULES, help="keyframe rule for a dense FILE (default fixed)")
    render.add_argument("--step", type=float, metavar="SECONDS", help="seconds between keyframes of a dense FILE")
    render.add_argument("--json", action="store_true", help="print what was written as JSON")
    time_range_options(render, "draw")
    render.add_argument("--config", metavar="FILE", help="TOML settings file (default: $BIPED_CONFIG)")
    render.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    """Draw the motion asked for, and say what was written."""
    from pathlib import Path

    from engine.render import require_matplotlib, save_gif, save_strip
    from engine.store import shown_text

    if args.synthetic is not None and args.source is not None:
        raise MotionError("give one motion: DB ID, a motion FILE or --synthetic KIND")
    if args.synthetic is None and args.source is None:
        raise MotionError("give the motion to draw: DB ID, a motion FILE or --synthetic KIND")
    refuse_file_flags(args, args.synthetic is None and args.id is None, "a stored or generated motion is drawn at"
                      " its own keyframes")
    require_matplotlib()
    settings = load_settings(args.config, **feature_overrides(args))  # a bad config is refused whatever is drawn
    stick = _stick_motion(args, settings).between(args.from_s, args.to_s)  # a stretch of the motion
    if args.gif or Path(args.out).suffix.lower() == ".gif":
        picture = save_gif(stick, args.out, fps=args.fps, names=args.names)
    else:
        picture = save_strip(stick, args.out, frames=args.frames, names=args.names)
    if args.json:
        print_json(picture.to_dict())
    else:
        print(f"wrote {shown_text(str(picture.path))} ({picture.format}, {picture.width_px}x{picture.height_px} px,"
              f" {picture.frames} {'frames' if picture.format == 'gif' else 'keyframes'}"
              f" of {shown_text(stick.name or 'motion')})")
    return 0


def _stick_motion(args: argparse.Namespace, settings):
    """The motion to draw: a generated clip, a stored motion (DB ID) or a motion FILE."""
    from pathlib import Path

    from engine.render import StickMotion

    if args.synthetic is not None:
        from engine.synthetic import generate

        return StickMotion.from_motion(generate(args.synthetic, args.seed))
    if args.id is not None:
        from engine.database import read_stored

        return StickMotion.from_stored(read_stored(args.source, args.id))  # the stored vectors: no index is built
    from engine.ingest import load_motion
    from engine.store import is_server_location, shown_location

    if is_server_location(args.source):
        raise MotionError(f"{shown_location(args.source)} is a database: give the ID of the motion to draw")
    source = Path(args.source)
    if source.is_file() and source.open("rb").read(16) == b"SQLite format 3\x00":
        raise MotionError(f"{source} is a database: give the ID of the motion to draw (biped list {source})")
    return StickMotion.from_motion(load_motion(source, keyframes=settings.keyframes)[0])
