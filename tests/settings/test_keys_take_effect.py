"""Every key of docs/configuration.md changes something a user can observe or is refused
(exit 2, one line).

A fresh database is filled from dense BVH files and queried with a config file setting the
key to a valid value other than the default; what the commands print (info, list, query, the
recorded recipe, the index file) must differ from the run without it, or a command must
refuse it. A key documented without a case here fails the test, so a new one needs its case.
"""

import json
import re
import sqlite3
from pathlib import Path

import pytest

from support import cli_run as run, dense_clips  # noqa: F401 - dense_clips is the fixture clips

ROOT = Path(__file__).resolve().parents[2]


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
    "store.keep_files": "[store]\nkeep_files = true",  # info counts the kept files
    "segments.windows": "[segments]\nwindows = true",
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


def test_a_config_feature_other_than_the_database_s_is_refused_like_the_flag(clips, tmp_path):
    """``[features] kind`` in a config file asks for a recipe as ``--feature`` does: refused
    in one line, exit 2, never answered silently with the stored feature."""
    db = tmp_path / "angles.db"
    assert run("init", db)[0] == 0
    assert run("add", db, clips[0], "--quiet")[0] == 0
    config = tmp_path / "f.toml"
    config.write_text('[features]\nkind = "positions"\n')
    for asked in (["--config", config], ["--feature", "positions"]):
        code, out, err = run("query", db, clips[1], *asked)
        assert code == 2 and out == "", (asked, out)
        assert err.count("\n") == 1 and err.startswith("biped: error: ") and "holds codebooks made with feature" in err
