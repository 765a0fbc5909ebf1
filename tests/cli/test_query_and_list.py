"""``biped query`` and ``biped list`` as the user reads them: a config radius, ``--version``,
``list --label``, batch queries over files and globs, JSON and CSV."""

import csv
import io
import json

import pytest

from support import run_cli as run, write_bvh_files


@pytest.mark.parametrize("radius", ["35.0", '"auto"'])
def test_a_config_radius_makes_a_threshold_query(paper_db, tmp_path, capsys, radius):
    config = tmp_path / "r.toml"
    config.write_text(f"[search]\nradius = {radius}\n")
    code, out, _ = run(capsys, "query", paper_db, "--id", "1", "--config", config, "--json")
    assert code == 0 and "radius" in json.loads(out)
    code, out, _ = run(capsys, "query", paper_db, "--id", "1", "--config", config, "-k", "2", "--json")
    result = json.loads(out)
    assert "radius" not in result and len(result["hits"]) == 2


def test_version_list_label_batch_query_and_csv(paper_db, tmp_path, capsys):
    code, out, _ = run(capsys, "--version")
    assert code == 0 and out.startswith("biped ")
    code, out, _ = run(capsys, "list", paper_db, "--label", "run", "--json")
    assert [r["label"] for r in json.loads(out)] == ["run", "run"]
    code, out, _ = run(capsys, "list", paper_db, "--label", "walk", "--csv")
    table = list(csv.DictReader(io.StringIO(out)))
    assert code == 0 and len(table) == 3 and table[0]["label"] == "walk" and table[0]["id"] == "1"
    code, out, _ = run(capsys, "query", paper_db, "--id", "1", "-k", "2", "--csv")
    table = list(csv.DictReader(io.StringIO(out)))
    assert [r["rank"] for r in table] == ["1", "2"] and set(table[0]) == {"rank", "id", "name", "label", "distance"}
    queries = write_bvh_files(tmp_path / "queries", 2, seed=3)
    code, out, _ = run(capsys, "query", paper_db, tmp_path / "queries", "-k", "2", "--feature", "angles", "--csv")
    assert code == 2  # a file with another skeleton than the database's: one error
    folder = tmp_path / "db2"
    path = folder / "f.db"
    folder.mkdir()
    run(capsys, "init", path)
    run(capsys, "add", path, *write_bvh_files(tmp_path / "stored", 3), "--quiet")
    code, out, _ = run(capsys, "query", path, tmp_path / "queries", "-k", "2", "--csv")
    table = list(csv.DictReader(io.StringIO(out)))
    assert code == 0 and len(table) == 4 and {r["query"] for r in table} == {str(q) for q in queries}
    code, out, _ = run(capsys, "query", path, str(tmp_path / "queries" / "*.bvh"), "-k", "1")
    assert code == 0 and out.splitlines()[0].split()[:2] == ["query", "rank"] and "2 query file(s)" in out
    code, out, _ = run(capsys, "query", path, *queries, "-k", "1", "--json")
    assert [q["file"] for q in json.loads(out)["queries"]] == [str(q) for q in queries]
