"""The docs cannot rot: the Python examples and the shell commands in README.md and docs/*.md
run as written, docs/cli.md documents every flag of every command, docs/configuration.md
every configuration key, and relative links lead somewhere.

Shell blocks (the convention, also stated in docs/cli.md):

* ```` ```sh ```` blocks run line by line (each line must succeed; no ``cd`` or variables
  across lines) in a fresh folder per page, blocks of a page in order (a later block sees
  the files an earlier one made), with the venv's ``bin`` first on PATH, no
  ``$BIPED_CONFIG``/``$BIPED_BACKEND``, and ``../shared`` pointing at the shared data. A
  block that mentions ``../shared`` is skipped where the shared data is absent.
* ```` ```console ```` blocks: lines starting with ``$ `` are commands, the lines after one are
  its documented output. The first documented line must equal the first line printed; a
  documented JSON document must have the same keys as the printed one (two levels deep); a
  documented ``biped: error: ...`` line must be printed on stderr, with a non-zero exit code.
* ```` ```sh skip ```` / ```` ```console skip ````: shown, not run (long benchmarks, ``make``).
* A bare ```` ``` ```` block may not hold ``biped``/``bench`` commands: label it.
"""

import contextlib
import io
import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
from support import ROOT, cli_sections, cli_subcommands, table_flags

PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHARED = ROOT.parent / "shared"
FENCE = re.compile(r"^```([^\n]*)\n(.*?)^```[ \t]*$", flags=re.M | re.S)
#: Pages written before the shell convention; their bare blocks are not checked yet.
def python_blocks(page: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S)


EXAMPLES = [(page.name, i, code) for page in PAGES for i, code in enumerate(python_blocks(page))]


@pytest.mark.parametrize("page, number, code", EXAMPLES, ids=[f"{p}-{i}" for p, i, _ in EXAMPLES])
def test_python_example_runs(page, number, code, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    exec(compile(code, f"{page} example {number}", "exec"), {"__name__": "__docs__"})


# -- shell commands ---------------------------------------------------------------------------

def fenced_blocks(page: Path) -> list[tuple[str, list[str], str, int]]:
    """(language, flags, body, line number) of every fenced block of a page."""
    text = page.read_text()
    blocks = []
    for match in FENCE.finditer(text):
        words = match.group(1).split()
        blocks.append((words[0] if words else "", words[1:], match.group(2), text.count("\n", 0, match.start()) + 1))
    return blocks


def shell_blocks(page: Path) -> list[tuple[str, str, int]]:
    return [(lang, body, line) for lang, flags, body, line in fenced_blocks(page)
            if lang in ("sh", "console") and "skip" not in flags]


SHELL_PAGES = [page for page in PAGES if shell_blocks(page)]


def console_commands(body: str) -> list[tuple[str, list[str]]]:
    """(command, documented output lines) of a console block; ``\\`` continues a command."""
    commands: list[tuple[str, list[str]]] = []
    continuing = False
    for line in body.splitlines():
        if continuing:
            commands[-1] = (commands[-1][0] + "\n" + line, [])
        elif line.startswith("$ "):
            commands.append((line[2:], []))
        elif commands:
            commands[-1][1].append(line)
        continuing = line.endswith("\\") and bool(commands) and not commands[-1][1]
    return commands


def json_shape(value, depth: int = 2):
    """Keys of a JSON document down to ``depth`` levels (lists by their first item), without
    the values: what a program reading the document relies on."""
    if depth == 0:
        return None
    if isinstance(value, dict):
        return {key: json_shape(item, depth - 1) for key, item in value.items()}
    if isinstance(value, list):
        return [json_shape(value[0], depth - 1)] if value else []
    return None


def shell_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("BIPED_CONFIG", "BIPED_BACKEND")}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["MPLBACKEND"] = "Agg"
    return env


def sh_commands(body: str) -> list[str]:
    """The commands of a sh block, one per line (``\\`` continues a line), comments dropped."""
    commands, current = [], ""
    for line in body.splitlines():
        current += line
        if current.endswith("\\"):
            current = current[:-1] + " "
            continue
        if current.strip() and not current.lstrip().startswith("#"):
            commands.append(current)
        current = ""
    return commands


