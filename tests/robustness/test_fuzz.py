"""Fuzzed inputs: mutated BVH and Milkshape files and mutated configuration.

Every input must either be accepted or be refused with the project's own error
(:class:`~engine.errors.MotionError`, one line; a reader's :class:`FormatError` names the
file); never another exception, never more than a few seconds, never unbounded memory. Each
case runs under a wall-clock alarm, and every test in this module under an address-space
limit (the memory in use when it starts plus 2 GiB), so a runaway allocation shows up as a
failing MemoryError instead of a machine out of memory.

Files go through what ``biped add`` does with them (detect the format, read, pick
keyframes, make a motion); some accepted ones are also stored and queried. Seeds are files
our own writers make from synthetic motions (always available) and, when ``../shared`` is
there, real Bandai Namco BVH files. Mutations: bytes flipped, lines cut, duplicated or
swapped, truncation, numbers replaced by text, counts replaced by huge numbers, extreme
values (1e308, nan, 1e400, ...), structural tokens inserted, line endings changed. A
deterministic loop (fixed seeds) and hypothesis (derandomized, fixed ``max_examples``)
generate them; each test prints how many cases it ran (``pytest -rP tests/robustness/test_fuzz.py``).
"""

from __future__ import annotations

import random
import re
import resource
import signal
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from support import BANDAI, MILKSHAPE_MATERIAL
from support import memory_cap  # noqa: F401  (autouse: a case must not exhaust the machine)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from engine import MotionDatabase
from engine.settings.config import _SECTIONS
from engine.settings import load_settings, settings_from_mapping
from engine.errors import ConfigError, FormatError, MotionError
from engine.formats import Clip, write_bvh, write_milkshape
from engine.ingest import load_motion
from engine.synthetic import generate

CASE_LIMIT_S = 5.0             # a case slower than this counts as a hang
MUTANTS_PER_KIND = 12          # deterministic loop: cases per mutation kind and seed file
REAL_MUTANTS_PER_KIND = 3      # the same for each real file (they are 30 times larger)
HYPOTHESIS_EXAMPLES = 150

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="uses SIGALRM and RLIMIT_AS")


class CaseTimeout(Exception):
    """A case ran past CASE_LIMIT_S (deliberately not a MotionError)."""


@contextmanager
def time_limit(seconds: float):
    def alarm(signum, frame):
        raise CaseTimeout(f"the case ran for more than {seconds} s")

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


# -- seed files -----------------------------------------------------------------------------------
MESH_AND_MATERIAL = b'''Meshes: 1
"body" 0 0
2
0 1.0 2.0 3.0 0.5 0.5 -1
0 1.0 2.0 4.0 0.5 0.5 0
1
0 1 0
1
0 0 1 1 0 0 0 1

''' + MILKSHAPE_MATERIAL.encode()


def synthetic_seeds(workdir: Path) -> dict[str, bytes]:
    """BVH and Milkshape files written by our own writers from synthetic motions."""
    seeds = {}
    for kind, seed in (("walk", 3), ("kick", 8)):
        motion = generate(kind, seed, n_keyframes=12)
        clip = Clip(skeleton=motion.skeleton, frame_time_s=1 / 30, rotations_deg=motion.angles_deg)
        write_bvh(clip, workdir / f"{kind}.bvh")
        write_milkshape(clip, workdir / f"{kind}.txt")
        seeds[f"{kind}.bvh"] = (workdir / f"{kind}.bvh").read_bytes()
        text = (workdir / f"{kind}.txt").read_bytes()
        seeds[f"{kind}.txt"] = re.sub(rb"Meshes: 0\s+Materials: 0\n", MESH_AND_MATERIAL, text)
    return seeds


