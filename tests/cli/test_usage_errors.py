"""Usage errors of ``biped`` and ``bench``: one line on stderr, exit code 2, nothing on stdout;
flags and config options are checked before any work."""

import pytest

from support import one_line_error, run_cli as run


@pytest.mark.parametrize("k", ["0", "-1", "two"])
def test_k_below_one_is_an_error(paper_db, capsys, k):
    code, out, err = run(capsys, "query", paper_db, "--id", "1", "-k", k)
    assert code == 2 and out == "" and one_line_error(err) and "-k" in err


def test_an_unknown_backend_option_is_refused_up_front(paper_db, tmp_path, capsys):
    for backend in ("fastscan", "kdtree"):
        config = tmp_path / f"{backend}.toml"
        config.write_text(f'[index]\nbackend = "{backend}"\n[index.options]\nfoo = 1\n')
        code, _, err = run(capsys, "query", paper_db, "--id", "1", "--config", config)
        assert code == 2 and one_line_error(err), err
        assert "foo" in err and "probes" in err and "stale" not in err and "__init__" not in err


@pytest.mark.parametrize("argv", [["query", "X", "--id", "1", "--radius", "-5"],
                                  ["query", "X", "--id", "1", "--radius", "banana"],
                                  ["query", "X", "--bogus"], ["frobnicate"], []])
def test_usage_errors_are_one_line(capsys, argv):
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == "" and one_line_error(err), err


def test_bench_usage_errors_are_one_line(capsys):
    from bench.cli import main as bench

    with pytest.raises(SystemExit) as stop:
        bench(["compare", "--bogus"])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.count("\n") == 1 and err.startswith("bench: error: ")
