"""Config files and joint maps are read within bounds: regular files only, a size cap, and a
nesting depth counted before the TOML is parsed.

Each case used to hang, grow without bound or take minutes: ``/dev/zero`` as ``--config``
grew until the kernel killed it, a FIFO hung forever, a dotted key tens of thousands of
levels deep ran for minutes before "nest too deep", a file with a hundred thousand unknown
sections gave a megabyte-long error line. Every case runs in a child process under a timeout
and an address-space cap, so the old behaviour (minutes, gigabytes) fails the test instead of
hanging it or the machine; the library (``load_settings``, ``load_joint_map``) and the command line
(one line on stderr, exit 2) are both checked.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest

from engine.errors import ConfigError
from engine.limits import MAX_CONFIG_BYTES, MAX_CONFIG_DEPTH
from engine.settings import load_settings, settings_from_mapping
from support import cli_run, one_line_error, write_bvh_files

ROOT = Path(__file__).resolve().parents[2]

#: Seconds a child may take: an engine import and a refusal, on a busy machine.
CHILD_TIMEOUT_S = 60

#: Address space of a child: well above what importing the engine and refusing a file take,
#: below what reading /dev/zero or parsing a key 20,000 levels deep took (gigabytes).
CHILD_ADDRESS_SPACE = 1 << 30

LIBRARY = {
    "config": ("from engine.settings import load_settings as load\n"
               "call = lambda path: load(path, env={})\n"),
    "joint map": "from engine.body.canonical import load_joint_map as call\n",
}

CHILD = """
import sys
{imports}
from engine.errors import ConfigError
try:
    call(sys.argv[1])
except ConfigError as exc:
    print(exc)
    sys.exit(0)
print("read without an error")
sys.exit(3)
"""


def _cap_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (CHILD_ADDRESS_SPACE, CHILD_ADDRESS_SPACE))


def _child(argv: list[str]) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("BIPED_CONFIG", None)
    try:
        return subprocess.run([sys.executable, *argv], capture_output=True, text=True, env=env, cwd=ROOT,
                              timeout=CHILD_TIMEOUT_S, preexec_fn=_cap_memory, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{argv[-4:]} still running after {CHILD_TIMEOUT_S} s")


def refused_by_library(kind: str, path: Path | str) -> str:
    """The ConfigError message of loading ``path`` as a ``kind`` ("config", "joint map")."""
    done = _child(["-c", CHILD.format(imports=LIBRARY[kind]), str(path)])
    assert done.returncode == 0, (done.returncode, done.stdout[-300:], done.stderr[-2000:])
    return done.stdout.strip()


def refused_by_cli(*argv) -> str:
    """The one stderr line of ``biped ARGV`` in a child, which must exit 2 without a traceback."""
    done = _child(["-m", "engine.cli", *map(str, argv)])
    assert done.returncode == 2, (done.returncode, done.stderr[-2000:])
    assert "Traceback" not in done.stderr and one_line_error(done.stderr), done.stderr[-2000:]
    return done.stderr


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> Path:
    return write_bvh_files(tmp_path_factory.mktemp("clip"), 1)[0]


@pytest.fixture(scope="module")
def database(tmp_path_factory) -> Path:
    db = tmp_path_factory.mktemp("db") / "m.db"
    assert cli_run("init", db)[0] == 0
    return db


def _fifo(folder: Path) -> Path:
    path = folder / "fifo.toml"
    os.mkfifo(path)
    return path


def _big(folder: Path) -> Path:
    """Valid TOML (comments, then a key) larger than the cap."""
    path = folder / "big.toml"
    line = "# " + "x" * 1021 + "\n"
    path.write_text(line * (MAX_CONFIG_BYTES // len(line) + 2) + "[search]\nk = 3\n")
    return path


def _deep(folder: Path, form: str, levels: int) -> Path:
    """A document nested ``levels`` deep in ``form``: a dotted key, a table header, an inline table."""
    dotted = ".".join(["a"] * levels)
    text = {"dotted key": f"[index.options]\n{dotted} = 1\n",
            "header": f"[index.options.{dotted}]\nx = 1\n",
            "inline table": f"[index.options]\nprobes = {{ {dotted} = 1 }}\n"}[form]
    path = folder / f"deep-{levels}.toml"
    path.write_text(text)
    return path


CASES = {
    "/dev/zero": (lambda folder: Path("/dev/zero"), "not a regular file"),
    "a FIFO": (_fifo, "not a regular file"),
    "a folder": (lambda folder: folder, "not a regular file"),
    "a file above the cap": (_big, f"at most {MAX_CONFIG_BYTES} bytes"),
}
DEEP = [(form, levels) for form in ("dotted key", "header", "inline table") for levels in (20_000, 100_000)]


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("kind", sorted(LIBRARY))
def test_a_file_that_is_not_a_small_regular_file_is_refused(tmp_path, kind, case):
    make, words = CASES[case]
    path = make(tmp_path)
    message = refused_by_library(kind, path)
    assert words in message and str(path) in message and kind in message, message


@pytest.mark.parametrize("form, levels", DEEP)
@pytest.mark.parametrize("kind", sorted(LIBRARY))
def test_nesting_is_counted_before_parsing_dots_included(tmp_path, kind, form, levels):
    path = _deep(tmp_path, form, levels)
    message = refused_by_library(kind, path)
    assert f"nest too deep; at most {MAX_CONFIG_DEPTH} levels" in message and str(path) in message, message


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_cli_refuses_such_a_config_in_one_line(tmp_path, database, case):
    make, words = CASES[case]
    assert words in refused_by_cli("info", database, "--config", make(tmp_path))


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_cli_refuses_such_a_joint_map_in_one_line(tmp_path, clip, case):
    make, words = CASES[case]
    assert words in refused_by_cli("rig", clip, "--joint-map", make(tmp_path))


def test_the_cli_refuses_deep_configs_and_joint_maps_in_one_line(tmp_path, database, clip):
    config = _deep(tmp_path, "dotted key", 100_000)
    assert "nest too deep" in refused_by_cli("info", database, "--config", config)
    assert "nest too deep" in refused_by_cli("rig", clip, "--joint-map", config)


def test_a_config_within_the_bounds_still_reads(tmp_path):
    """The schema's deepest key, an inline table at the depth limit and a dotted key: all read."""
    path = tmp_path / "ok.toml"
    inner = ".".join(["a"] * (MAX_CONFIG_DEPTH - 3))  # root, index, options, then these tables
    path.write_text(f'# a comment with [brackets] and a.b.c.d.e.f.g.h.i.j.k.l.m.n.o.p.q.r.s dots\n'
                    f'[features.keyframes]\nstep_s = 0.25\n[index.options]\nprobes = {{ {inner} = 1 }}\n'
                    f'[search]\nk = 3  # "quotes" [and] {{braces}}\n')
    settings = load_settings(path, env={})
    assert settings.keyframes.step_s == 0.25 and settings.k == 3
    path.write_text(f"[index.options]\nprobes = {{ {inner}.a = 1 }}\n")
    with pytest.raises(ConfigError, match=f"nest too deep; at most {MAX_CONFIG_DEPTH}"):
        load_settings(path, env={})


