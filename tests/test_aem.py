"""CCSDS AEM read/write (propagation.io.aem) against the standard, invariants and other code.

Published values: CCSDS 504.0-B-2 ("ADM 2.0") annex F2 (quaternion "from A to B", its matrix
and its worked example), the AEM example of figure G-4 and the same example in the 1.0 layout
of 504.0-B-1 (``tests/data/aem/standard_v*_example.aem``, typed by hand), the IERS leap
second of 2016-12-31. Invariants: write -> read round trips, the writer's output obeying the
standard's syntax rules. Cross-implementation: scipy's Rotation, Python's datetime.
"""

from __future__ import annotations

import datetime as dt
import random
import re
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from attitude_lab.propagation.core.conversions import quat_to_dcm
from attitude_lab.propagation.core.quaternion import quat_rotate
from attitude_lab.propagation.io.aem import (
    DEFAULT_EPOCH,
    AemError,
    CcsdsTime,
    is_spacecraft_body_frame,
    parse_epoch,
    read_aem,
    write_aem,
)
from oracles import SEED_INERTIA, SEED_OMEGA0, SEED_Q0
from scipy.spatial.transform import Rotation

DATA = Path(__file__).parent / "data" / "aem"
S = np.sqrt(0.5)


def m_ba_annex_f2(q1: float, q2: float, q3: float, qc: float) -> np.ndarray:
    """The frame transformation matrix X_B = M_BA X_A of 504.0-B-2 annex F2, typed from it."""
    return np.array(
        [
            [q1**2 - q2**2 - q3**2 + qc**2, 2 * (q1 * q2 + q3 * qc), 2 * (q1 * q3 - q2 * qc)],
            [2 * (q1 * q2 - q3 * qc), -(q1**2) + q2**2 - q3**2 + qc**2, 2 * (q2 * q3 + q1 * qc)],
            [2 * (q1 * q3 + q2 * qc), 2 * (q2 * q3 - q1 * qc), -(q1**2) - q2**2 + q3**2 + qc**2],
        ]
    )


def write(path, t, q_BN, **kwargs):
    """write_aem with the test defaults for its required epoch and object id."""
    kwargs.setdefault("epoch", DEFAULT_EPOCH)
    kwargs.setdefault("object_id", "UNKNOWN")
    return write_aem(path, t, q_BN, **kwargs)


def data_lines(path: Path) -> list[list[str]]:
    lines = path.read_text().splitlines()
    start, stop = lines.index("DATA_START"), lines.index("DATA_STOP")
    return [line.split() for line in lines[start + 1 : stop]]


# --------------------------------------------------------------------------------------------
# The quaternion mapping, proved on vectors
# --------------------------------------------------------------------------------------------


