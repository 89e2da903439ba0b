"""One range syntax: LO:HI:STEP (a step) and LO:HI:Nn (a count), everywhere."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from twrctl.io.schema.ranges import Range, parse_range


@settings(max_examples=200, deadline=None)
@given(lo=st.integers(-1000, 1000), k=st.integers(1, 400),
       step=st.sampled_from([0.01, 0.1, 0.25, 0.5, 1, 2, 5, 10, 1e3]))
def test_step_and_count_forms_give_the_same_grid(lo, k, step):
    hi = lo + k * step
    a = parse_range(f"{lo}:{hi!r}:{step}")
    b = parse_range(f"{lo}:{hi!r}:{k + 1}n")
    assert a.n == b.n == k + 1 and a.lo == b.lo and a.hi == b.hi
    np.testing.assert_allclose(a.values(), b.values(), rtol=0, atol=1e-9 * max(1, abs(hi)))
    v = np.array(a.values())
    assert v[0] == lo and v[-1] == pytest.approx(hi) and len(v) == k + 1
    np.testing.assert_allclose(np.diff(v), step, rtol=1e-9)
    assert a.as_dict() == {"lo": a.lo, "hi": a.hi, "step": pytest.approx(step)}


@pytest.mark.parametrize("text, values", [
    ("-20:20:10", [-20, -10, 0, 10, 20]), ("-20:20:5n", [-20, -10, 0, 10, 20]),
    ("0:1:0.25", [0, 0.25, 0.5, 0.75, 1]), ("3:3:1", [3]), ("3:3:1n", [3]),
    (" -1 : 1 : 3N ", [-1, 0, 1]),
])
def test_examples(text, values):
    assert parse_range(text).values() == values


@pytest.mark.parametrize("text, words", [
    ("0:10:3", "for 3 values write 0:10:3n"), ("0:10:0", "step must be > 0"),
    ("0:10:-1", "step must be > 0"), ("10:0:1", "inverted range"), ("0:10:2.5n", "whole"),
    ("0:10:1n", "one value needs lo == hi"), ("0:0:3n", "empty range"), ("0:10", "LO:HI:STEP"),
    ("a:1:1", "numbers"), ("0:nan:1", "finite"), ("0:10:20", "does not divide"),
])
def test_errors_name_the_option_and_the_fix(text, words):
    with pytest.raises(ValueError, match="--grid") as ei:
        parse_range(text, "--grid", "deg")
    assert words in str(ei.value)


def test_range_text_round_trips():
    r = Range(-90, 90, 401)
    assert parse_range(r.text()) == r
