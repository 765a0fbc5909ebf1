"""``biped rig FILE``: how a motion file's joints map onto the canonical body, point by point.
It reads a file only: no database, no settings."""

from __future__ import annotations

import argparse

from engine.cli.output import print_json


def define_parsers(commands) -> None:
    rig = commands.add_parser("rig", help="show how a motion file's joints map onto the canonical body")
    rig.add_argument("file", metavar="FILE", help="a motion file (BVH, Milkshape 3D ASCII or AMC)")
    rig.add_argument("--joint-map", metavar="FILE", help="TOML file mapping body points to joints")
    rig.add_argument("--json", action="store_true", help="print the mapping as JSON")
    rig.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from engine.body.canonical import POINTS, describe_rig, load_joint_map
    from engine.ingest import read_motion_file

    skeleton = read_motion_file(args.file).clip.skeleton
    found = {"file": str(args.file), **describe_rig(skeleton, load_joint_map(args.joint_map))}
    if args.json:
        print_json(found)
        return 0
    print(f"{args.file}: {found['joints']} joints, body size {found['body_size']:.4g} (file units: leg length)")
    width = max(len(p) for p in POINTS)
    for point in POINTS:
        entry = found["points"][point]
        print(f"  {point:{width}}  {entry['joint']}  ({entry['how']})")
    if found["passed_through"]:
        print(f"  passed through: {', '.join(found['passed_through'])}")
    return 0
