"""``biped add`` and ``biped query`` refuse what another codebook recipe or another feature
would make, in one line, and change nothing."""

import pytest

from support import one_line_error, run_cli as run, write_bvh_files


def test_an_add_with_another_preset_is_refused_and_changes_nothing(paper_db, capsys):
    before = paper_db.read_bytes()
    code, _, err = run(capsys, "add", paper_db, "--synthetic", "kick", "--preset", "mocap", "--quiet")
    assert code == 2 and one_line_error(err)
    assert "holds codebooks made with" in err and "enhanced-lbg" in err and "lbg" in err
    assert paper_db.read_bytes() == before


@pytest.mark.parametrize("flags", [["--keyframes", "adaptive"], ["--step", "0.05"]])
def test_a_file_add_with_another_keyframe_rule_is_refused(paper_db, tmp_path, capsys, flags):
    files = write_bvh_files(tmp_path / "clips", 1)
    code, _, err = run(capsys, "add", paper_db, files[0], *flags, "--quiet")
    assert code == 2 and one_line_error(err) and "keyframes fixed every 0.1667 s" in err


def test_a_config_with_another_quantizer_is_refused(paper_db, tmp_path, capsys):
    config = tmp_path / "q.toml"
    config.write_text("[quantizer]\ntarget_distortion = 2.0\n")
    code, _, err = run(capsys, "add", paper_db, "--synthetic", "kick", "--config", config, "--quiet")
    assert code == 2 and one_line_error(err) and "target_distortion=4.0" in err


def test_query_with_another_feature_is_refused(tmp_path, capsys):
    path = tmp_path / "pos.db"
    assert run(capsys, "add", path, "--synthetic", "walk", "--count", "3", "--feature", "positions")[0] == 2  # no db
    run(capsys, "init", path)
    assert run(capsys, "add", path, "--synthetic", "walk", "--count", "3", "--feature", "positions", "--quiet")[0] == 0
    code, _, err = run(capsys, "query", path, "--id", "1", "--feature", "angles")
    assert code == 2 and one_line_error(err) and "feature 'positions'" in err
    assert run(capsys, "query", path, "--id", "1", "--feature", "positions", "-k", "1")[0] == 0
