"""What every text reader promises on any input: each prefix of a valid file reads or is a
FormatError, and random bytes are a FormatError (never another exception)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support import assert_every_prefix_reads_or_is_refused
from test_bvh import SNIPPET
from test_milkshape import MODEL

from engine.errors import FormatError
from engine.formats import read_bvh, read_milkshape

READERS = {"bvh": (read_bvh, SNIPPET), "milkshape": (read_milkshape, MODEL)}
"""Each reader with a valid file of its format."""


@pytest.mark.parametrize("reader", READERS)
def test_every_truncation_parses_or_is_a_format_error(reader):
    read, valid = READERS[reader]
    assert_every_prefix_reads_or_is_refused(read, valid.encode())


@pytest.mark.parametrize("reader", READERS)
@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_are_a_format_error(reader, data):
    read, _ = READERS[reader]
    with pytest.raises(FormatError):
        read(data)
