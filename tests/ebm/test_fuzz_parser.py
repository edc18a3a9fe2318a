"""Property tests of the maneuver-log parser (issue 10): whatever bytes it is given, it returns a Maneuver or
raises a LogError whose message names the source; never another exception, never a hang.

Three sources of input: arbitrary bytes; a valid log with a few bytes changed, inserted or deleted (what a
truncated download, a bad disk or a hand edit makes); and a valid log's cells replaced by arbitrary text.
"""
from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ebm.flighttest import simulate_campaign
from ebm.io import LogError, format_maneuver_log, parse_maneuver_log
from ebm.maneuver import Maneuver

VALID = format_maneuver_log(
    simulate_campaign(n_maneuvers=1, seed=0, maneuver_seconds=1.0, trim_seconds=0.5).maneuvers[0].log).encode()
SOURCE = "fuzz.csv"
FUZZ = settings(derandomize=True, database=None, max_examples=300, deadline=None,
                suppress_health_check=[HealthCheck.too_slow])


def _parse(data: bytes):
    try:
        m = parse_maneuver_log(data, SOURCE)
    except LogError as e:
        assert str(e).startswith(SOURCE), str(e)
        assert "\n" not in str(e).strip(), str(e)  # one line
        return None
    assert isinstance(m, Maneuver)
    assert m.n >= 2 and np.all(np.diff(m.t) > 0) and np.all(np.isfinite(m.t))
    for name, values in m.channels.items():
        v = np.asarray(values, dtype=float)
        assert not np.any(np.isinf(v)), name  # missing samples are NaN; infinities are refused
    return m


def test_the_valid_log_parses():
    assert _parse(VALID) is not None


@FUZZ
@given(st.binary(max_size=3000))
def test_any_bytes_give_a_log_or_a_clean_error(data):
    _parse(data)


@FUZZ
@given(st.lists(st.tuples(st.integers(0, len(VALID) - 1), st.sampled_from(["replace", "insert", "delete"]),
                          st.binary(min_size=1, max_size=4)), min_size=1, max_size=6))
def test_a_valid_log_with_bytes_changed_gives_a_log_or_a_clean_error(edits):
    data = bytearray(VALID)
    for pos, how, chunk in edits:
        pos = min(pos, len(data) - 1)
        if how == "replace":
            data[pos:pos + len(chunk)] = chunk
        elif how == "insert":
            data[pos:pos] = chunk
        else:
            del data[pos:pos + len(chunk)]
    _parse(bytes(data))


_LINES = VALID.decode().splitlines()
_FIRST_ROW = next(i for i, line in enumerate(_LINES) if not line.startswith("#")) + 1


@FUZZ
@given(st.lists(st.tuples(st.integers(_FIRST_ROW, len(_LINES) - 1), st.integers(0, 20),
                          st.one_of(st.text(max_size=12), st.floats().map(repr),
                                    st.sampled_from(["", "nan", "-inf", "1e309", "=1+1", "0x10", "1,5", '"3"', " 2 "]))),
                min_size=1, max_size=5))
def test_a_valid_log_with_cells_replaced_gives_a_log_or_a_clean_error(cells):
    lines = list(_LINES)
    for row, col, text in cells:
        fields = lines[row].split(",")
        fields[col % len(fields)] = text
        lines[row] = ",".join(fields)
    m = _parse("\n".join(lines).encode())
    if m is not None:  # accepted: only numbers that parse as finite, or empty cells (missing samples)
        assert all(math.isfinite(x) for x in m.t)