def test_published_annex_f2_example_rotates_the_known_vector(tmp_path):
    # Annex F2.2: B is A turned +90 deg about Z; Q = (0, 0, 0.7071, 0.7071), X_A = [1, 0, 0]
    # has X_B = [0, -1, 0], and B's x axis has coordinates [0, 1, 0] in A.
    q_bn = np.array([0.0, 0.0, S, S])
    x_n = np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(m_ba_annex_f2(*q_bn), [[0, 1, 0], [-1, 0, 0], [0, 0, 1]], atol=1e-15)
    np.testing.assert_allclose(quat_to_dcm(q_bn) @ x_n, [0.0, -1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(quat_rotate(q_bn, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-15)
    # ... and the file carries exactly these components in the order Q1 Q2 Q3 QC.
    path = write(tmp_path / "f22.aem", [0.0], q_bn[None], object_name="F2.2 EXAMPLE")
    (row,) = data_lines(path)
    np.testing.assert_array_equal([float(x) for x in row[1:]], q_bn)
    back = read_aem(path)
    np.testing.assert_allclose(quat_to_dcm(back.q_BN[0]) @ x_n, [0.0, -1.0, 0.0], atol=1e-15)


def test_cross_scipy_inertial_vector_in_body_frame_via_dcm_and_aem_meaning(tmp_path):
    rng = np.random.default_rng(7)
    q_bn = Rotation.random(50, random_state=rng).as_quat()
    v_n = rng.normal(size=(50, 3))
    path = write(tmp_path / "r.aem", np.arange(50.0), q_bn, object_name="RANDOM")
    rows = np.array([[float(x) for x in row[1:]] for row in data_lines(path)])
    for q, row, v in zip(q_bn, rows, v_n, strict=True):
        ours = quat_to_dcm(q) @ v  # dcm_BN: inertial -> body components
        aem = m_ba_annex_f2(*row) @ v  # the AEM's stated meaning of the written line
        scipy_frame = Rotation.from_quat(q).inv().apply(v)
        np.testing.assert_allclose(aem, ours, atol=1e-14)
        np.testing.assert_allclose(scipy_frame, ours, atol=1e-14)


# --------------------------------------------------------------------------------------------
# Files this project did not write
# --------------------------------------------------------------------------------------------

FIG_G4_Q = [
    [0.56748, 0.03146, 0.45689, 0.68427],
    [0.42319, -0.45697, 0.23784, 0.74533],
    [-0.84532, 0.26974, -0.06532, 0.45652],
    [0.74563, -0.45375, 0.36875, 0.31964],
]
FIG_G4_Q2 = [
    [-0.64585, 0.018542, -0.23854, 0.72501],
    [0.87451, -0.43475, 0.13458, 0.16767],
    [0.03125, -0.65874, 0.23458, 0.71418],
    [-0.25485, 0.58745, -0.36845, 0.67394],
]
# Seconds after 1996-11-28T21:29:07.2555, by hand: 38 min 56.3 s; + 1 s; 1 d 3 h 58 min 55.3 s.
FIG_G4_T = [0.0, 2336.3, 2337.3, 100735.3]
# Second block: 20 d - 9 h 24 min 6.7 s = 1694153.3 s; + 305 s; + 310 s; + 10 d 9 h 23 min.
FIG_G4_T2 = [1694153.3, 1694458.3, 1694463.3, 2591933.3]


def test_published_standard_v2_example_figure_g4():
    aem = read_aem(DATA / "standard_v2_example.aem")
    assert aem.version == "2.0"
    assert aem.header["MESSAGE_ID"] == "A701523"
    assert aem.time_system == "UTC"
    assert str(aem.epoch) == "1996-11-28T21:29:07.2555"
    first, second = aem.segments
    assert first.comments[0] == "This file was produced by M.R. Somebody, MSOO NAV/JPL."
    assert len(first.comments) == 3 and len(second.comments) == 1
    assert (first.inertial_frame, first.body_frame) == ("EME2000", "SC_BODY_1")
    assert (first.direction, first.quaternion_type, first.conjugated) == ("A2B", "LAST", False)
    assert (first.interpolation_method, first.interpolation_degree) == ("HERMITE", 7)
    assert (second.interpolation_method, second.interpolation_degree) == (None, None)
    assert str(first.useable_start_time) == "1996-11-28T22:08:02.5555"
    assert second.metadata["OBJECT_NAME"] == "mars_global_surveyor"
    np.testing.assert_array_equal(first.t, FIG_G4_T)
    np.testing.assert_array_equal(second.t, FIG_G4_T2)
    np.testing.assert_array_equal(first.q_BN, FIG_G4_Q)
    np.testing.assert_array_equal(second.q_BN, FIG_G4_Q2)
    # Concatenation rule: file order, both segments on the one time axis.
    np.testing.assert_array_equal(aem.t, FIG_G4_T + FIG_G4_T2)
    np.testing.assert_array_equal(aem.q_BN, FIG_G4_Q + FIG_G4_Q2)
    assert aem.metadata is first.metadata


def test_published_standard_v1_example_matches_its_v2_form():
    v1 = read_aem(DATA / "standard_v1_example.aem")
    v2 = read_aem(DATA / "standard_v2_example.aem")
    assert v1.version == "1.0"
    (seg,) = v1.segments
    assert (seg.direction, seg.quaternion_type, seg.conjugated) == ("A2B", "LAST", False)
    assert seg.metadata["OBJECT_NAME"] == "MARS GLOBAL SURVEYOR"
    np.testing.assert_array_equal(v1.t, FIG_G4_T)
    np.testing.assert_array_equal(v1.q_BN, FIG_G4_Q)
    np.testing.assert_array_equal(v1.q_BN, v2.segments[0].q_BN)


def test_v1_b2a_scalar_first_day_of_year():
    aem = read_aem(DATA / "v1_b2a_scalar_first_doy.aem")
    (seg,) = aem.segments
    assert aem.epoch.date == dt.date(2006, 3, 31)  # day 090 of 2006
    assert str(aem.epoch) == "2006-03-31T05:00:00.071"
    assert len(aem.header_comments) == 2 and len(seg.comments) == 2
    assert seg.data_comments == ("one sample every 0.125 s",)
    assert (seg.direction, seg.quaternion_type, seg.conjugated) == ("B2A", "FIRST", True)
    np.testing.assert_array_equal(aem.t, [0.0, 0.125, 0.25, 0.375])
    half = np.radians([0.0, 30.0, 60.0, 90.0]) / 2
    expected = np.column_stack([0 * half, 0 * half, np.sin(half), np.cos(half)])
    np.testing.assert_allclose(aem.q_BN, expected, atol=2e-16)
    # Annex F2.2 again, now from a 1.0 file in the other direction with the scalar first.
    np.testing.assert_allclose(quat_to_dcm(aem.q_BN[-1]) @ [1, 0, 0], [0, -1, 0], atol=1e-15)


V1_TEMPLATE = """CCSDS_AEM_VERS = 1.0
CREATION_DATE = 2008-071T17:09:49
ORIGINATOR = ATTITUDE LAB
META_START
OBJECT_NAME = TEST
OBJECT_ID = UNKNOWN
REF_FRAME_A = {a}
REF_FRAME_B = {b}
ATTITUDE_DIR = {direction}
TIME_SYSTEM = TAI
START_TIME = 2006-090T05:00:00
STOP_TIME = 2006-090T05:00:01
ATTITUDE_TYPE = QUATERNION
QUATERNION_TYPE = LAST
META_STOP
DATA_START
2006-090T05:00:00 {q0}
2006-090T05:00:01 {q1}
DATA_STOP
"""


@pytest.mark.parametrize(
    ("a", "b", "direction", "from_body"),
    [
        ("EME2000", "SC_BODY_1", "A2B", False),  # from N to B: q_BN itself
        ("EME2000", "SC_BODY_1", "B2A", True),  # from B to N: conj(q_BN)
        ("SC_BODY_1", "EME2000", "A2B", True),  # from A = B to B = N
        ("SC_BODY_1", "EME2000", "B2A", False),  # from B = N to A = B
    ],
)
def test_v1_direction_and_frame_order_give_the_same_q_bn(tmp_path, a, b, direction, from_body):
    q_bn = Rotation.from_rotvec([[0.1, -0.4, 0.3], [0.5, 0.2, -0.9]]).as_quat()
    # Each file carries the quaternion of the rotation it states (annex F2 definition).
    written = q_bn * [-1, -1, -1, 1] if from_body else q_bn
    text = V1_TEMPLATE.format(
        a=a,
        b=b,
        direction=direction,
        **{f"q{i}": " ".join(map(repr, written[i].tolist())) for i in (0, 1)},
    )
    path = tmp_path / "v.aem"
    path.write_text(text)
    aem = read_aem(path)
    assert aem.segments[0].conjugated is from_body
    assert aem.segments[0].inertial_frame == "EME2000"
    np.testing.assert_allclose(aem.q_BN, q_bn, atol=1e-16)


def test_published_leap_second_2016_in_utc_and_not_in_tai(tmp_path):
    aem = read_aem(DATA / "v2_leap_second_utc.aem")
    # 23:59:59.5, 23:59:60.0, 23:59:60.5, then 00:00:00.25 of the next day (IERS: one
    # extra second at the end of 2016-12-31).
    np.testing.assert_array_equal(aem.t, [0.0, 0.5, 1.0, 1.75])
    assert aem.segments[0].inertial_frame == "ICRF"
    # The same tags in TAI: second 60 does not exist (line 18), and days are 86400 s.
    tai = (DATA / "v2_leap_second_utc.aem").read_text().replace("= UTC", "= TAI")
    tai = tai.replace("2016-12-31T23:59:60.5Z", "2016-12-31T23:59:59.9")
    path = tmp_path / "tai.aem"
    path.write_text(tai)
    with pytest.raises(AemError, match="second 60 exists only") as err:
        read_aem(path)
    assert err.value.line == 20
    path.write_text("\n".join(line for line in tai.splitlines() if "23:59:60" not in line))
    np.testing.assert_array_equal(read_aem(path).t, [0.0, 0.4, 0.75])


# --------------------------------------------------------------------------------------------
# Malformed files: a ValueError naming the line
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "line", "pattern"),
    [
        ("bad_missing_data_stop.aem", 19, r"data block started at line 16 lacks DATA_STOP"),
        ("bad_three_components.aem", 18, r"expected the epoch and 4 values .* got 3 values"),
        ("bad_time.aem", 18, r"bad epoch: time '2000-02-30T12:00:01': day is out of range"),
        ("bad_unknown_keyword.aem", 14, r"unknown keyword 'QUATERNION_ORDER' in the metadata"),
    ],
)
def test_malformed_files_name_the_line(name, line, pattern):
    with pytest.raises(AemError, match=pattern) as err:
        read_aem(DATA / name)
    assert isinstance(err.value, ValueError)
    assert err.value.line == line
    assert f"{name}, line {line}:" in str(err.value)


GOOD = (DATA / "bad_three_components.aem").read_text().splitlines()
GOOD[17] = "2000-01-01T12:00:01 0.0 0.0 0.7071067811865476 0.7071067811865476"


def edited(tmp_path: Path, changes: dict[int, str | None], inserts=()) -> Path:
    """GOOD with 1-based lines replaced (None deletes), then (line, text) inserted before."""
    lines = list(GOOD)
    for n, text in changes.items():
        lines[n - 1] = text
    for n, text in sorted(inserts, reverse=True):
        lines.insert(n - 1, text)
    path = tmp_path / "x.aem"
    path.write_text("\n".join(x for x in lines if x is not None) + "\n")
    return path


@pytest.mark.parametrize(
    ("changes", "inserts", "line", "pattern"),
    [
        ({}, [(14, "ATTITUDE_DIR = A2B")], 14, r"ADM 1.0 keyword, removed in ADM 2.0"),
        ({}, [(14, "QUATERNION_TYPE = FIRST")], 14, r"always Q1 Q2 Q3 QC"),
        ({}, [(19, "COMMENT in between")], 19, r"COMMENT between data lines"),
        ({}, [(21, "COMMENT after")], 21, r"COMMENT after DATA_STOP"),
        ({}, [(7, "COMMENT late")], 7, r"metadata COMMENT must come right after META_START"),
        ({19: "2000-01-01T12:00:01 0.0 0.0 1.0 0.0"}, [], 19, r"not after the previous line"),
        ({18: "2000-01-01T12:00:01 0.0 0.0 nan 0.7"}, [], 18, r"'nan' \(column 4\)"),
        ({18: "2000-01-01T12:00:01 0.0 0.0 0.5 0.5"}, [], 18, r"quaternion norm 0.707107"),
        ({18: "2000-01-01T24:00:01 0.0 0.0 0.0 1.0"}, [], 18, r"hour 24 out of range"),
        ({18: "2000-01-01T12:00:01Z 0 0 0 1"}, [], None, None),  # Z in UTC is fine
        ({10: "TIME_SYSTEM = TAI", 18: "2000-01-01T12:00:01Z 0 0 0 1"}, [], 18, r"'Z'.*UTC"),
        ({9: None}, [], 13, r"lacks mandatory REF_FRAME_B"),  # META_STOP, moved up
        ({8: "REF_FRAME_A = SC_BODY_2"}, [], 9, r"both REF_FRAME_A"),
        ({9: "REF_FRAME_B = ICRF"}, [], 9, r"neither of REF_FRAME_A"),
        ({1: "CCSDS_AEM_VERS = 3.0"}, [], 1, r"unsupported CCSDS_AEM_VERS = 3.0"),
        ({1: "CCSDS_OEM_VERS = 2.0"}, [], 1, r"first line must be 'CCSDS_AEM_VERS"),
        ({13: "ATTITUDE_TYPE = SPIN"}, [], 13, r"SPIN is valid but not supported"),
        ({13: "ATTITUDE_TYPE = QUATERNION/RATE"}, [], 13, r"not an ADM 2.0 attitude type"),
        ({16: None}, [], 16, r"expected DATA_START after META_STOP \(line 14\)"),
        ({14: None}, [], 15, r"DATA_START inside the metadata block started at line 5"),
        ({11: "START_TIME = 2000-01-01T12:00"}, [], 11, r"START_TIME: time '2000-01-01T12:00'"),
        ({12: "STOP_TIME = 1999-12-31T12:00:00"}, [], 12, r"STOP_TIME .* is before START_TIME"),
        ({2: "CREATION_DATE = yesterday"}, [], 2, r"CREATION_DATE \(UTC\)"),
        ({7: "OBJECT_ID ="}, [], 7, r"OBJECT_ID has an empty value"),
        ({7: "object_id = X"}, [], 7, r"bad keyword 'object_id'"),
        ({}, [(14, "INTERPOLATION_METHOD = LAGRANGE")], 14, r"without INTERPOLATION_DEGREE"),
    ],
)
def test_malformed_inline_cases_name_the_line(tmp_path, changes, inserts, line, pattern):
    path = edited(tmp_path, changes, inserts)
    if pattern is None:
        assert len(read_aem(path).t) == 3
        return
    with pytest.raises(AemError, match=pattern) as err:
        read_aem(path)
    assert err.value.line == line


def test_segments_with_different_frames_are_not_concatenated(tmp_path):
    text = (DATA / "standard_v2_example.aem").read_text()
    head, tail = text.split("DATA_STOP\n", 1)
    path = tmp_path / "two.aem"
    path.write_text(head + "DATA_STOP\n" + tail.replace("= EME2000", "= ICRF"))
    aem = read_aem(path)
    np.testing.assert_array_equal(aem.segments[1].q_BN, FIG_G4_Q2)
    np.testing.assert_array_equal(aem.t, FIG_G4_T + FIG_G4_T2)  # times still concatenate
    with pytest.raises(ValueError, match="different frame pairs"):
        aem.q_BN
    different_scale = head + "DATA_STOP\n" + tail.replace("= UTC", "= TAI")
    path.write_text(different_scale)
    with pytest.raises(AemError, match="TIME_SYSTEM = TAI differs from UTC") as err:
        read_aem(path)
    assert err.value.line == 39


def test_epoch_override_and_normalize():
    path = DATA / "standard_v2_example.aem"
    aem = read_aem(path, epoch="1996-11-28T21:29:00")
    np.testing.assert_allclose(aem.t[:4], np.array(FIG_G4_T) + 7.2555, rtol=0, atol=1e-12)
    assert aem.t[0] == 7.2555
    unit = read_aem(path, normalize=True).q_BN
    np.testing.assert_allclose(np.linalg.norm(unit, axis=1), 1.0, atol=1e-15)
    with pytest.raises(AemError, match="norm_tolerance = 1e-06"):
        read_aem(path, norm_tolerance=1e-6)  # the figure's 5-digit quaternions


# --------------------------------------------------------------------------------------------
# Time tags
# --------------------------------------------------------------------------------------------


def test_published_time_formats_of_table_4_3():
    # The standard's examples of START_TIME values, both formats (6.8.9).
    assert parse_epoch("2001-277T07:22:54").date == dt.date(2001, 10, 4)
    assert str(parse_epoch("1996-12-18T14:28:15.1172")) == "1996-12-18T14:28:15.1172"
    assert parse_epoch("2001-277T07:22:54").format(day_of_year=True) == "2001-277T07:22:54"
    assert parse_epoch("2000-366T00:00:00").date == dt.date(2000, 12, 31)
    for bad, why in [
        ("2001-366T00:00:00", "day of year 366 out of range 001..365"),
        ("2001-02-29T00:00:00", "day is out of range"),
        ("2001-01-01T00:60:00", "minute 60"),
        ("2001-01-01T00:00:60", "second 60 exists only"),
        ("2016-12-31T23:58:60", "second 60 exists only"),
        ("2001-1-01T00:00:00", "is not YYYY-MM-DD"),
        ("2001-01-01 00:00:00", "is not YYYY-MM-DD"),
        ("2001-01-01T00:00:00+01:00", "is not YYYY-MM-DD"),
    ]:
        with pytest.raises(ValueError, match=why):
            parse_epoch(bad)
    with pytest.raises(ValueError, match="'Z' terminator means UTC, not TT"):
        parse_epoch("2001-01-01T00:00:00Z", time_system="TT")


def test_sub_microsecond_precision_over_a_year():
    a = parse_epoch("2000-001T00:00:00.000000000001", time_system="TAI")
    b = parse_epoch("2000-366T23:59:59.999999999999", time_system="TAI")
    exact = b.seconds_since(a)
    assert exact == Fraction(366 * 86400) - Fraction(2, 10**12)
    c = parse_epoch("1996-11-28T21:29:07.2555001")
    assert c.seconds_since(parse_epoch("1996-11-28T21:29:07.2555")) == Fraction(1, 10**7)


def test_cross_datetime_elapsed_microseconds():
    rng = np.random.default_rng(3)
    base = dt.datetime(1990, 1, 1)
    for _ in range(200):
        d0, d1 = (base + dt.timedelta(microseconds=int(x)) for x in rng.integers(0, 10**15, size=2))
        t0 = parse_epoch(d0.strftime("%Y-%jT%H:%M:%S.%f"), time_system="TAI")
        t1 = parse_epoch(d1.isoformat(timespec="microseconds"), time_system="TAI")
        delta = d1 - d0
        micro = (delta.days * 86400 + delta.seconds) * 10**6 + delta.microseconds
        assert t1.seconds_since(t0) * 10**6 == micro
        # UTC adds exactly the leap seconds in between (27 from 1972 to 2017).
        u0 = parse_epoch(d0.isoformat(), time_system="UTC")
        u1 = parse_epoch(d1.isoformat(), time_system="UTC")
        leaps = u1.seconds_since(u0) - t1.seconds_since(t0)
        assert leaps == int(leaps) and abs(leaps) <= 27


def test_utc_leap_second_count_1972_to_2017():
    a = parse_epoch("1972-01-01T00:00:00")
    b = parse_epoch("2017-01-01T00:00:00")
    days = (dt.date(2017, 1, 1) - dt.date(1972, 1, 1)).days
    # TAI - UTC went from 10 s to 37 s over these dates (IERS).
    assert b.seconds_since(a) == days * 86400 + 27


# --------------------------------------------------------------------------------------------
# Writing: round trips and the standard's syntax
# --------------------------------------------------------------------------------------------


def attitude_history(n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rotvec = np.cumsum(rng.normal(scale=0.05, size=(n, 3)), axis=0)
    return Rotation.from_rotvec(rotvec).as_quat()


def test_round_trip_quaternions_to_1e15_and_decimal_times_exactly(tmp_path):
    n = 2001
    t = np.arange(n) / 10  # correctly rounded decimals: 0.1, 0.2, ...
    q = attitude_history(n)
    path = write(tmp_path / "rt.aem", t, q, object_name="ROUND TRIP", epoch=DEFAULT_EPOCH)
    back = read_aem(path, epoch=DEFAULT_EPOCH)
    assert np.max(np.abs(back.q_BN - q)) <= 1e-15
    np.testing.assert_array_equal(back.t, t)
    assert back.epoch == parse_epoch(DEFAULT_EPOCH)
    seg = back.segments[0]
    assert seg.time_tags[1] == "2000-01-01T12:00:00.100"
    assert (seg.interpolation_method, seg.interpolation_degree) == ("LAGRANGE", 7)


@pytest.mark.parametrize(
    ("epoch", "t"),
    [
        ("2000-01-01T12:00:00", np.linspace(0.0, 7.7, 1001)),  # non-decimal floats
        ("2000-001T00:00:00.123", 1e6 + np.cumsum(np.full(100, 0.3))),  # large t
        ("2016-12-31T23:59:58", np.array([0.0, 1.0, 1.5, 2.0, 3.0])),  # across a leap second
        (dt.datetime(2024, 2, 29, 23, 59, 59, 500000), np.array([0.0, 0.25, 0.75])),
    ],
)
def test_round_trip_times_within_the_1e14_s_resolution(tmp_path, epoch, t):
    q = attitude_history(t.size, seed=2)
    path = write(tmp_path / "t.aem", t, q, object_name="TIMES", epoch=epoch)
    back = read_aem(path, epoch=epoch if isinstance(epoch, str) else None)
    assert np.all(np.abs(back.t - t) <= 5e-15 + np.spacing(t) / 2)  # < 1e-14 s
    assert np.max(np.abs(back.q_BN - q)) <= 1e-15


def test_written_leap_second_tags(tmp_path):
    t = np.array([0.0, 1.0, 2.0, 3.0])
    path = write(
        tmp_path / "l.aem", t, attitude_history(4), object_name="L", epoch="2016-12-31T23:59:58"
    )
    tags = [row[0] for row in data_lines(path)]
    assert tags == [
        "2016-12-31T23:59:58.000",
        "2016-12-31T23:59:59.000",
        "2016-12-31T23:59:60.000",
        "2017-01-01T00:00:00.000",
    ]
    tai = write(
        tmp_path / "tai.aem",
        t,
        attitude_history(4),
        object_name="L",
        epoch="2016-12-31T23:59:58",
        time_system="TAI",
    )
    assert [row[0] for row in data_lines(tai)][-2:] == [
        "2017-01-01T00:00:00.000",
        "2017-01-01T00:00:01.000",
    ]


# Keyword order of 504.0-B-2 tables 4-2 and 4-3 (6.7.8: the order is fixed).
TABLE_4_2 = ["CCSDS_AEM_VERS", "COMMENT", "CLASSIFICATION", "CREATION_DATE", "ORIGINATOR",
             "MESSAGE_ID"]  # fmt: skip
TABLE_4_3 = ["META_START", "COMMENT", "OBJECT_NAME", "OBJECT_ID", "CENTER_NAME", "REF_FRAME_A",
             "REF_FRAME_B", "TIME_SYSTEM", "START_TIME", "USEABLE_START_TIME",
             "USEABLE_STOP_TIME", "STOP_TIME", "ATTITUDE_TYPE", "EULER_ROT_SEQ", "ANGVEL_FRAME",
             "INTERPOLATION_METHOD", "INTERPOLATION_DEGREE", "META_STOP"]  # fmt: skip


def test_written_file_follows_the_standard_syntax(tmp_path):
    t = np.arange(30) * 0.37
    q = attitude_history(30, seed=5)
    q[3] = [0.0, -0.0, 0.0, 1.0]  # a negative zero must not be written (6.8.5)
    path = write(
        tmp_path / "s.aem",
        t,
        q,
        object_name="SYNTAX",
        object_id="2024-001A",
        center_name="EARTH",
        message_id="X1",
        comments=["Written by the tests", "second line"],
        creation_date="2024-05-06T07:08:09",
    )
    text = path.read_text()
    lines = text.splitlines()
    assert lines[0] == "CCSDS_AEM_VERS       = 2.0"
    assert "CREATION_DATE        = 2024-05-06T07:08:09" in lines
    assert all(len(line) <= 254 and line.isascii() and "\t" not in line for line in lines)
    keys = [line.split("=")[0].split()[0] for line in lines if line and "DATA" not in line]
    keys = [k for k in keys if not re.match(r"\d{4}-", k)]
    header = keys[: keys.index("META_START")]
    meta = keys[keys.index("META_START") :]
    assert header == sorted(header, key=TABLE_4_2.index)
    assert meta == sorted(meta, key=TABLE_4_3.index)
    assert "ATTITUDE_DIR" not in text and "QUATERNION_TYPE" not in text
    rows = data_lines(path)
    assert len(rows) == 30 and all(len(row) == 5 for row in rows)
    values = {key: value for key, _, value in (x.partition(" = ") for x in lines if " = " in x)}
    assert values["START_TIME".ljust(20)] == rows[0][0]
    assert values["STOP_TIME".ljust(20)] == rows[-1][0]
    for row in rows:
        seconds = row[0].split(":")[-1]
        assert len(seconds.replace(".", "")) <= 16  # fixed-point digits (6.8.4.1)
        for value in row[1:]:
            mantissa = value.split("e")[0].lstrip("+-")
            assert mantissa[1] == "." and len(mantissa.replace(".", "")) <= 16  # 6.8.4.2
            assert not value.startswith("-0.000000000000000e+00")
    back = read_aem(path)
    assert back.segments[0].comments == ("Written by the tests", "second line")
    assert back.header["MESSAGE_ID"] == "X1"


def test_writer_refuses_bad_input_and_keeps_the_old_file(tmp_path):
    path = tmp_path / "keep.aem"
    path.write_text("old")
    t, q = np.arange(3.0), attitude_history(3)
    cases = [
        (dict(t=t[:2]), r"q_BN must have shape \(N, 4\) = \(2, 4\)"),
        (dict(q_BN=q * 2), r"q_BN\[0\] has norm 2"),
        (dict(t=[0.0, 1.0, 1.0]), r"strictly increasing .* t\[1\] = 1.0, t\[2\] = 1.0"),
        (dict(t=[0.0, 1e-15, 1.0]), r"strictly increasing at a resolution of 1e-14 s"),
        (dict(t=[0.0, np.nan, 1.0]), r"t must be finite"),
        (dict(object_name="Mixed Case"), r"object_name must be all upper case or all lower"),
        (dict(object_name=""), r"object_name must be a non-empty string"),
        (dict(ref_frame_a="SC_BODY_1"), r"ref_frame_a = SC_BODY_1 is a spacecraft body frame"),
        (dict(ref_frame_b="ICRF"), r"ref_frame_b = ICRF is not a spacecraft body frame"),
        (dict(ref_frame_a="eme2000"), r"ref_frame_a must be an upper-case frame name"),
        (dict(time_system="MET"), r"time_system must be one of UTC"),
        (dict(interpolation_degree=3), r"interpolation_degree = 3 needs 4 samples"),
        (dict(interpolation="LINEAR", interpolation_degree=2), r"LINEAR has degree 1"),
        (dict(epoch="2000-01-01"), r"epoch: time '2000-01-01' is not"),
        (dict(epoch="2000-01-01T00:00:00.123456789012345"), r"more fractional digits"),
        (dict(time_decimals=15), r"time_decimals must be an integer in 0..14"),
        (dict(comments=["tab\there"]), r"comments\[0\] must be printable ASCII"),
        (dict(object_name="X" * 240), r"over the 254 of 504.0-B-2 6.6.1"),
    ]
    for kwargs, pattern in cases:
        args = {"t": t, "q_BN": q, "object_name": "KEEP", **kwargs}
        with pytest.raises(ValueError, match=pattern):
            write(path, args.pop("t"), args.pop("q_BN"), **args)
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.aem"]  # no temporary left
    with pytest.raises(TypeError, match="epoch"):
        write_aem(path, t, q, object_name="X", object_id="UNKNOWN")  # no silent default


def test_single_sample_and_interpolation_options(tmp_path):
    one = write(tmp_path / "1.aem", [5.0], [[0, 0, 0, 1.0]], object_name="ONE")
    assert "INTERPOLATION" not in one.read_text()
    assert read_aem(one).t[0] == 0.0
    assert read_aem(one, epoch=DEFAULT_EPOCH).t[0] == 5.0
    none = write(
        tmp_path / "n.aem", np.arange(3.0), attitude_history(3), object_name="N", interpolation=None
    )
    assert "INTERPOLATION" not in none.read_text()
    lin = write(
        tmp_path / "l.aem", np.arange(3.0), attitude_history(3), object_name="L",
        interpolation="LINEAR",
    )  # fmt: skip
    seg = read_aem(lin).segments[0]
    assert (seg.interpolation_method, seg.interpolation_degree) == ("LINEAR", 1)


def test_body_frame_names_of_the_sana_registry():
    for name in ["SC_BODY_1", "SC BODY 1", "sc_body_2", "STARTRACKER_1", "GYRO_FRAME_1", "RW_A"]:
        assert is_spacecraft_body_frame(name), name
    for name in ["EME2000", "ICRF", "ITRF2000", "GCRF", "LVLH", "SC_BODY", "BODY_1"]:
        assert not is_spacecraft_body_frame(name), name


def test_ccsds_time_shift_and_rounding():
    t = parse_epoch("2016-12-31T23:59:59.75")
    assert str(t.shifted(0.5)) == "2016-12-31T23:59:60.25"
    assert str(t.shifted(1.5)) == "2017-01-01T00:00:00.25"
    assert t.shifted(1.5).seconds_since(t) == Fraction(3, 2)
    assert parse_epoch("2000-01-01T23:59:59.9996").format(3) == "2000-01-02T00:00:00.000"
    with pytest.raises(ValueError, match="cannot subtract a TAI time from a UTC time"):
        t.seconds_since(CcsdsTime(t.day, Fraction(0), "TAI"))


def test_line_terminators_of_6_6_6(tmp_path):
    text = (DATA / "standard_v2_example.aem").read_text()
    for eol in ("\r\n", "\r", "\n\r"):
        path = tmp_path / "eol.aem"
        path.write_bytes(text.replace("\n", eol).encode())
        aem = read_aem(path)
        np.testing.assert_array_equal(aem.t, FIG_G4_T + FIG_G4_T2)


def test_mutated_files_read_or_raise_aem_error_only(tmp_path):
    # Random edits of the example files: each one reads, or fails with an AemError (a
    # ValueError with a line), never with another exception.
    rng = random.Random(0)
    bases = [
        (DATA / n).read_text() for n in ("standard_v2_example.aem", "v1_b2a_scalar_first_doy.aem")
    ]
    alphabet = "0123456789-:T.Z =_ABCDEFGHIJKLMNOPQRSTUVWXYZabc\t\n+eE"
    outcomes = {"read": 0, "refused": 0}
    path = tmp_path / "m.aem"
    for _ in range(300):
        chars = list(rng.choice(bases))
        for _ in range(rng.randint(1, 4)):
            j = rng.randrange(len(chars))
            op = rng.random()
            if op < 0.4:
                chars[j] = rng.choice(alphabet)
            elif op < 0.7:
                del chars[j]
            else:
                chars.insert(j, rng.choice(alphabet))
        path.write_text("".join(chars))
        try:
            read_aem(path)
            outcomes["read"] += 1
        except AemError:
            outcomes["refused"] += 1
    assert outcomes["read"] > 0 and outcomes["refused"] > 0


def test_round_trip_of_a_propagated_trajectory(tmp_path):
    # What `attitude propagate ... --out run.aem` will write: a Trajectory's t and q.
    import attitude_lab.propagation as pr

    traj = pr.propagate(
        inertia_B=SEED_INERTIA,
        omega0_B=SEED_OMEGA0,
        q0=SEED_Q0,
        duration=100.0,
        step=0.1,
        method="exact",
    )
    path = write(tmp_path / "run.aem", traj.t, traj.q, object_name="SEED_TORQUE_FREE")
    back = read_aem(path, epoch=DEFAULT_EPOCH)
    assert len(back.t) == len(traj)
    assert np.all(np.abs(back.t - traj.t) <= 5e-15 + np.spacing(traj.t) / 2)
    assert np.max(np.abs(back.q_BN - traj.q)) <= 1e-15
    np.testing.assert_allclose(quat_to_dcm(back.q_BN), traj.dcm_BN, rtol=0, atol=1e-15)
    # k * step artefacts (t = 38.400000000000006) keep all 14 decimals; 9 give clean tags.
    assert back.segments[0].time_tags[384] == "2000-01-01T12:00:38.40000000000001"
    ns = write(tmp_path / "ns.aem", traj.t, traj.q, object_name="NS", time_decimals=9)
    assert read_aem(ns).segments[0].time_tags[384] == "2000-01-01T12:00:38.400"
    assert np.max(np.abs(read_aem(ns, epoch=DEFAULT_EPOCH).t - traj.t)) < 1e-13
