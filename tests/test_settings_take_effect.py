"""Issue 15: every key of docs/configuration.md and every flag of docs/cli.md either changes
something a user can observe or is refused (exit 2, one line).

For a config key: a fresh database is filled from dense BVH files and queried with a config
file setting the key to a valid value other than the default; what the commands print (info,
list, query, the recorded recipe, the index file) must differ from the run without it, or a
command must refuse it. For a ``biped`` flag: the command runs with and without it; its output
(stdout, stderr, written files) must differ, or it must be refused. A ``bench`` flag (whose
runs take minutes) must at least be read by its benchmark module. A key or flag documented
without a case here fails the test, so a new one needs its case.
"""

import json
import re
import sqlite3
from pathlib import Path

import pytest

from engine.cli import main

ROOT = Path(__file__).resolve().parent.parent


def documented_keys() -> list[str]:
    text = (ROOT / "docs" / "configuration.md").read_text()
    main_table = text.split("## Back-end options")[0]
    return sorted(set(re.findall(r"^\|\s*`([\w.]+)`\s*\|", main_table, flags=re.M)) - {"key"})


#: key -> the TOML lines that set it to a valid value other than its default (with whatever else
#: it needs to matter: a joint map is used by the rig-free feature).
CONFIG_CASES = {
    "index.backend": '[index]\nbackend = "kdtree"',
    "index.options": "[index.options]\nprobes = 3",
    "quantizer.method": '[quantizer]\nmethod = "lbg"',
    "quantizer.target_distortion": "[quantizer]\ntarget_distortion = 1.0",
    "quantizer.improvement_threshold": "[quantizer]\ntarget_distortion = 20.0\nimprovement_threshold = 0.0\n"
                                       "[features.keyframes]\nstep_s = 0.0",
    "quantizer.insertion": '[quantizer]\ninsertion = "farthest"',
    "quantizer.distortion": '[quantizer]\ndistortion = "mse"',
    "quantizer.size": '[quantizer]\nmethod = "lbg"\nsize = 3',
    "quantizer.max_iterations": '[quantizer]\nmethod = "lbg"\nsize = 12\nmax_iterations = 1',
    "quantizer.seed": "[quantizer]\nseed = 5",
    "quantizer.target_unit": '[quantizer]\ntarget_unit = "spread"\ntarget_distortion = 0.01',
    "search.distance": '[search]\ndistance = "modified_hausdorff"',
    "search.k": "[search]\nk = 1",
    "search.radius": "[search]\nradius = 1e6",
    "search.radius_quantile": '[search]\nradius = "auto"\nradius_quantile = 0.5',
    "preset": 'preset = "mocap"',
    "features.kind": '[features]\nkind = "positions"',
    "features.joint_map": '[features]\nkind = "canonical"\njoint_map = "JOINT_MAP"',
    "features.params.scale": '[features]\nkind = "positions"\n[features.params]\nscale = 2.0',
    "features.params.trajectory_weight": "[features.params]\ntrajectory_weight = 1.0",
    "features.params.trajectory_horizon_s": "[features.params]\ntrajectory_weight = 1.0\ntrajectory_horizon_s = 0.5",
    "features.params.trajectory_turn_weight": "[features.params]\ntrajectory_weight = 1.0\ntrajectory_turn_weight = 3.0",
    "features.params.trajectory_height_weight": "[features.params]\ntrajectory_weight = 1.0\ntrajectory_height_weight = 3.0",
    "features.params.reference": '[features]\nkind = "expmap"\n[features.params]\nreference = "first-motion"',
    "features.params.velocity_horizon_s": "[features.params]\nvelocity_horizon_s = 0.5",
    "features.params.column_weights": "[features.params]\ncolumn_weights = COLUMN_WEIGHTS",
    "features.keyframes.rule": '[features.keyframes]\nrule = "adaptive"',
    "features.keyframes.step_s": "[features.keyframes]\nstep_s = 0.05",
    "features.keyframes.max_keyframes": "[features.keyframes]\nmax_keyframes = 4",
    "cascade.candidates": "[cascade]\ncandidates = 2",
    "cascade.alignment": '[cascade]\ncandidates = 3\nalignment = "dtw"',
    "cascade.window_s": "[cascade]\ncandidates = 3\nwindow_s = 0.2",
    "cascade.fusion": '[cascade]\ncandidates = 3\nfusion = ["mean_pose"]',
    "cascade.pairs": '[cascade]\ncandidates = 3\npairs = 1\n[search]\nradius = "auto"',
    "cascade.seed": '[cascade]\ncandidates = 3\npairs = 2\nseed = 9\n[search]\nradius = "auto"',
    "store.keep_files": "[store]\nkeep_files = true",  # issue 17: info counts the kept files
    "segments.windows": "[segments]\nwindows = true",  # issue 16
    "segments.window_s": "[segments]\nwindows = true\nwindow_s = 1.0",
    "segments.hop_s": "[segments]\nwindows = true\nhop_s = 0.25",
    "segments.per_motion": "[segments]\nper_motion = 3",
}
#: A key whose documented value in the table is the only valid one (nothing else to set it to):
#: its case sets it to that value together with the key it belongs to, and the comparison is
#: against that key alone.
SAME_AS = {"cascade.alignment": "[cascade]\ncandidates = 3"}
#: A key that refines another: compared with that one set alone.
WITH_BASELINE = {"segments.window_s": "[segments]\nwindows = true", "segments.hop_s": "[segments]\nwindows = true",
                 "quantizer.max_iterations": '[quantizer]\nmethod = "lbg"\nsize = 12',
                 "quantizer.improvement_threshold": "[quantizer]\ntarget_distortion = 20.0\n[features.keyframes]\nstep_s = 0.0"}


