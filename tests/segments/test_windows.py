"""Windows of a motion, the [segments] settings, the query range and the suppression rule."""

import numpy as np
import pytest

from engine.settings import SegmentSettings, WindowSpec, settings_from_mapping
from engine.errors import ConfigError, InvalidMotionError
from engine.segments.search import suppress
from engine.segments.windows import keyframe_range, spans
from indexes.search import Match
from oracles import suppressed


def test_windows_cover_the_motion_on_the_hop_grid():
    times = np.arange(0, 10.01, 1 / 6)
    found = spans(times, WindowSpec(2.0, 0.5))
    starts = [w.start_s for w in found]
    assert starts[:3] == [0.0, 0.5, 1.0]
    assert all(w.end_s - w.start_s == pytest.approx(2.0) for w in found)
    assert found[-1].end_s == pytest.approx(times[-1])  # the end of the take is searchable too
    for w in found:
        inside = times[w.first: w.first + w.count]
        assert inside[0] >= w.start_s - 1e-9 and inside[-1] <= w.end_s + 1e-9
        assert np.all((times < w.start_s - 1e-9) | (times > w.end_s + 1e-9) | (np.arange(len(times)) >= w.first))


def test_a_motion_no_longer_than_a_window_is_one_window():
    times = np.array([0.0, 0.4, 1.1])
    (only,) = spans(times, WindowSpec(2.0, 0.5))
    assert (only.start_s, only.end_s, only.first, only.count) == (0.0, 1.1, 0, 3)


def test_a_last_window_ends_at_the_end():
    times = np.linspace(0, 3.2, 20)
    found = spans(times, WindowSpec(2.0, 1.0))
    assert [round(w.start_s, 6) for w in found] == [0.0, 1.0, 1.2]


@pytest.mark.parametrize("values, message", [
    ({"hop_s": 0}, "hop_s must be more than 0"), ({"hop_s": -1.0}, "hop_s must be a number"),
    ({"window_s": 1.0, "hop_s": 2.0}, "must not exceed window_s"), ({"window_s": float("nan")}, "window_s must be"),
    ({"windows": "yes"}, "windows must be true or false"), ({"per_motion": 0}, "per_motion must be"),
    ({"window_s": True}, "window_s must be")])
def test_bad_segment_settings_are_refused(values, message):
    with pytest.raises(ConfigError, match=message):
        SegmentSettings(**values)


def test_segments_section_of_a_config():
    assert settings_from_mapping({"segments": {"windows": True, "hop_s": 0.25}}).segments.hop_s == 0.25
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['hop'\] in \[segments\]"):
        settings_from_mapping({"segments": {"hop": 0.25}})


@pytest.mark.parametrize("start, end, message", [
    (1.0, 0.5, "must come before --to"), (-1.0, 1.0, "outside the motion"), (0.5, 99.0, "outside the motion"),
    (0.31, 0.32, "holds no keyframe"), (float("nan"), 1.0, "--from must be a number")])
def test_bad_query_ranges_are_refused(start, end, message):
    with pytest.raises(InvalidMotionError, match=message):
        keyframe_range(np.array([0.0, 0.3, 0.6, 0.9, 1.2]), start, end, "query")


def test_query_range_picks_its_keyframes():
    times = np.array([0.0, 0.3, 0.6, 0.9, 1.2])
    assert keyframe_range(times, 0.3, 0.9, "q") == slice(1, 4)
    assert keyframe_range(times, None, None, "q") == slice(0, 5)


class _Row:
    def __init__(self, motion_id, start_s, end_s):
        self.motion_id, self.start_s, self.end_s = motion_id, start_s, end_s


@pytest.mark.parametrize("per_motion", [None, 1, 2, 5])
def test_suppression_agrees_with_the_oracle(per_motion):
    rng = np.random.default_rng(per_motion or 0)
    windows = {}
    for window_id in range(1, 200):
        motion = int(rng.integers(1, 8))
        start = float(rng.integers(0, 40)) * 0.5
        windows[window_id] = (motion, start, start + 2.0)
    ranked = sorted((float(rng.random()), w) for w in windows)
    got = suppress([Match(w, d) for d, w in ranked], {w: _Row(*v) for w, v in windows.items()}, per_motion)
    assert [(m.distance, m.motion_id) for m in got] == suppressed(ranked, windows, per_motion)
    if per_motion == 1:
        assert len({windows[m.motion_id][0] for m in got}) == len(got)  # one hit a motion


def test_touching_windows_do_not_overlap():
    rows = {1: _Row(1, 0.0, 2.0), 2: _Row(1, 2.0, 4.0), 3: _Row(1, 1.0, 3.0)}
    got = suppress([Match(1, 0.1), Match(3, 0.2), Match(2, 0.3)], rows, 3)
    assert [m.motion_id for m in got] == [1, 2]
