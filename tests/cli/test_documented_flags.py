"""Every flag of docs/cli.md changes something a user can observe or is refused (exit 2, one
line).

For a ``biped`` flag: the command runs with and without it; its output (stdout, stderr,
written files) must differ, or it must be refused. A ``bench`` flag (whose runs take minutes)
must at least be read by its benchmark module. A flag documented without a case here fails
the test, so a new one needs its case.
"""

import json
import re
from pathlib import Path

import pytest

from support import ROOT, cli_run as run, dense_clips  # noqa: F401 - dense_clips is the fixture clips


def documented_flags() -> dict[str, set[str]]:
    from support import cli_sections, cli_subcommands, table_flags

    sections = cli_sections()
    found = {}
    for prog, command, flags in cli_subcommands():
        common = table_flags(sections.get(f"Flags of every `{prog}` command", ""))
        found[f"{prog} {command}"] = (table_flags(sections[f"`{prog} {command}`"]) | common) & flags
    return found


@pytest.fixture(scope="module")
def filled(clips, tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("filled")
    db = folder / "m.db"
    assert run("add", db, "--synthetic", "walk", "--count", "3", "--quiet")[0] == 2  # no database yet
    run("init", db)
    run("add", db, "--synthetic", "walk", "--count", "3", "--quiet")
    run("add", db, "--synthetic", "run", "--count", "3", "--label", "runs", "--quiet")
    return db


#: command -> (base argv after the command, {flag: extra argv}); "DB" and "CLIP" are filled in.
#: ``None`` as extra argv: the flag is checked elsewhere (named in the comment).
FLAG_CASES = {
    "biped init": (["NEWDB"], {"--config": ["--config", "CONFIG_MOCAP"], "--backend": ["--backend", "nope"],
                               "--preset": ["--preset", "mocap"], "--quiet": None}),  # --quiet: a terminal only
    "biped add": (["NEWDB", "--synthetic", "walk", "--json"], {
        "--synthetic": ["--synthetic", "run"], "--count": ["--count", "2"], "--seed": ["--seed", "4"],
        "--label": ["--label", "x"], "--label-pattern": ["--label-pattern", "(w)"],
        "--feature": ["--feature", "positions"], "--keyframes": ["--keyframes", "adaptive"],
        "--step": ["--step", "0.05"], "--joint-map": ["--joint-map", "MISSING"], "--amc-fps": ["--amc-fps", "30"],
        "--json": None, "--config": ["--config", "CONFIG_MOCAP"], "--backend": ["--backend", "nope"],
        "--preset": ["--preset", "mocap"], "--quiet": None,
        "--keep-files": ["--keep-files"],  # refused with --synthetic (tests/database/test_stores_agree.py: files)
        # refused for generated clips; on files tests/ingest compares them with the serial path
        "--workers": ["--workers", "2"], "--ray": ["--ray"]}),
    "biped query": (["DB", "--id", "1", "--json"], {
        "--id": ["--id", "2"], "--synthetic": ["--synthetic", "run"], "--seed": ["--synthetic", "run", "--seed", "3"],
        "-k": ["-k", "1"], "--radius": ["--radius", "1e6"], "--distance": ["--distance", "emd"],
        "--include-self": ["--include-self"], "--show": ["--show", "SHOW"], "--feature": ["--feature", "positions"],
        "--keyframes": ["--keyframes", "adaptive"], "--step": ["--step", "0.05"],
        "--joint-map": ["--joint-map", "MISSING"], "--amc-fps": ["--amc-fps", "30"], "--json": None, "--csv": ["--csv"],
        "--config": ["--config", "CONFIG_MOCAP"], "--backend": ["--backend", "kdtree"],
        "--preset": ["--preset", "mocap"], "--quiet": None,
        # without windows in the database a segment query is refused, and the range and
        # per-motion flags without --segments (tests/segments/test_segment_cli.py shows their effects)
        "--segments": ["--segments"], "--from": ["--from", "0.1"], "--to": ["--to", "0.5"],
        "--per-motion": ["--per-motion", "2"]}),
    "biped windows": (["DB", "--json"], {"--window": ["--window", "0.5"], "--hop": ["--hop", "0.1"], "--json": None,
                                         "--config": ["--config", "CONFIG_KDTREE"], "--backend": ["--backend", "kdtree"],
                                         "--preset": ["--preset", "mocap"], "--quiet": None}),
    "biped render": (["DB", "1", "--out", "PIC", "--json"], {
        "--from": ["--from", "0.3"], "--to": ["--to", "0.5"],
        "--out": ["--out", "PIC2"], "--gif": ["--gif"], "--frames": ["--frames", "3"], "--fps": ["--gif", "--fps", "5"],
        "--names": ["--names"], "--synthetic": ["--synthetic", "run"], "--seed": None,
        "--keyframes": ["--keyframes", "adaptive"], "--step": ["--step", "0.05"], "--json": None,
        "--config": ["--config", "MISSING"], "--quiet": None}),
    "biped list": (["DB", "--json"], {"--label": ["--label", "runs"], "--json": None, "--csv": ["--csv"],
                                      "--config": ["--config", "CONFIG_MOCAP"], "--backend": ["--backend", "kdtree"],
                                      "--preset": ["--preset", "mocap"], "--quiet": None}),
    "biped info": (["DB", "--json"], {"--json": None, "--config": ["--config", "CONFIG_KDTREE"],
                                      "--backend": ["--backend", "kdtree"], "--preset": ["--preset", "mocap"],
                                      "--quiet": None}),
    "biped remove": (["DB", "1"], {"--config": ["--config", "CONFIG_KDTREE"], "--backend": ["--backend", "kdtree"],
                                   "--preset": ["--preset", "mocap"], "--quiet": None}),
    "biped rig": (["CLIP", "--json"], {"--joint-map": ["--joint-map", "MISSING"], "--json": None, "--quiet": None}),
    "biped check": (["DB", "--json"], {"--repair": ["--repair"], "--dry-run": ["--dry-run"], "--json": None,
                                       "--config": ["--config", "MISSING"], "--backend": ["--backend", "kdtree", "--repair"],
                                       "--preset": ["--preset", "nope"], "--quiet": None}),
    # a server runs until stopped, so its flags are tried from outside a real server in
    # tests/serve/test_serve_security.py (each flag's effect, or its refusal) instead of here
    "biped serve": (["DB"], {flag: None for flag in ("--host", "--port", "--token-file", "--read-token",
                                                     "--max-upload-mb", "--amc-fps", "--config", "--backend",
                                                     "--preset", "--quiet")}),
}
# --json is the base of every case (its effect: the JSON the others are compared by);
# --quiet hides progress bars, which appear on a terminal only (tests/cli/test_commands.py);
# render --seed goes with --synthetic (the --synthetic case draws seed 0: see the bench check).
NOT_RUN = {"--json", "--quiet"}


def test_every_documented_biped_flag_has_a_case():
    for command, flags in documented_flags().items():
        if command.startswith("biped"):
            assert flags == set(FLAG_CASES[command][1]), command


def _fill(argv: list, folder: Path, db: Path, clip: Path) -> list[str]:
    places = {"DB": db, "NEWDB": folder / "new.db", "CLIP": clip, "PIC": folder / "a.png", "PIC2": folder / "b.png",
              "SHOW": folder / "show.png", "MISSING": folder / "missing.toml",
              "CONFIG_MOCAP": folder / "mocap.toml", "CONFIG_KDTREE": folder / "kdtree.toml"}
    (folder / "mocap.toml").write_text('preset = "mocap"\n')
    (folder / "kdtree.toml").write_text('[index]\nbackend = "kdtree"\n')
    return [str(places.get(a, a)) for a in argv]


_LAST_ERR = [""]


def _flag_run(command: str, argv: list[str], folder: Path, filled: Path, clip: Path):
    import shutil

    folder.mkdir()
    db = folder / "m.db"
    shutil.copy(filled, db)
    if command in ("biped add",):
        run("init", folder / "new.db")
    code, out, err = run(command.split()[1], *_fill(argv, folder, db, clip))
    _LAST_ERR[0] = err
    out = re.sub(r'"elapsed_ms": [\d.]+', "", out)
    out = re.sub(r'"(added_at|database_id)": "[^"]*"', "", out)
    out = out.replace(str(folder), "FOLDER")
    files = sorted((p.name, p.stat().st_size) for p in folder.iterdir() if p.suffix in (".png", ".gif", ".index"))
    databases = []
    for path in (db, folder / "new.db"):  # what the command left in the databases
        if path.exists():
            _, info, _ = run("info", path, "--json")
            found = json.loads(info) if info else {}
            databases.append({k: found.get(k) for k in ("motions", "labels", "layout", "preset", "generation")})
            _, listing, _ = run("list", path, "--json")
            databases.append([(r["name"], r["file"], r["n_keyframes"]) for r in json.loads(listing or "[]")])
    return code, (out, files, databases)


@pytest.mark.parametrize("command, flag", [(c, f) for c, (_, flags) in FLAG_CASES.items() for f in flags
                                           if flags[f] is not None])
def test_every_biped_flag_takes_effect_or_is_refused(command, flag, filled, clips, tmp_path):
    base, flags = FLAG_CASES[command]
    base_argv = list(base)
    if flag in ("--synthetic", "--seed") and command == "biped query":
        base_argv = ["DB", "--synthetic", "walk", "--json"]
    if flag == "--id":
        base_argv = ["DB", "--id", "1", "--json"]
    code0, seen0 = _flag_run(command, base_argv, tmp_path / "base", filled, clips[0])
    assert code0 == 0, seen0
    extra = flags[flag]
    argv = [a for a in base_argv if not (command == "biped query" and flag in ("--synthetic", "--seed")
                                         and a in ("--synthetic", "walk"))]
    if flag in ("--synthetic", "--seed") and command == "biped render":
        argv = ["--out", "PIC", "--json"]
    argv = argv + extra if flag not in ("--id",) else ["DB", "--json"] + extra
    if command == "biped query" and flag in ("--synthetic", "--seed"):
        argv = ["DB", "--json"] + extra
    if flag == "--csv":  # instead of --json
        argv = [a for a in argv if a != "--json"]
    code, seen = _flag_run(command, argv, tmp_path / "with", filled, clips[0])
    if code == 2:
        assert _LAST_ERR[0].count("\n") == 1 and re.match(r"biped: error: ", _LAST_ERR[0]), _LAST_ERR[0]
        return
    assert seen != (seen0 if code == code0 else None), f"{command} {flag}: no observable change"


def test_every_bench_flag_is_read_by_its_benchmark():
    from bench.cli import BENCHMARKS, build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices
    for command, flags in documented_flags().items():
        if not command.startswith("bench"):
            continue
        name = command.split()[1]
        source = (ROOT / (BENCHMARKS[name][0].replace(".", "/") + ".py")).read_text()
        for action in sub[name]._actions:
            if not set(action.option_strings) & flags or action.dest == "quiet":
                continue
            assert f"args.{action.dest}" in source or f'"{action.dest}"' in source, \
                f"bench {name} {action.option_strings}: its value is never read"