def run(*argv) -> tuple[int, str, str]:
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as stop:
            code = stop.code
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def clips(tmp_path_factory) -> list[Path]:
    from bench.accuracy import render_synthetic

    return render_synthetic(tmp_path_factory.mktemp("clips"), 5, seed=11)


def observe(folder: Path, clips: list[Path], config: str | None) -> tuple[int, dict | str]:
    """Fill a fresh database in ``folder`` with ``clips`` and query it under ``config``:
    (2, the error) when a command refuses it, else (0, what the commands printed)."""
    folder.mkdir()
    db = folder / "m.db"
    argv_config = []
    if config is not None:
        (folder / "map.toml").write_text("")
        config = config.replace("JOINT_MAP", str(folder / "map.toml"))
        if "COLUMN_WEIGHTS" in config:  # one weight a column of the default (angles) state vectors
            run("init", folder / "probe.db")
            run("add", folder / "probe.db", clips[0], "--quiet")
            dim = json.loads(run("info", folder / "probe.db", "--json")[1])["layout"]["dimension"]
            config = config.replace("COLUMN_WEIGHTS", "[" + ", ".join(["2.0"] + ["1.0"] * (dim - 1)) + "]")
        (folder / "c.toml").write_text(config + "\n")
        argv_config = ["--config", folder / "c.toml"]
    seen = {}
    for name, argv in (("init", ["init", db]), ("add", ["add", db, *clips[:4], "--quiet", "--json"]),
                       ("query", ["query", db, clips[4], "--json"]), ("info", ["info", db, "--json"]),
                       ("list", ["list", db, "--json"])):
        code, out, err = run(*argv, *argv_config)
        if code == 2:
            assert err.count("\n") == 1 and err.startswith("biped: error: "), err
            return 2, err
        assert code == 0, (name, err)
        seen[name] = json.loads(out) if name != "init" else out.replace(str(folder), "FOLDER")
    seen["query"].pop("elapsed_ms")
    for key in ("database_id", "path", "index_file"):
        seen["info"].pop(key)
    for row in seen["list"]:
        row.pop("added_at")
    with sqlite3.connect(db) as con:
        seen["meta"] = {k: v for k, v in con.execute("SELECT key, value FROM meta")
                        if k in ("recipe", "calibrated_radius", "preset")}
    index = next(folder.glob("m.db.*.index"), None)
    seen["index"] = index.name if index is not None else None
    seen["index_header"] = _index_options(index)
    return 0, seen


def _index_options(index: Path | None):
    if index is None:
        return None
    from engine.database.index_cache import read_saved

    return read_saved(index).options


def test_every_documented_key_has_a_case():
    assert sorted(CONFIG_CASES) == documented_keys()


@pytest.mark.parametrize("key", sorted(CONFIG_CASES))
def test_every_config_key_takes_effect_or_is_refused(key, clips, tmp_path):
    code, baseline = observe(tmp_path / "base", clips, SAME_AS.get(key, WITH_BASELINE.get(key)))
    assert code == 0, baseline
    code, seen = observe(tmp_path / "set", clips, CONFIG_CASES[key])
    if code == 2:
        return  # refused, in one line
    if key in SAME_AS:  # the only valid value: the default itself; setting it must be accepted
        assert seen == baseline
        return
    changed = [part for part in seen if seen[part] != baseline[part]]
    assert changed, f"{key}: no observable change"
    if key.startswith(("quantizer.", "features.", "search.distance", "search.radius")):
        # a key of the recipe must change what is computed, not only what is recorded
        assert set(changed) - {"meta", "index_header"}, f"{key}: only the recorded recipe changed ({changed})"


# -- flags --------------------------------------------------------------------------------------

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
        # issue 18: refused for generated clips; on files tests/ingest compares them with the serial path
        "--workers": ["--workers", "2"], "--ray": ["--ray"]}),
    "biped query": (["DB", "--id", "1", "--json"], {
        "--id": ["--id", "2"], "--synthetic": ["--synthetic", "run"], "--seed": ["--synthetic", "run", "--seed", "3"],
        "-k": ["-k", "1"], "--radius": ["--radius", "1e6"], "--distance": ["--distance", "emd"],
        "--include-self": ["--include-self"], "--show": ["--show", "SHOW"], "--feature": ["--feature", "positions"],
        "--keyframes": ["--keyframes", "adaptive"], "--step": ["--step", "0.05"],
        "--joint-map": ["--joint-map", "MISSING"], "--amc-fps": ["--amc-fps", "30"], "--json": None, "--csv": ["--csv"],
        "--config": ["--config", "CONFIG_MOCAP"], "--backend": ["--backend", "kdtree"],
        "--preset": ["--preset", "mocap"], "--quiet": None,
        # issue 16: without windows in the database a segment query is refused, and the range and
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
    # issue 17: a server runs until stopped, so its flags are tried from outside a real server in
    # tests/serve/test_serve_security.py (each flag's effect, or its refusal) instead of here
    "biped serve": (["DB"], {flag: None for flag in ("--host", "--port", "--token-file", "--read-token",
                                                     "--max-upload-mb", "--amc-fps", "--config", "--backend",
                                                     "--preset", "--quiet")}),
}
# --json is the base of every case (its effect: the JSON the others are compared by);
# --quiet hides progress bars, which appear on a terminal only (tests/test_cli.py);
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