# -- a short line for many unknown names ------------------------------------------------------------
def test_many_unknown_sections_give_a_short_line():
    names = {f"s{i}": {} for i in range(300_000)}
    for document, what in ((names, "section"), ({"search": names}, "key")):
        with pytest.raises(ConfigError) as caught:
            settings_from_mapping(document, source="many.toml")
        message = str(caught.value)
        assert len(message) < 500 and "300000" in message and "'s0'" in message and f"unknown {what}" in message


def test_many_unknown_sections_in_a_file_give_one_short_cli_line(tmp_path, database):
    count = MAX_CONFIG_BYTES // 12  # lines "s123456 = 0": as many as the cap allows
    path = tmp_path / "many.toml"
    path.write_text("".join(f"s{i} = 0\n" for i in range(count)))
    line = refused_by_cli("info", database, "--config", path)
    assert len(line) < 500 and f"{count}" in line and "unknown section" in line, line[:500]


# -- [features] in a config file on an existing database ---------------------------------------------
def test_a_config_feature_other_than_the_database_s_is_refused(tmp_path):
    """``kind = "positions"`` in a config file, on an angles database, is refused in one line,
    as ``--feature positions`` is, and never answered with the stored feature (the same
    behaviour tests/settings/test_keys_take_effect.py checks for ``biped query FILE``)."""
    db = tmp_path / "angles.db"
    assert cli_run("init", db)[0] == 0
    assert cli_run("add", db, "--synthetic", "walk", "--count", "1", "--quiet")[0] == 0
    config = tmp_path / "f.toml"
    config.write_text('[features]\nkind = "positions"\n')
    for asked in (["--config", config], ["--feature", "positions"]):
        code, out, err = cli_run("query", db, "--synthetic", "walk", "-k", "1", *asked)
        assert code == 2 and out == "" and one_line_error(err), (asked, out, err)
        assert "holds codebooks made with feature" in err