_SHELL_SYNTAX = re.compile(r"[|&;<>(){}$`*?~]|^\s*\w+=")


def run_command(command: str, work: Path, env: dict[str, str]) -> tuple[int, str, str]:
    """Run one documented command in ``work``: ``biped``/``bench`` calls without shell syntax
    through their entry points in this process (the console scripts call the same ``main``,
    and a new interpreter per command would cost a second each), anything else with bash."""
    command = command.replace("\\\n", " ")
    unquoted = re.sub(r"'[^']*'|\"[^\"]*\"", "''", command.split(" #")[0])
    words = None if _SHELL_SYNTAX.search(unquoted) else shlex.split(command, comments=True)
    if not words or words[0] not in ("biped", "bench"):
        done = subprocess.run(["bash", "-euo", "pipefail", "-c", command], cwd=work, env=env, capture_output=True,
                              text=True, timeout=300)
        return done.returncode, done.stdout, done.stderr
    from bench.cli import main as bench_main
    from engine.cli import main as biped_main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = (biped_main if words[0] == "biped" else bench_main)(words[1:])
        except SystemExit as exc:  # argparse usage errors
            code = exc.code if isinstance(exc.code, int) else 2
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize("page", SHELL_PAGES, ids=[p.name for p in SHELL_PAGES])
def test_shell_commands_run(page, tmp_path, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    if SHARED.is_dir():
        (tmp_path / "shared").symlink_to(SHARED)
    monkeypatch.chdir(work)
    for name in ("BIPED_CONFIG", "BIPED_BACKEND"):
        monkeypatch.delenv(name, raising=False)
    env, skipped = shell_env(), 0
    for lang, body, line in shell_blocks(page):
        where = f"{page.name} line {line}"
        if "../shared" in body and not SHARED.is_dir():
            skipped += 1
            continue
        if lang == "sh":
            for command in sh_commands(body):
                code, out, err = run_command(command, work, env)
                assert code == 0, f"{where}: exit {code}: {command}\n{out[-2000:]}{err[-2000:]}"
            continue
        for command, documented in console_commands(body):
            code, out, err = run_command(command, work, env)
            shown = [d for d in documented if d.strip()]
            said = f"{where}: $ {command}\n--- printed (exit {code}):\n{out[-2000:]}{err[-2000:]}"
            if shown and re.match(r"(biped|bench): error: ", shown[0]):
                assert code != 0 and shown[0] in err.splitlines(), said
                continue
            assert code == 0, said
            if not shown:
                continue
            try:
                expected = json.loads("\n".join(documented))
            except ValueError:
                printed = out.splitlines()
                assert printed and printed[0].rstrip() == shown[0].rstrip(), said
            else:
                assert json_shape(json.loads(out)) == json_shape(expected), said
    if skipped == len(shell_blocks(page)):
        pytest.skip("every block needs ../shared")


@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_commands_are_in_labelled_blocks(page):
    for lang, _, body, line in fenced_blocks(page):
        if lang == "" and re.search(r"^\s*(\$ )?(biped|bench|make) ", body, flags=re.M):
            pytest.fail(f"{page.name} line {line}: a command in a bare block; label it ```sh (run by the tests)"
                        " or ```sh skip")


def test_block_parsing():
    body = "$ biped list m.db --json\n[]\n$ bench scale \\\n  --sizes 30\nN=30\n"
    assert console_commands(body) == [("biped list m.db --json", ["[]"]), ("bench scale \\\n  --sizes 30", ["N=30"])]
    assert sh_commands("# make a db\nbiped init m.db  # here\nbiped add m.db \\\n  --synthetic walk\n") == [
        "biped init m.db  # here", "biped add m.db    --synthetic walk"]
    assert json_shape({"a": [{"b": 1}], "c": []}) == {"a": [None], "c": []}
    assert json_shape({"a": {"b": {"c": 1}}}) == {"a": {"b": None}}


# -- docs/cli.md against the parsers ------------------------------------------------------------

try:
    COMMANDS = cli_subcommands()
except Exception as exc:  # a module that does not import fails these tests, not the whole file
    COMMANDS = [("parsers", f"{type(exc).__name__}: {exc}", set())]


@pytest.mark.parametrize("prog, command, flags", COMMANDS, ids=[f"{p}-{c}" for p, c, _ in COMMANDS])
def test_cli_reference_documents_every_flag(prog, command, flags):
    assert prog != "parsers", f"the command-line parsers cannot be built: {command}"
    sections = cli_sections()
    heading = f"`{prog} {command}`"
    assert heading in sections, f"docs/cli.md has no section '## {heading}'"
    common = table_flags(sections.get(f"Flags of every `{prog}` command", ""))
    documented = table_flags(sections[heading])
    missing = sorted(flags - documented - common)
    assert not missing, f"docs/cli.md, {heading}: flags not documented: {', '.join(missing)}"
    stale = sorted(documented - flags)
    assert not stale, f"docs/cli.md, {heading}: documents flags the command does not have: {', '.join(stale)}"


def test_cli_reference_has_no_section_for_a_missing_command():
    known = {f"`{prog} {command}`" for prog, command, _ in COMMANDS}
    documented = {h for h in cli_sections() if re.fullmatch(r"`(biped|bench) [\w-]+`", h)}
    assert documented <= known, f"docs/cli.md documents commands that do not exist: {sorted(documented - known)}"


# -- docs/configuration.md against the settings -------------------------------------------------

def test_configuration_reference_lists_every_key():
    from dataclasses import fields

    from engine.settings.config import _SECTIONS
    from engine.settings.feature import FEATURE_PARAMS
    from engine.settings import KeyframeSpec

    keys = set()
    for section, names in _SECTIONS.items():
        for name in names:
            if (section, name) == ("features", "params"):
                keys |= {f"features.params.{p}" for params in FEATURE_PARAMS.values() for p in params}
            elif (section, name) == ("features", "keyframes"):
                keys |= {f"features.keyframes.{f.name}" for f in fields(KeyframeSpec)}
            else:
                keys.add(f"{section}.{name}")
    text = (ROOT / "docs" / "configuration.md").read_text()
    documented = set(re.findall(r"^\|\s*`([\w.]+)`", text, flags=re.M))
    missing = sorted(keys - documented)
    assert not missing, f"docs/configuration.md does not document: {', '.join(missing)}"


# -- links and pictures -----------------------------------------------------------------------

def test_readme_links_every_page():
    readme = (ROOT / "README.md").read_text()
    missing = [p.name for p in sorted((ROOT / "docs").glob("*.md")) if f"(docs/{p.name}" not in readme]
    assert not missing, f"README.md does not link to: {', '.join(missing)}"


def test_pictures_in_the_docs_are_small():
    for picture in (ROOT / "docs" / "images").glob("*"):
        assert picture.stat().st_size < 200_000, f"{picture.name} is {picture.stat().st_size} bytes"

@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_relative_links_resolve(page):
    text = FENCE.sub("", page.read_text())
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        path = (page.parent / target.split("#", 1)[0]).resolve()
        assert path.exists(), f"{page.name}: link to {target}, which does not exist"


def test_getting_started_runs_from_a_fresh_clone():
    """The tour works with the clone alone: no block it runs needs
    ``../shared``, and section 4 (a database from a folder of files) runs one; the shared
    data may only appear in blocks marked skip."""
    page = ROOT / "docs" / "getting-started.md"
    text = page.read_text()
    section = text[text.index("## 4."):text.index("## 5.")]
    run = [body for lang, flags, body, _ in fenced_blocks(page) if lang in ("sh", "console") and "skip" not in flags]
    assert not [body for body in run if "../shared" in body]
    assert any(lang == "sh" and "skip" not in flags and "biped add" in body
               for lang, flags, body, _ in fenced_blocks(page) if body in section)