def real_seeds() -> dict[str, bytes]:
    files = sorted(BANDAI.glob("*.bvh"))
    return {f.name: f.read_bytes() for f in files[:: max(1, len(files) // 3)][:3]}


# -- mutations ----------------------------------------------------------------------------------
NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")
#: Every kind of count the formats have (the number is group 1); a mutation picks a kind, then one.
COUNTS = [re.compile(pattern) for pattern in (
    rb"Frames:[ \t]*(\d+)", rb"CHANNELS[ \t]+(\d+)", rb"Bones:[ \t]*(\d+)", rb"Meshes:[ \t]*(\d+)",
    rb"Materials:[ \t]*(\d+)", rb"Frame:[ \t]*(\d+)", rb"(?m)^[ \t]*(\d+)[ \t\r]*$")]
TEXTS = [b"abc", b"nan", b"inf", b"-inf", b"1e400", b"", b"--1", b"0x10", b"1_0", b"\xff\xfe", b'"', b"{", b"}", b"1,5"]
HUGE = [b"1000000000", b"999999999999", b"9223372036854775807", b"18446744073709551616", b"100000000", b"3000000",
        b"2147483648", b"-1", b"0"]
EXTREME = [b"1e308", b"-1e308", b"1.7976931348623157e308", b"5e-324", b"1e-300", b"1e300", b"-0", b"nan", b"1e20"]
TOKENS = [b"\x00", b"{", b"}", b"\n", b" JOINT x\n", b"\xc3\xa9", b"\xff", b"\r", b"Bones: 3\n", b'"', b"End Site\n",
          b"ROOT r\n", b"MOTION\n", b"CHANNELS 3 Xrotation Yrotation Zrotation\n", b"Frames: 2\n"]


def _replace_match(data: bytes, matches: list, choices: list[bytes], rng: random.Random, group: int = 0) -> bytes:
    if not matches:
        return data
    match = rng.choice(matches)
    return data[:match.start(group)] + rng.choice(choices) + data[match.end(group):]


def _lines(data: bytes, rng: random.Random, change) -> bytes:
    lines = data.split(b"\n")
    change(lines, rng.randrange(len(lines)), rng.randrange(len(lines)))
    return b"\n".join(lines)


MUTATIONS = {
    "flip a byte": lambda d, r: (lambda p: d[:p] + bytes([d[p] ^ r.randrange(1, 256)]) + d[p + 1:])(r.randrange(len(d))),
    "cut a line": lambda d, r: _lines(d, r, lambda L, a, b: L.pop(a)),
    "duplicate a line": lambda d, r: _lines(d, r, lambda L, a, b: L.insert(a, L[a])),
    "swap two lines": lambda d, r: _lines(d, r, lambda L, a, b: L.__setitem__(slice(None), _swapped(L, a, b))),
    "truncate": lambda d, r: d[: r.randrange(len(d))],
    "number to text": lambda d, r: _replace_match(d, list(NUMBER.finditer(d)), TEXTS, r),
    "huge count": lambda d, r: _replace_match(d, r.choice([m for m in (list(c.finditer(d)) for c in COUNTS) if m]
                                                          or [[]]), HUGE, r, 1),
    "extreme value": lambda d, r: _replace_match(d, list(NUMBER.finditer(d)), EXTREME, r),
    "insert a token": lambda d, r: (lambda p: d[:p] + r.choice(TOKENS) + d[p:])(r.randrange(len(d) + 1)),
    "line endings": lambda d, r: d.replace(b"\n", r.choice([b"\r\n", b"\r", b"\n\n", b"\n\t"])),
}


def _swapped(lines: list, a: int, b: int) -> list:
    lines = list(lines)
    lines[a], lines[b] = lines[b], lines[a]
    return lines


# -- running one case -----------------------------------------------------------------------------
@dataclass
class Tally:
    cases: int = 0
    accepted: int = 0
    refused: int = 0
    stored: int = 0
    slowest_s: float = 0.0
    kinds: dict = field(default_factory=dict)

    def line(self, what: str) -> str:
        return (f"fuzz: {self.cases} {what} cases ({self.accepted} accepted, {self.refused} refused with a"
                f" MotionError, {self.stored} of the accepted stored and queried); slowest {self.slowest_s:.2f} s")


def assert_clean_refusal(exc: MotionError, shown: str | None = None) -> None:
    message = str(exc)
    assert message and "\n" not in message and "Traceback" not in message, repr(message)
    if shown is not None and isinstance(exc, FormatError):
        assert message.startswith(shown), message


def ingest_case(data: bytes, path: Path, tally: Tally, what: str) -> None:
    """Read ``data`` as ``biped add`` would; accept a motion or a clean MotionError only."""
    path.write_bytes(data)
    tally.cases += 1
    started = time.perf_counter()
    try:
        with time_limit(CASE_LIMIT_S):
            try:
                motion, _ = load_motion(path)
            except MotionError as exc:
                assert_clean_refusal(exc, path.name)
                tally.refused += 1
                return
            tally.accepted += 1
            if tally.accepted % 4 == 1:
                try:
                    with MotionDatabase.open(":memory:") as db:
                        db.add(motion)
                        db.query(motion, k=1)
                    tally.stored += 1
                except MotionError as exc:
                    assert_clean_refusal(exc)
    except (AssertionError, CaseTimeout) as exc:
        pytest.fail(f"{what}: {type(exc).__name__}: {exc}")
    except Exception as exc:  # anything else is the bug this module looks for
        pytest.fail(f"{what}: raised {type(exc).__name__}, not a MotionError: {exc}")
    finally:
        tally.slowest_s = max(tally.slowest_s, time.perf_counter() - started)


def mutation_loop(seeds: dict[str, bytes], per_kind: int, workdir: Path, rng_seed: int) -> Tally:
    tally = Tally()
    rng = random.Random(rng_seed)
    for name, data in seeds.items():
        target = workdir / ("case" + Path(name).suffix)
        for kind, mutate in MUTATIONS.items():
            for n in range(per_kind):
                ingest_case(mutate(data, rng), target, tally, f"{name}, {kind} #{n}")
    return tally


def test_mutated_files_from_our_writers_parse_or_are_refused_cleanly(tmp_path):
    seeds = synthetic_seeds(tmp_path)
    for name, data in seeds.items():  # the unmutated seeds are fine
        (tmp_path / name).write_bytes(data)
        load_motion(tmp_path / name)
    tally = mutation_loop(seeds, MUTANTS_PER_KIND, tmp_path, rng_seed=11)
    assert tally.cases == len(seeds) * len(MUTATIONS) * MUTANTS_PER_KIND
    assert tally.accepted and tally.refused  # the mutations neither all break nor all miss
    print(tally.line("mutated-file (our writers' BVH and Milkshape)"))


@pytest.mark.skipif(not BANDAI.is_dir(), reason="the Bandai Namco files (../shared) are not here")
def test_mutated_real_bvh_files_parse_or_are_refused_cleanly(tmp_path):
    seeds = real_seeds()
    tally = mutation_loop(seeds, REAL_MUTANTS_PER_KIND, tmp_path, rng_seed=12)
    assert tally.cases == len(seeds) * len(MUTATIONS) * REAL_MUTANTS_PER_KIND
    print(tally.line("mutated-file (real Bandai Namco BVH)"))


HYPOTHESIS = settings(max_examples=HYPOTHESIS_EXAMPLES, deadline=None, derandomize=True, database=None,
                      suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
mutation_plans = st.lists(st.tuples(st.sampled_from(sorted(MUTATIONS)), st.integers(0, 2**32 - 1)),
                          min_size=1, max_size=2)


@pytest.fixture(scope="module")
def seeds(tmp_path_factory) -> dict[str, bytes]:
    return synthetic_seeds(tmp_path_factory.mktemp("seeds"))


@pytest.mark.parametrize("suffix, reader", [(".bvh", "bvh"), (".txt", "milkshape")])
def test_hypothesis_mutations_parse_or_are_refused_cleanly(suffix, reader, seeds, tmp_path):
    chosen = {n: d for n, d in seeds.items() if n.endswith(suffix)}
    tally = Tally()

    @HYPOTHESIS
    @given(st.sampled_from(sorted(chosen)), mutation_plans)
    def case(name, plan):
        data = chosen[name]
        for kind, seed in plan:  # mutations stacked: up to two changes to one file
            if data:
                data = MUTATIONS[kind](data, random.Random(seed))
        ingest_case(data, tmp_path / f"case{suffix}", tally, f"{name} after {plan}")

    case()
    assert tally.cases >= HYPOTHESIS_EXAMPLES // 2 and tally.refused
    print(tally.line(f"hypothesis {reader}-mutation"))


# -- configuration ----------------------------------------------------------------------------------
CONFIG = """[index]
backend = "fastscan"
[index.options]
probes = 4

[quantizer]
method = "enhanced-lbg"
target_distortion = 4.0
improvement_threshold = 0.2
insertion = "random"
distortion = "mean"
size = 16
seed = 0
max_iterations = 100

[search]
distance = "hausdorff"
k = 10
radius = 15.0

[features]
kind = "angles"
[features.params]
[features.keyframes]
rule = "fixed"
step_s = 0.1667
max_keyframes = 1000
"""

NAMES = ["fastscan", "kdtree", "rtree", "faiss", "faiss-hnsw", "kd", "enhanced-lbg", "lbg", "lbg-split", "random",
         "farthest", "split-worst", "mean", "mse", "hausdorff", "modified_hausdorff", "angles", "expmap",
         "positions", "fixed", "adaptive", "first-motion", "identity", ""]
scalars = st.one_of(st.integers(-2**63, 2**63 - 1), st.integers(-3, 40), st.floats(allow_nan=True), st.floats(0, 50),
                    st.booleans(), st.text(max_size=6), st.sampled_from(NAMES))
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=3),
    st.dictionaries(st.sampled_from(["probes", "dims", "mode", "threads", "scale", "reference", "rule", "step_s",
                                     "max_keyframes", "velocity_horizon_s", "M", "bogus"]), inner, max_size=3)),
    max_leaves=5)
documents = st.fixed_dictionaries({}, optional={
    section: st.dictionaries(st.sampled_from(sorted(keys) + ["bogus"]), values, max_size=len(keys))
    for section, keys in _SECTIONS.items()})
SMALL_MOTION = generate("run", 5, n_keyframes=8)


def use_settings(settings, tally: Tally, what: str) -> None:
    """A loaded configuration must work (open, add, query) or fail with a clean MotionError."""
    try:
        with time_limit(CASE_LIMIT_S):
            try:
                with MotionDatabase.open(":memory:", settings) as db:
                    db.add(SMALL_MOTION)
                    db.query(SMALL_MOTION)
                tally.stored += 1
            except MotionError as exc:
                assert_clean_refusal(exc)
    except (AssertionError, CaseTimeout) as exc:
        pytest.fail(f"{what}: {type(exc).__name__}: {exc}")
    except Exception as exc:
        pytest.fail(f"{what}: using the settings raised {type(exc).__name__}, not a MotionError: {exc}")


def settings_case(load, tally: Tally, what: str) -> None:
    """One configuration case: ``load()`` gives settings that work (:func:`use_settings`) or
    raises a clean ConfigError; anything else fails the test, naming the case by ``what``."""
    tally.cases += 1
    started = time.perf_counter()
    try:
        loaded = load()
    except ConfigError as exc:
        assert_clean_refusal(exc)
        tally.refused += 1
        return
    except Exception as exc:
        pytest.fail(f"{what}: raised {type(exc).__name__}, not a ConfigError: {exc}")
    tally.accepted += 1
    use_settings(loaded, tally, what)
    tally.slowest_s = max(tally.slowest_s, time.perf_counter() - started)


def test_any_config_document_loads_and_works_or_is_a_config_error():
    tally = Tally()

    @HYPOTHESIS
    @given(documents)
    def case(document):
        settings_case(lambda: settings_from_mapping(document, source="fuzz.toml"), tally, repr(document))

    case()
    assert tally.cases >= HYPOTHESIS_EXAMPLES // 2 and tally.accepted and tally.refused
    print(tally.line("hypothesis config-document"))


def test_mutated_config_files_load_or_are_a_config_error(tmp_path):
    tally = Tally()
    rng = random.Random(13)
    path = tmp_path / "biped.toml"
    data = CONFIG.encode()
    path.write_bytes(data)
    load_settings(path, env={})  # the seed itself is valid

    def load():
        with time_limit(CASE_LIMIT_S):
            return load_settings(path, env={})

    for kind, mutate in MUTATIONS.items():
        for n in range(2 * MUTANTS_PER_KIND):
            path.write_bytes(mutate(data, rng))
            settings_case(load, tally, f"config, {kind} #{n}: {path.read_bytes()[:300]!r}")
    assert tally.accepted and tally.refused
    print(tally.line("mutated-config-file"))
