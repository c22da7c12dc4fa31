"""CCSDS Attitude Ephemeris Message (AEM), KVN format: write version 2.0, read 1.0 and 2.0.

The AEM is the attitude file of CCSDS 504.0-B-2, "Attitude Data Messages" (ADM, Blue Book,
issue 2, January 2024; ADM version 2.0); version 1.0 is CCSDS 504.0-B-1 (May 2008). Section
numbers below ("4.2.3", "6.8.9", "annex F") are those of 504.0-B-2.

Quaternion mapping (docs/conventions.md, section "CCSDS AEM"; proved by ``tests/test_aem.py``)::

    our q_BN = [x, y, z, w]   ==   AEM  [Q1, Q2, Q3, QC]   with REF_FRAME_A = inertial N,
                                                              REF_FRAME_B = body B (SC_BODY_1)

ADM 2.0 fixes both the component order (``Q1 Q2 Q3 QC``, scalar last: annex J, AEM change 7)
and the direction (always from frame A to frame B: annex J, AEM change 5). Annex F2 defines the
quaternion "from A to B" by its frame transformation matrix ``X_B = M_BA X_A``, and ``M_BA`` is
term for term our ``dcm_BN = C(q) = R(q)^T`` (Vincenzi sec. 2) with ``A = N``, ``B = B``. So
the components are written unchanged. Version 1.0 files may instead put the scalar first
(``QUATERNION_TYPE = FIRST``) and/or give the rotation from B to A (``ATTITUDE_DIR = B2A``);
the reader undoes both (and a swapped frame pair: body frame as ``REF_FRAME_A``), reading the
1.0 quaternion with the 2.0 definition, as 1.0 gave no other.

Times: every time tag is a :class:`CcsdsTime`, a day number plus an exact rational number of
seconds into that day, so sub-microsecond digits survive any date (no float seconds since
1970). Times returned by :func:`read_aem` are float seconds since a stated epoch, computed
exactly and rounded once. In ``TIME_SYSTEM = UTC`` the built-in leap-second table is applied
(``23:59:60`` is a valid second on those days only); every other time system has 86400 s days.
No conversion between time systems is ever made.
"""

from __future__ import annotations

import bisect
import datetime as _dt
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from decimal import Decimal
from fractions import Fraction
from pathlib import Path
from typing import IO, Protocol

import numpy as np
from attitude_lab.propagation.core.atomic import atomic_write
from attitude_lab.propagation.core.limits import CancelToken, check_cancel
from attitude_lab.propagation.core.trajectory import Trajectory
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "AEM_VERSION",
    "DEFAULT_EPOCH",
    "AemError",
    "AemFile",
    "AemSegment",
    "RunSource",
    "WRITABLE_TIME_SYSTEMS",
    "CcsdsTime",
    "is_spacecraft_body_frame",
    "parse_epoch",
    "read_aem",
    "write_aem",
    "write_run_aem",
]

#: Version written by :func:`write_aem` (CCSDS 504.0-B-2).
AEM_VERSION = "2.0"

#: Default epoch of a propagation (time 0), in UTC: the scenario key ``[propagation] epoch``.
#: A round civil time on the day of J2000.0, chosen for a reason that matters to the file: no
#: leap second lies within about six years of it (the neighbours end 1998-12-31 and
#: 2005-12-31), so any run of a plausible length has plain 86400 s days. It is *not* J2000.0
#: itself, which is 2000-01-01T12:00:00 TT = 11:58:55.816 UTC; nothing here depends on the
#: epoch, because the propagation is in a fixed inertial frame.
DEFAULT_EPOCH = "2000-01-01T12:00:00"

#: Last UTC day of each leap second (23:59:60 follows), 1972-06-30 .. 2016-12-31, from the
#: IERS Bulletin C announcements (TAI - UTC = 37 s since 2017-01-01). No leap second has been
#: announced after 2016-12-31; add the day here when the IERS announces the next one.
_LEAP_SECOND_DATES = (
    (1972, 6, 30), (1972, 12, 31), (1973, 12, 31), (1974, 12, 31), (1975, 12, 31),
    (1976, 12, 31), (1977, 12, 31), (1978, 12, 31), (1979, 12, 31), (1981, 6, 30),
    (1982, 6, 30), (1983, 6, 30), (1985, 6, 30), (1987, 12, 31), (1989, 12, 31),
    (1990, 12, 31), (1992, 6, 30), (1993, 6, 30), (1994, 6, 30), (1995, 12, 31),
    (1997, 6, 30), (1998, 12, 31), (2005, 12, 31), (2008, 12, 31), (2012, 6, 30),
    (2015, 6, 30), (2016, 12, 31),
)  # fmt: skip
_LEAP_DAYS = tuple(_dt.date(y, m, d).toordinal() for y, m, d in _LEAP_SECOND_DATES)
_LEAP_DAY_SET = frozenset(_LEAP_DAYS)

#: Time systems :func:`write_aem` accepts: those of SANA's registry whose time tags are
#: calendar dates (the reader takes any name).
WRITABLE_TIME_SYSTEMS = ("UTC", "TAI", "TT", "GPS", "TDB", "TCB", "TCG", "UT1")

# YYYY-MM-DDThh:mm:ss[.d...][Z] or YYYY-DDDThh:mm:ss[.d...][Z] (504.0-B-2 6.8.9).
_TIME_RE = re.compile(
    r"(\d{4})-(?:(\d{2})-(\d{2})|(\d{3}))T(\d{2}):(\d{2}):(\d{2})(?:\.(\d+))?(Z?)", re.ASCII
)
# Fixed or floating point (6.8.4); refuses nan, inf, hex and Python's digit underscores.
_NUMBER_RE = re.compile(r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII)
_KEYWORD_RE = re.compile(r"[A-Z][A-Z0-9_]*", re.ASCII)
# SANA "spacecraft body reference frames": <equipment>_<label>, e.g. SC_BODY_1, STARTRACKER_2.
_BODY_FRAME_RE = re.compile(
    r"(?:ACC|ACTUATOR|AST|CSS|DSS|ESA|GYRO|GYRO FRAME|IMU FRAME|INSTRUMENT|MTA|RW|SA|SC BODY"
    r"|SENSOR|STARTRACKER|TAM) [A-Z0-9]+",
    re.ASCII,
)

_MAX_LINE = 254  # characters per AEM line (6.6.1)
#: Samples :func:`write_aem` formats between two checks of its ``cancel`` token.
CANCEL_EVERY = 4096


# --------------------------------------------------------------------------------------------
# Time tags
# --------------------------------------------------------------------------------------------


def _leaps_before(day: int, time_system: str) -> int:
    """Leap seconds inserted before ``day`` starts (UTC only; 0 for uniform time systems)."""
    return bisect.bisect_left(_LEAP_DAYS, day) if time_system == "UTC" else 0


def _day_start(day: int, time_system: str) -> int:
    """Seconds on the uniform count (day 1 = 0001-01-01) at which ``day`` begins."""
    return day * 86400 + _leaps_before(day, time_system)


def _day_length(day: int, time_system: str) -> int:
    return 86401 if time_system == "UTC" and day in _LEAP_DAY_SET else 86400


@dataclass(frozen=True)
class CcsdsTime:
    """A time tag: calendar day plus exact seconds into it, in a named time system.

    ``day`` is the proleptic Gregorian ordinal of the date (``datetime.date.toordinal``);
    ``seconds`` the exact seconds since the day's 00:00:00, in ``[0, 86400)``, or up to 86401
    on a UTC leap-second day. Differences (:meth:`seconds_since`) and shifts (:meth:`shifted`)
    are exact rational arithmetic and count UTC leap seconds.
    """

    day: int
    seconds: Fraction
    time_system: str = "UTC"

    def __post_init__(self) -> None:
        if not isinstance(self.seconds, Fraction):
            object.__setattr__(self, "seconds", Fraction(self.seconds))
        if not 1 <= self.day <= _dt.date.max.toordinal():
            raise ValueError(f"day ordinal {self.day} is outside years 0001..9999")
        if not 0 <= self.seconds < _day_length(self.day, self.time_system):
            raise ValueError(
                f"seconds {float(self.seconds)} outside the day "
                f"(0 .. {_day_length(self.day, self.time_system)} s in {self.time_system})"
            )

    @property
    def date(self) -> _dt.date:
        return _dt.date.fromordinal(self.day)

    def uniform_seconds(self) -> Fraction:
        """Exact seconds on the time system's uniform scale (leap seconds counted)."""
        return _day_start(self.day, self.time_system) + self.seconds

    @classmethod
    def from_uniform_seconds(cls, u: Fraction, time_system: str) -> CcsdsTime:
        """The time ``u`` exact seconds on ``time_system``'s uniform scale."""
        day = math.floor(u / 86400)
        while _day_start(day, time_system) > u:  # at most ~27 leap seconds back
            day -= 1
        while _day_start(day + 1, time_system) <= u:
            day += 1
        return cls(day, u - _day_start(day, time_system), time_system)

    def seconds_since(self, other: CcsdsTime) -> Fraction:
        """Exact elapsed seconds ``self - other`` (same time system; UTC leap seconds count)."""
        if other.time_system != self.time_system:
            raise ValueError(
                f"cannot subtract a {other.time_system} time from a {self.time_system} time "
                "(no conversion between time systems is made)"
            )
        return self.uniform_seconds() - other.uniform_seconds()

    def shifted(self, seconds: float | Fraction | int) -> CcsdsTime:
        """This time plus ``seconds`` (a float is taken at its exact binary value)."""
        return CcsdsTime.from_uniform_seconds(
            self.uniform_seconds() + Fraction(seconds), self.time_system
        )

    def rounded(self, decimals: int) -> CcsdsTime:
        """Nearest time with ``decimals`` fractional digits of seconds (half to even)."""
        scale = 10**decimals
        u = Fraction(round(self.uniform_seconds() * scale), scale)
        return CcsdsTime.from_uniform_seconds(u, self.time_system)

    def format(self, decimals: int | None = None, *, day_of_year: bool = False) -> str:
        """``YYYY-MM-DDThh:mm:ss[.d...]`` (or ``YYYY-DDDT...``) in the time's own system.

        ``decimals=None`` writes the seconds exactly, with as few digits as that takes;
        otherwise the time is rounded to ``decimals`` fractional digits first.
        """
        tm = self if decimals is None else self.rounded(decimals)
        whole = math.floor(tm.seconds)
        frac = tm.seconds - whole
        if decimals is None:
            decimals = _exact_decimals(frac)
        hh, rest = divmod(whole, 3600)
        mm, ss = divmod(rest, 60)
        if whole >= 86400:  # the leap second itself: 23:59:60
            hh, mm, ss = 23, 59, 60 + whole - 86400
        d = tm.date
        stamp = f"{d.year:04d}-{d.timetuple().tm_yday:03d}" if day_of_year else d.isoformat()
        out = f"{stamp}T{hh:02d}:{mm:02d}:{ss:02d}"
        if decimals > 0:
            out += "." + str(round(frac * 10**decimals)).zfill(decimals)
        return out

    def __str__(self) -> str:
        return self.format()


def _exact_decimals(frac: Fraction) -> int:
    """Digits needed to write ``frac`` (a fraction of a second) exactly in decimal."""
    if frac == 0:
        return 0
    den = frac.denominator
    twos = fives = 0
    while den % 2 == 0:
        den //= 2
        twos += 1
    while den % 5 == 0:
        den //= 5
        fives += 1
    if den != 1:
        raise ValueError(f"{frac} s has no finite decimal expansion")
    return max(twos, fives)


def parse_epoch(text: str, *, time_system: str = "UTC") -> CcsdsTime:
    """Parse a CCSDS time tag (504.0-B-2 6.8.9), the subset of ISO 8601 the AEM allows.

    ``YYYY-MM-DDThh:mm:ss[.d...][Z]`` or day-of-year ``YYYY-DDDThh:mm:ss[.d...][Z]``; all
    fields with leading zeros, any number of fractional digits (kept exactly). The ``Z``
    terminator means UTC and is refused in another ``time_system``; ``ss = 60`` is accepted
    only at 23:59 of a UTC leap-second day. Raises ``ValueError`` naming the broken field.
    """
    time_system = time_system.strip().upper()
    m = _TIME_RE.fullmatch(text.strip()) if isinstance(text, str) else None
    if m is None:
        raise ValueError(
            f"time {text!r} is not YYYY-MM-DDThh:mm:ss[.d...] or YYYY-DDDThh:mm:ss[.d...] "
            "(CCSDS 504.0-B-2 6.8.9; all fields with leading zeros)"
        )
    year, month, mday, yday, hh, mm, ss, frac, zulu = m.groups()
    year = int(year)
    if year < 1:
        raise ValueError(f"time {text!r}: year 0000 is not a calendar year")
    if zulu and time_system != "UTC":
        raise ValueError(f"time {text!r}: the 'Z' terminator means UTC, not {time_system}")
    try:
        if yday is not None:
            n_days = 366 if _dt.date(year, 12, 31).timetuple().tm_yday == 366 else 365
            if not 1 <= int(yday) <= n_days:
                raise ValueError(f"day of year {yday} out of range 001..{n_days:03d}")
            day = _dt.date(year, 1, 1).toordinal() + int(yday) - 1
        else:
            if not 1 <= int(month) <= 12:
                raise ValueError(f"month {month} out of range 01..12")
            day = _dt.date(year, int(month), int(mday)).toordinal()
    except ValueError as exc:
        raise ValueError(f"time {text!r}: {exc}") from None
    hh, mm, ss = int(hh), int(mm), int(ss)
    if hh > 23:
        raise ValueError(f"time {text!r}: hour {hh:02d} out of range 00..23")
    if mm > 59:
        raise ValueError(f"time {text!r}: minute {mm:02d} out of range 00..59")
    if ss == 60:
        if not (time_system == "UTC" and day in _LEAP_DAY_SET and hh == 23 and mm == 59):
            raise ValueError(
                f"time {text!r}: second 60 exists only at 23:59 of a UTC leap-second day "
                f"(time system {time_system}; the last leap second was 2016-12-31T23:59:60)"
            )
    elif ss > 59:
        raise ValueError(f"time {text!r}: second {ss:02d} out of range 00..59")
    seconds = Fraction(hh * 3600 + mm * 60 + ss)
    if frac:
        seconds += Fraction(int(frac), 10 ** len(frac))
    return CcsdsTime(day, seconds, time_system)


def _tag_count(text: str, time_system: str, days: dict) -> tuple[int, int]:
    """A time tag as ``(N, E)``: ``N / 10**E`` seconds on the uniform count of ``_day_start``.

    The data lines' fast path (exact integers, no Fraction); any tag it does not take as
    plainly valid goes through :func:`parse_epoch`, which raises the precise ``ValueError``.
    """
    m = _TIME_RE.fullmatch(text)
    if m is None:
        parse_epoch(text, time_system=time_system)
        raise AssertionError(text)  # pragma: no cover - parse_epoch raised
    year, month, mday, yday, hh, mm, ss, frac, zulu = m.groups()
    key = (year, month, mday, yday)
    day = days.get(key)
    if day is None:
        day = parse_epoch(text, time_system=time_system).day
        days[key] = day
    h, mi, sec = int(hh), int(mm), int(ss)
    leap = sec == 60 and time_system == "UTC" and day in _LEAP_DAY_SET and h == 23 and mi == 59
    if h > 23 or mi > 59 or (sec > 59 and not leap) or (zulu and time_system != "UTC"):
        parse_epoch(text, time_system=time_system)
        raise AssertionError(text)  # pragma: no cover - parse_epoch raised
    whole = _day_start(day, time_system) + h * 3600 + mi * 60 + sec
    if frac:
        return whole * 10 ** len(frac) + int(frac), len(frac)
    return whole, 0


# --------------------------------------------------------------------------------------------
# Frames and text values
# --------------------------------------------------------------------------------------------


def _canonical(value: str) -> str:
    """Text value for comparison: upper case, '_' equal to a blank, blanks collapsed (6.8.8)."""
    return " ".join(value.replace("_", " ").upper().split())


def is_spacecraft_body_frame(name: str) -> bool:
    """True for a SANA spacecraft body frame name (``SC_BODY_1``, ``STARTRACKER_2``, ...)."""
    return _BODY_FRAME_RE.fullmatch(_canonical(name)) is not None


# --------------------------------------------------------------------------------------------
# Errors and results
# --------------------------------------------------------------------------------------------


class AemError(ValueError):
    """A malformed or unsupported AEM file; the message names the file and the line."""

    def __init__(self, message: str, *, path: str | None = None, line: int | None = None):
        self.path = path
        self.line = line
        self.reason = message
        where = f"{path}" if path else "AEM"
        if line is not None:
            where += f", line {line}"
        super().__init__(f"{where}: {message}")


@dataclass(frozen=True, eq=False)
class AemSegment:
    """One metadata block and its data block.

    Attributes
    ----------
    metadata : every metadata keyword as written (values stripped), in file order.
    comments : ``COMMENT`` lines of the metadata block; ``data_comments`` those after
        ``DATA_START``.
    attitude_type : canonical ``ATTITUDE_TYPE`` (``"QUATERNION"``, ``"QUATERNION/DERIVATIVE"``,
        ...); only the quaternion columns are read, extra columns are checked for count only.
    inertial_frame, body_frame : the two ``REF_FRAME_*`` values, sorted by role.
    direction : ``"A2B"`` or ``"B2A"`` (ADM 2.0: always ``"A2B"``).
    quaternion_type : ``"FIRST"`` or ``"LAST"`` (ADM 2.0: always ``"LAST"``).
    conjugated : whether the file's quaternions were conjugated to give ``q_BN``.
    interpolation_method, interpolation_degree : as given, or ``None``.
    start_time, stop_time, useable_start_time, useable_stop_time : as given (or ``None``).
    time_tags : (N,) the data lines' time tags as written (:func:`parse_epoch` reads one).
    t : (N,) seconds since the file's epoch (:attr:`AemFile.epoch`).
    q_BN : (N, 4) scalar-last ``q_BN`` (inertial to body, see the module docstring).
    lines : (first, last) line numbers of the segment (``META_START`` .. ``DATA_STOP``).
    """

    metadata: Mapping[str, str]
    comments: tuple[str, ...]
    data_comments: tuple[str, ...]
    attitude_type: str
    inertial_frame: str
    body_frame: str
    direction: str
    quaternion_type: str
    conjugated: bool
    interpolation_method: str | None
    interpolation_degree: int | None
    start_time: CcsdsTime
    stop_time: CcsdsTime
    useable_start_time: CcsdsTime | None
    useable_stop_time: CcsdsTime | None
    time_tags: tuple[str, ...]
    t: NDArray[np.float64]
    q_BN: NDArray[np.float64]
    lines: tuple[int, int]

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True, eq=False)
class AemFile:
    """A whole AEM: header, epoch and segments; ``t``/``q_BN`` concatenate the segments.

    Concatenation rule: segments in file order, samples in file order, nothing dropped or
    merged (a sample repeated at a segment boundary, allowed by ADM 1.0, stays twice). All
    segments share ``time_system`` (the reader refuses otherwise) and ``t`` counts seconds
    from ``epoch``. :attr:`q_BN` refuses to mix segments whose frame pairs differ; read
    ``segments`` then. :attr:`metadata` is the first segment's.
    """

    path: str
    version: str
    header: Mapping[str, str]
    header_comments: tuple[str, ...]
    epoch: CcsdsTime
    time_system: str
    segments: tuple[AemSegment, ...] = field(default_factory=tuple)

    @property
    def t(self) -> NDArray[np.float64]:
        """(N,) seconds since :attr:`epoch`, all segments."""
        return np.concatenate([s.t for s in self.segments])

    @property
    def q_BN(self) -> NDArray[np.float64]:
        """(N, 4) ``q_BN`` scalar last, all segments (same frame pair required)."""
        pairs = {(_canonical(s.inertial_frame), _canonical(s.body_frame)) for s in self.segments}
        if len(pairs) > 1:
            raise ValueError(
                f"{self.path}: segments use different frame pairs {sorted(pairs)}; "
                "concatenated q_BN would mix frames, use .segments[i].q_BN"
            )
        return np.concatenate([s.q_BN for s in self.segments])

    @property
    def metadata(self) -> Mapping[str, str]:
        return self.segments[0].metadata

    @property
    def epoch_str(self) -> str:
        return self.epoch.format()


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------

_HEADER_KEYS = {
    1: ("CCSDS_AEM_VERS", "CREATION_DATE", "ORIGINATOR"),
    2: ("CCSDS_AEM_VERS", "CLASSIFICATION", "CREATION_DATE", "ORIGINATOR", "MESSAGE_ID"),
}
_HEADER_MANDATORY = ("CREATION_DATE", "ORIGINATOR")

_META_KEYS = {
    1: (
        "OBJECT_NAME", "OBJECT_ID", "CENTER_NAME", "REF_FRAME_A", "REF_FRAME_B",
        "ATTITUDE_DIR", "TIME_SYSTEM", "START_TIME", "USEABLE_START_TIME", "USEABLE_STOP_TIME",
        "STOP_TIME", "ATTITUDE_TYPE", "QUATERNION_TYPE", "EULER_ROT_SEQ", "RATE_FRAME",
        "INTERPOLATION_METHOD", "INTERPOLATION_DEGREE",
    ),
    2: (
        "OBJECT_NAME", "OBJECT_ID", "CENTER_NAME", "REF_FRAME_A", "REF_FRAME_B",
        "TIME_SYSTEM", "START_TIME", "USEABLE_START_TIME", "USEABLE_STOP_TIME", "STOP_TIME",
        "ATTITUDE_TYPE", "EULER_ROT_SEQ", "ANGVEL_FRAME", "INTERPOLATION_METHOD",
        "INTERPOLATION_DEGREE",
    ),
}  # fmt: skip
_META_MANDATORY = {
    1: ("OBJECT_NAME", "OBJECT_ID", "REF_FRAME_A", "REF_FRAME_B", "ATTITUDE_DIR",
        "TIME_SYSTEM", "START_TIME", "STOP_TIME", "ATTITUDE_TYPE"),
    2: ("OBJECT_NAME", "OBJECT_ID", "REF_FRAME_A", "REF_FRAME_B", "TIME_SYSTEM",
        "START_TIME", "STOP_TIME", "ATTITUDE_TYPE"),
}  # fmt: skip
_REMOVED_IN_V2 = {
    "ATTITUDE_DIR": "the direction is always from REF_FRAME_A to REF_FRAME_B",
    "QUATERNION_TYPE": "the component order is always Q1 Q2 Q3 QC (scalar last)",
    "RATE_FRAME": "angular velocities take ANGVEL_FRAME",
}

# Attitude types of each version; values = number of data columns after the epoch for the
# quaternion types this reader takes (None: valid, not supported).
_ATTITUDE_TYPES: dict[int, dict[str, int | None]] = {
    1: {
        "QUATERNION": 4, "QUATERNION/DERIVATIVE": 8, "QUATERNION/RATE": 7,
        "EULER ANGLE": None, "EULER ANGLE/RATE": None, "SPIN": None, "SPIN/NUTATION": None,
    },
    2: {
        "QUATERNION": 4, "QUATERNION/DERIVATIVE": 8, "QUATERNION/ANGVEL": 7,
        "EULER ANGLE": None, "EULER ANGLE/DERIVATIVE": None, "EULER ANGLE/ANGVEL": None,
        "SPIN": None, "SPIN/NUTATION": None, "SPIN/NUTATION MOM": None,
    },
}  # fmt: skip

_DELIMITERS = ("META_START", "META_STOP", "DATA_START", "DATA_STOP")


def _is_comment(s: str) -> bool:
    return s == "COMMENT" or (s.startswith("COMMENT") and s[7].isspace())


@dataclass
class _Block:
    """A segment under construction."""

    start: int
    values: dict[str, str] = field(default_factory=dict)
    where: dict[str, int] = field(default_factory=dict)
    comments: list[str] = field(default_factory=list)
    meta_stop: int = 0
    data_start: int = 0
    data_stop: int = 0
    data_comments: list[str] = field(default_factory=list)
    tags: list[str] = field(default_factory=list)
    counts: list[tuple[int, int]] = field(default_factory=list)  # (N, E), see _tag_count
    quats: list[list[float]] = field(default_factory=list)
    data_lines: list[int] = field(default_factory=list)
    # filled in by _finish_metadata
    info: dict = field(default_factory=dict)


class _Reader:
    def __init__(self, path: str, text: str):
        self.path = path
        self.text = text
        self.version: int = 0
        self.version_text = ""
        self.header: dict[str, str] = {}
        self.header_where: dict[str, int] = {}
        self.header_comments: list[str] = []
        self.blocks: list[_Block] = []
        self.time_system: str | None = None
        self.time_system_line = 0
        self.days: dict = {}  # date fields -> day ordinal, for _tag_count

    def error(self, message: str, line: int | None) -> AemError:
        return AemError(message, path=self.path, line=line)

    # --- KVN --------------------------------------------------------------------------------

    def kvn(self, s: str, n: int, section: str) -> tuple[str, str]:
        if "=" not in s:
            raise self.error(f"expected 'KEYWORD = value' in the {section}, got {s!r}", n)
        key, value = (part.strip() for part in s.split("=", 1))
        if not _KEYWORD_RE.fullmatch(key):
            raise self.error(
                f"bad keyword {key!r} in the {section} (keywords are upper case, no blanks: "
                "504.0-B-2 6.7.3)",
                n,
            )
        if not value:
            raise self.error(f"{key} has an empty value (504.0-B-2 6.8.7)", n)
        return key, value

    def unknown_key(self, key: str, n: int, section: str, allowed: Sequence[str]) -> AemError:
        if self.version == 2 and key in _REMOVED_IN_V2:
            return self.error(
                f"{key} is an ADM 1.0 keyword, removed in ADM 2.0 (504.0-B-2 annex J): "
                f"{_REMOVED_IN_V2[key]}",
                n,
            )
        return self.error(
            f"unknown keyword {key!r} in the {section} of an AEM {self.version_text} "
            f"(allowed: {', '.join(allowed)})",
            n,
        )

    # --- the state machine -------------------------------------------------------------------

    def parse(self) -> None:
        state = "start"
        block: _Block | None = None
        n = 0
        for n, raw in enumerate(self.text.splitlines(), start=1):
            s = raw.strip()
            if not s:
                continue  # blank lines anywhere (6.6.4)
            if state == "start":
                key, value = self.kvn(s, n, "header") if "=" in s else ("", "")
                if key != "CCSDS_AEM_VERS":
                    raise self.error(
                        f"the first line must be 'CCSDS_AEM_VERS = 1.0' or '= 2.0', got {s!r}",
                        n,
                    )
                self.set_version(value, n)
                state = "header"
            elif state == "header":
                if s == "META_START":
                    for key in _HEADER_MANDATORY:
                        if key not in self.header:
                            raise self.error(f"the header lacks mandatory {key}", n)
                    try:
                        parse_epoch(self.header["CREATION_DATE"], time_system="UTC")
                    except ValueError as exc:
                        line = self.header_where["CREATION_DATE"]
                        raise self.error(f"CREATION_DATE (UTC): {exc}", line) from None
                    block = _Block(start=n)
                    state = "meta"
                elif _is_comment(s):
                    if len(self.header) > 1:
                        raise self.error(
                            "a header COMMENT must come right after CCSDS_AEM_VERS, before "
                            "the other header keywords (504.0-B-2 6.10.3)",
                            n,
                        )
                    self.header_comments.append(s[8:])
                elif s in _DELIMITERS:
                    raise self.error(f"{s} before META_START", n)
                else:
                    key, value = self.kvn(s, n, "header")
                    allowed = _HEADER_KEYS[self.version]
                    if key not in allowed:
                        raise self.unknown_key(key, n, "header", allowed)
                    if key in self.header:
                        raise self.error(
                            f"{key} repeated (first at line {self.header_where[key]})", n
                        )
                    self.header[key] = value
                    self.header_where[key] = n
            elif state == "meta":
                assert block is not None
                if s == "META_STOP":
                    block.meta_stop = n
                    self.finish_metadata(block)
                    state = "between"
                elif _is_comment(s):
                    if block.values:
                        raise self.error(
                            "a metadata COMMENT must come right after META_START, before "
                            "OBJECT_NAME (504.0-B-2 6.10.3)",
                            n,
                        )
                    block.comments.append(s[8:])
                elif s in _DELIMITERS:
                    raise self.error(
                        f"{s} inside the metadata block started at line {block.start} "
                        "(META_STOP missing)",
                        n,
                    )
                else:
                    key, value = self.kvn(s, n, "metadata")
                    allowed = _META_KEYS[self.version]
                    if key not in allowed:
                        raise self.unknown_key(key, n, "metadata", allowed)
                    if key in block.values:
                        raise self.error(f"{key} repeated (first at line {block.where[key]})", n)
                    block.values[key] = value
                    block.where[key] = n
            elif state == "between":
                assert block is not None
                if s != "DATA_START":
                    raise self.error(
                        f"expected DATA_START after META_STOP (line {block.meta_stop}), got {s!r}",
                        n,
                    )
                block.data_start = n
                state = "data"
            elif state == "data":
                assert block is not None
                if s == "DATA_STOP":
                    if not block.counts:
                        raise self.error(
                            f"the data block started at line {block.data_start} has no data lines",
                            n,
                        )
                    block.data_stop = n
                    self.blocks.append(block)
                    state = "after"
                elif _is_comment(s):
                    if block.counts:
                        raise self.error(
                            "COMMENT between data lines: comments may only follow DATA_START "
                            "(504.0-B-2 6.10.3)",
                            n,
                        )
                    block.data_comments.append(s[8:])
                elif s in _DELIMITERS or s.split()[0] in _DELIMITERS or "=" in s:
                    raise self.error(
                        f"{s.split()[0]!r} inside the data block started at line "
                        f"{block.data_start}: DATA_STOP missing",
                        n,
                    )
                else:
                    self.data_line(block, s, n)
            elif state == "after":
                if s == "META_START":
                    block = _Block(start=n)
                    state = "meta"
                elif _is_comment(s):
                    raise self.error(
                        "COMMENT after DATA_STOP: comments may only follow CCSDS_AEM_VERS, "
                        "META_START or DATA_START (504.0-B-2 6.10.3)",
                        n,
                    )
                else:
                    raise self.error(
                        f"expected META_START or the end of the file after DATA_STOP, got {s!r}",
                        n,
                    )
        end = f"end of file at line {n}"
        if state == "start":
            raise self.error("empty file: no CCSDS_AEM_VERS line", None)
        if state == "header":
            raise self.error(f"no META_START: the file has no segment ({end})", n)
        if state == "meta":
            assert block is not None
            raise self.error(
                f"the metadata block started at line {block.start} lacks META_STOP ({end})", n
            )
        if state == "between":
            assert block is not None
            raise self.error(f"no DATA_START after META_STOP at line {block.meta_stop}", n)
        if state == "data":
            assert block is not None
            raise self.error(
                f"the data block started at line {block.data_start} lacks DATA_STOP ({end})", n
            )

    def set_version(self, value: str, n: int) -> None:
        if not re.fullmatch(r"\d+(?:\.\d+)?", value) or float(value) not in (1.0, 2.0):
            raise self.error(
                f"unsupported CCSDS_AEM_VERS = {value}: this reader knows 1.0 "
                "(504.0-B-1) and 2.0 (504.0-B-2)",
                n,
            )
        self.version = int(float(value))
        self.version_text = value
        self.header["CCSDS_AEM_VERS"] = value
        self.header_where["CCSDS_AEM_VERS"] = n

    # --- metadata -----------------------------------------------------------------------------

    def time_value(self, block: _Block, key: str, ts: str) -> CcsdsTime | None:
        if key not in block.values:
            return None
        try:
            return parse_epoch(block.values[key], time_system=ts)
        except ValueError as exc:
            raise self.error(f"{key}: {exc}", block.where[key]) from None

    def finish_metadata(self, block: _Block) -> None:
        v, values, where = self.version, block.values, block.where
        for key in _META_MANDATORY[v]:
            if key not in values:
                raise self.error(
                    f"the metadata block started at line {block.start} lacks mandatory {key}",
                    block.meta_stop,
                )
        ts = values["TIME_SYSTEM"].upper()
        if self.time_system is None:
            self.time_system, self.time_system_line = ts, where["TIME_SYSTEM"]
        elif ts != self.time_system:
            raise self.error(
                f"TIME_SYSTEM = {ts} differs from {self.time_system} (line "
                f"{self.time_system_line}): segments on different time scales cannot share one "
                "time axis",
                where["TIME_SYSTEM"],
            )

        att = _canonical(values["ATTITUDE_TYPE"])
        types = _ATTITUDE_TYPES[v]
        if att not in types:
            raise self.error(
                f"ATTITUDE_TYPE = {values['ATTITUDE_TYPE']} is not an ADM {self.version_text} "
                f"attitude type ({', '.join(t.replace(' ', '_') for t in types)})",
                where["ATTITUDE_TYPE"],
            )
        if types[att] is None:
            raise self.error(
                f"ATTITUDE_TYPE = {values['ATTITUDE_TYPE']} is valid but not supported: "
                "read_aem reads the quaternion attitude types only",
                where["ATTITUDE_TYPE"],
            )

        if v == 1:
            direction = _canonical(values["ATTITUDE_DIR"])
            if direction not in ("A2B", "B2A"):
                raise self.error(
                    f"ATTITUDE_DIR = {values['ATTITUDE_DIR']} must be A2B or B2A",
                    where["ATTITUDE_DIR"],
                )
            if "QUATERNION_TYPE" not in values:
                raise self.error(
                    f"the metadata block started at line {block.start} lacks QUATERNION_TYPE "
                    "(FIRST or LAST), mandatory with quaternions in ADM 1.0",
                    block.meta_stop,
                )
            qtype = _canonical(values["QUATERNION_TYPE"])
            if qtype not in ("FIRST", "LAST"):
                raise self.error(
                    f"QUATERNION_TYPE = {values['QUATERNION_TYPE']} must be FIRST or LAST",
                    where["QUATERNION_TYPE"],
                )
        else:
            direction, qtype = "A2B", "LAST"

        frame_a, frame_b = values["REF_FRAME_A"], values["REF_FRAME_B"]
        body_a, body_b = is_spacecraft_body_frame(frame_a), is_spacecraft_body_frame(frame_b)
        if body_a == body_b:
            which = "both" if body_a else "neither of"
            raise self.error(
                f"{which} REF_FRAME_A = {frame_a} and REF_FRAME_B = {frame_b} "
                f"{'are' if body_a else 'is'} a spacecraft body frame (SC_BODY_n, ...): "
                "q_BN needs one inertial and one body frame",
                where["REF_FRAME_B"],
            )
        inertial, body = (frame_b, frame_a) if body_a else (frame_a, frame_b)
        # The file's rotation goes "from" frame A (A2B) or B (B2A); q_BN goes from the inertial
        # frame to the body, so conjugate when the file's rotation starts at the body.
        from_body = body_a if direction == "A2B" else body_b

        method = values.get("INTERPOLATION_METHOD")
        degree: int | None = None
        if "INTERPOLATION_DEGREE" in values:
            text = values["INTERPOLATION_DEGREE"]
            if not re.fullmatch(r"\+?\d+", text):
                raise self.error(
                    f"INTERPOLATION_DEGREE = {text} must be a non-negative integer",
                    where["INTERPOLATION_DEGREE"],
                )
            degree = int(text)
        elif method is not None and v == 2:
            raise self.error(
                "INTERPOLATION_METHOD given without INTERPOLATION_DEGREE (504.0-B-2 table 4-3: "
                "the degree must be used with the method)",
                where["INTERPOLATION_METHOD"],
            )

        start = self.time_value(block, "START_TIME", ts)
        stop = self.time_value(block, "STOP_TIME", ts)
        assert start is not None and stop is not None
        if stop.seconds_since(start) < 0:
            raise self.error(
                f"STOP_TIME {values['STOP_TIME']} is before START_TIME {values['START_TIME']}",
                where["STOP_TIME"],
            )
        block.info = {
            "time_system": ts,
            "attitude_type": att,  # the quaternion types have no blank to restore
            "n_values": types[att],
            "direction": direction,
            "quaternion_type": qtype,
            "inertial_frame": inertial,
            "body_frame": body,
            "conjugated": from_body,
            "interpolation_method": method,
            "interpolation_degree": degree,
            "start_time": start,
            "stop_time": stop,
            "useable_start_time": self.time_value(block, "USEABLE_START_TIME", ts),
            "useable_stop_time": self.time_value(block, "USEABLE_STOP_TIME", ts),
        }

    # --- data ---------------------------------------------------------------------------------

    def data_line(self, block: _Block, s: str, n: int) -> None:
        info = block.info
        tokens = s.split()
        expected = info["n_values"]
        if len(tokens) - 1 != expected:
            raise self.error(
                f"expected the epoch and {expected} values for ATTITUDE_TYPE = "
                f"{info['attitude_type']} (504.0-B-2 table 4-4), got {len(tokens) - 1} values",
                n,
            )
        try:
            count, exp = _tag_count(tokens[0], info["time_system"], self.days)
        except ValueError as exc:
            raise self.error(f"bad epoch: {exc}", n) from None
        values = []
        for col, tok in enumerate(tokens[1:5], start=2):
            if not _NUMBER_RE.fullmatch(tok):
                raise self.error(f"value {tok!r} (column {col}) is not a number", n)
            values.append(float(tok))
        for col, tok in enumerate(tokens[5:], start=6):
            if not _NUMBER_RE.fullmatch(tok):
                raise self.error(f"value {tok!r} (column {col}) is not a number", n)
        if block.counts:
            prev, prev_exp = block.counts[-1]
            later = count * 10**prev_exp > prev * 10**exp
        if block.counts and not later:
            raise self.error(
                f"epoch {tokens[0]} is not after the previous line's {block.tags[-1]}: data "
                "lines must be in increasing time, without repeats (504.0-B-2 4.2.4.8.1)",
                n,
            )
        if info["quaternion_type"] == "FIRST":
            values = values[1:] + values[:1]  # QC Q1 Q2 Q3 -> Q1 Q2 Q3 QC
        block.tags.append(tokens[0])
        block.counts.append((count, exp))
        block.quats.append(values)
        block.data_lines.append(n)


def read_aem(
    path: str | os.PathLike[str],
    *,
    epoch: str | CcsdsTime | None = None,
    normalize: bool = False,
    norm_tolerance: float = 1e-3,
) -> AemFile:
    """Read a KVN AEM, version 1.0 or 2.0, into times and ``q_BN``.

    Parameters
    ----------
    path : the ``.aem`` file.
    epoch : time 0 of the returned ``t``: a time tag (string, in the file's TIME_SYSTEM) or a
        :class:`CcsdsTime`. Default: the first data line's epoch.
    normalize : divide each quaternion by its norm (default: return the file's numbers).
    norm_tolerance : largest accepted ``| |q| - 1 |`` of a data line (default 1e-3, loose
        enough for the 5-digit quaternions of the standard's own examples).

    Returns
    -------
    AemFile with ``t`` (N,) seconds since ``epoch``, ``q_BN`` (N, 4) scalar last (inertial to
    body, see the module docstring), ``segments`` and the header. Every malformed or
    unsupported input raises :class:`AemError` (a ``ValueError``) naming the line.
    """
    if not 0 < norm_tolerance < 1:
        raise ValueError(f"norm_tolerance must be in (0, 1); got {norm_tolerance}")
    name = str(path)
    raw = Path(path).read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise AemError("not ASCII/UTF-8 text", path=name, line=line) from None
    reader = _Reader(name, text)
    reader.parse()
    ts = reader.time_system
    assert ts is not None and reader.blocks

    if epoch is None:
        first, first_exp = reader.blocks[0].counts[0]
        t0 = CcsdsTime.from_uniform_seconds(Fraction(first, 10**first_exp), ts)
    elif isinstance(epoch, CcsdsTime):
        if epoch.time_system != ts:
            raise ValueError(f"epoch is in {epoch.time_system}, the file in {ts}")
        t0 = epoch
    else:
        t0 = parse_epoch(epoch, time_system=ts)

    segments = []
    for block in reader.blocks:
        q = np.array(block.quats, dtype=float)
        norms = np.linalg.norm(q, axis=1)
        bad = np.flatnonzero(~(np.abs(norms - 1.0) <= norm_tolerance))
        if bad.size:
            i = int(bad[0])
            raise AemError(
                f"quaternion norm {norms[i]:.6g} differs from 1 by more than "
                f"norm_tolerance = {norm_tolerance:g}",
                path=name,
                line=block.data_lines[i],
            )
        if normalize:
            q = q / norms[:, None]
        if block.info["conjugated"]:
            q[:, :3] = 0.0 - q[:, :3]  # conjugate (0.0 - x: no negative zeros)
        # Exact differences in integers, one correctly rounded division per sample.
        u0 = t0.uniform_seconds()
        p, r = u0.numerator, u0.denominator
        t = np.array([(c * r - p * 10**e) / (r * 10**e) for c, e in block.counts])
        info = block.info
        segments.append(
            AemSegment(
                metadata=dict(block.values),
                comments=tuple(block.comments),
                data_comments=tuple(block.data_comments),
                attitude_type=info["attitude_type"],
                inertial_frame=info["inertial_frame"],
                body_frame=info["body_frame"],
                direction=info["direction"],
                quaternion_type=info["quaternion_type"],
                conjugated=info["conjugated"],
                interpolation_method=info["interpolation_method"],
                interpolation_degree=info["interpolation_degree"],
                start_time=info["start_time"],
                stop_time=info["stop_time"],
                useable_start_time=info["useable_start_time"],
                useable_stop_time=info["useable_stop_time"],
                time_tags=tuple(block.tags),
                t=t,
                q_BN=q,
                lines=(block.start, block.data_stop),
            )
        )
    return AemFile(
        path=name,
        version=reader.version_text,
        header=dict(reader.header),
        header_comments=tuple(reader.header_comments),
        epoch=t0,
        time_system=ts,
        segments=tuple(segments),
    )


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


def _text_value(value: object, name: str) -> str:
    """A KVN text value: printable ASCII, not blank, one case only (504.0-B-2 6.6.3, 6.8.6)."""
    if not isinstance(value, str) or not value.strip():
        raise ValueError(f"{name} must be a non-empty string; got {value!r}")
    if value != value.strip():
        raise ValueError(f"{name} must not start or end with blanks; got {value!r}")
    if not all(" " <= ch <= "~" for ch in value):
        raise ValueError(f"{name} must be printable ASCII (504.0-B-2 6.6.3); got {value!r}")
    if value != value.upper() and value != value.lower():
        raise ValueError(
            f"{name} must be all upper case or all lower case (504.0-B-2 6.8.6); got {value!r}"
        )
    return value


def _frame_value(value: object, name: str) -> str:
    if not isinstance(value, str) or not re.fullmatch(r"[A-Z][A-Z0-9_\-]*", value, re.ASCII):
        raise ValueError(
            f"{name} must be an upper-case frame name such as EME2000, ICRF or SC_BODY_1; "
            f"got {value!r}"
        )
    return value


def _as_time(value: object, name: str, time_system: str) -> CcsdsTime:
    if isinstance(value, CcsdsTime):
        if value.time_system != time_system:
            raise ValueError(f"{name} is in {value.time_system}, time_system is {time_system}")
        return value
    if isinstance(value, _dt.datetime):
        if value.tzinfo is not None:
            if time_system != "UTC":
                raise ValueError(
                    f"{name} is a time-zone aware datetime, which only fits time_system UTC"
                )
            value = value.astimezone(_dt.UTC).replace(tzinfo=None)
        sod = value.hour * 3600 + value.minute * 60 + value.second
        return CcsdsTime(
            value.toordinal(), Fraction(sod) + Fraction(value.microsecond, 10**6), time_system
        )
    if isinstance(value, str):
        try:
            return parse_epoch(value, time_system=time_system)
        except ValueError as exc:
            raise ValueError(f"{name}: {exc}") from None
    raise ValueError(f"{name} must be a time string, a datetime or a CcsdsTime; got {value!r}")


def _format_ticks(ticks: list[int], exp: int, decimals: int, time_system: str) -> list[str]:
    """Calendar tags of uniform counts ``k / 10**exp`` s, with ``decimals`` <= ``exp`` digits.

    Equal to ``CcsdsTime.from_uniform_seconds(...).format(decimals)`` for counts whose last
    ``exp - decimals`` digits are zero, in integers (fast for long files).
    """
    scale = 10**exp
    dates: dict[int, str] = {}
    out = []
    day = ticks[0] // (86400 * scale)
    for k in ticks:
        while _day_start(day, time_system) * scale > k:
            day -= 1
        while _day_start(day + 1, time_system) * scale <= k:
            day += 1
        whole, frac = divmod(k - _day_start(day, time_system) * scale, scale)
        if whole >= 86400:  # the leap second itself
            hh, mm, ss = 23, 59, 60 + whole - 86400
        else:
            hh, rest = divmod(whole, 3600)
            mm, ss = divmod(rest, 60)
        stamp = dates.get(day)
        if stamp is None:
            stamp = dates[day] = _dt.date.fromordinal(day).isoformat()
        tag = f"{stamp}T{hh:02d}:{mm:02d}:{ss:02d}"
        if decimals:
            tag += "." + str(frac).zfill(exp)[:decimals]
        out.append(tag)
    return out


def _format_component(x: float) -> str:
    """16 significant digits (504.0-B-2 6.8.4.2: a mantissa of at most 16 digits), no -0."""
    return f"{x + 0.0:.15e}" if x != 0.0 else "0.000000000000000e+00"


def write_aem(
    path: str | os.PathLike[str],
    t: ArrayLike,
    q_BN: ArrayLike,
    *,
    epoch: str | _dt.datetime | CcsdsTime,
    object_name: str,
    object_id: str,
    ref_frame_a: str = "EME2000",
    ref_frame_b: str = "SC_BODY_1",
    time_system: str = "UTC",
    originator: str = "ATTITUDE LAB",
    interpolation: str | None = "LAGRANGE",
    interpolation_degree: int | None = None,
    center_name: str | None = None,
    message_id: str | None = None,
    comments: Sequence[str] = (),
    creation_date: str | _dt.datetime | None = None,
    time_decimals: int = 14,
    cancel: CancelToken | None = None,
) -> Path:
    """Write ``q_BN`` sampled at ``t`` as a KVN AEM, version 2.0, one segment; atomically.

    Parameters
    ----------
    t : (N,) seconds since ``epoch``, strictly increasing, N >= 1; each value is taken at its
        shortest decimal form (``repr``) and rounded to ``time_decimals`` digits, so a ``t``
        with at most that many decimals (any ``t >= 1000`` s) reads back bit for bit and any
        other to within 5e-15 s plus half a float spacing of ``t`` (< 1e-14 s for t < 1000 s).
    q_BN : (N, 4) scalar-last unit quaternions (``| |q| - 1 | <= 1e-6``), inertial to body.
        Written unchanged as ``Q1 Q2 Q3 QC`` with 16 significant digits (error <= 5e-17).
    epoch : time 0, a CCSDS time string (``YYYY-MM-DDThh:mm:ss[.d...]`` or day-of-year form),
        a ``datetime`` or a :class:`CcsdsTime`, in ``time_system`` (a scenario's
        ``[propagation] epoch``, default :data:`DEFAULT_EPOCH`). No time-scale conversion.
    object_name, object_id : the spacecraft; ``object_id = "UNKNOWN"`` is the standard's value
        for an object without an international designator (table 4-3).
    ref_frame_a, ref_frame_b : the inertial frame (default ``EME2000``; not a spacecraft body
        frame) and the body frame (default ``SC_BODY_1``; must be one).
    time_system : one of :data:`WRITABLE_TIME_SYSTEMS` (default ``UTC``).
    originator : ``ORIGINATOR`` (default ``ATTITUDE LAB``).
    interpolation, interpolation_degree : ``INTERPOLATION_METHOD`` (``LAGRANGE``, ``HERMITE``,
        ``LINEAR``; ``None`` omits both keywords) and its degree, default ``min(7, N - 1)``
        (``LINEAR``: 1). Both are omitted for a single sample.
    center_name, message_id, comments : optional ``CENTER_NAME``, ``MESSAGE_ID`` and metadata
        ``COMMENT`` lines.
    creation_date : ``CREATION_DATE`` (UTC); default now.
    time_decimals : fractional digits of the time tags (default 14, the most the standard's
        16-digit fixed-point limit leaves to ``ss.``, i.e. 1e-14 s); trailing zeros common to
        all lines are dropped, keeping at least 3.
    cancel : a token with ``is_set()`` (e.g. ``threading.Event``), checked every
        :data:`CANCEL_EVERY` samples; once set,
        :class:`~propagation.core.limits.PropagationCancelled`
        is raised and no file is written.

    Raises ``ValueError`` naming the argument and the rule for every bad input.
    """
    t_arr = np.asarray(t, dtype=float)
    q_arr = np.asarray(q_BN, dtype=float)
    if t_arr.ndim != 1 or t_arr.size == 0:
        raise ValueError(f"t must have shape (N,) with N >= 1; got shape {t_arr.shape}")
    if q_arr.shape != (t_arr.size, 4):
        raise ValueError(
            f"q_BN must have shape (N, 4) = ({t_arr.size}, 4) as [x, y, z, w]; "
            f"got shape {q_arr.shape}"
        )
    if not np.all(np.isfinite(t_arr)):
        raise ValueError("t must be finite; got NaN or infinite values")
    if not np.all(np.isfinite(q_arr)):
        raise ValueError("q_BN must be finite; got NaN or infinite components")
    norm_err = np.abs(np.linalg.norm(q_arr, axis=1) - 1.0)
    if np.any(norm_err > 1e-6):
        i = int(np.argmax(norm_err > 1e-6))
        raise ValueError(
            f"q_BN[{i}] has norm {1.0 + norm_err[i]:.9g}: the AEM carries unit quaternions "
            "(| |q| - 1 | <= 1e-6); normalise first"
        )
    if not (isinstance(time_decimals, int) and 0 <= time_decimals <= 14):
        raise ValueError(
            f"time_decimals must be an integer in 0..14 (ss. plus 14 digits is the 16-digit "
            f"limit of 504.0-B-2 6.8.4.1); got {time_decimals!r}"
        )
    time_system = _text_value(time_system, "time_system").upper()
    if time_system not in WRITABLE_TIME_SYSTEMS:
        raise ValueError(
            f"time_system must be one of {', '.join(WRITABLE_TIME_SYSTEMS)}; got {time_system!r}"
        )
    object_name = _text_value(object_name, "object_name")
    object_id = _text_value(object_id, "object_id")
    originator = _text_value(originator, "originator")
    ref_frame_a = _frame_value(ref_frame_a, "ref_frame_a")
    ref_frame_b = _frame_value(ref_frame_b, "ref_frame_b")
    if is_spacecraft_body_frame(ref_frame_a):
        raise ValueError(
            f"ref_frame_a = {ref_frame_a} is a spacecraft body frame: frame A is the inertial "
            "frame of q_BN (e.g. EME2000, ICRF)"
        )
    if not is_spacecraft_body_frame(ref_frame_b):
        raise ValueError(
            f"ref_frame_b = {ref_frame_b} is not a spacecraft body frame (SC_BODY_1, ...): "
            "frame B is the body frame of q_BN"
        )
    optional: list[tuple[str, str]] = []
    if center_name is not None:
        optional.append(("CENTER_NAME", _text_value(center_name, "center_name")))
    header_extra = []
    if message_id is not None:
        header_extra.append(("MESSAGE_ID", _text_value(message_id, "message_id")))
    comment_lines = []
    for i, c in enumerate(comments):
        if not isinstance(c, str) or not all(" " <= ch <= "~" for ch in c):
            raise ValueError(f"comments[{i}] must be printable ASCII text; got {c!r}")
        comment_lines.append(f"COMMENT {c}".rstrip())

    n = t_arr.size
    if interpolation is not None and n > 1:
        method = _text_value(interpolation, "interpolation").upper()
        if not _KEYWORD_RE.fullmatch(method):
            raise ValueError(f"interpolation must be a word such as LAGRANGE; got {method!r}")
        if interpolation_degree is None:
            degree = 1 if method == "LINEAR" else min(7, n - 1)
        elif isinstance(interpolation_degree, bool) or not isinstance(interpolation_degree, int):
            raise ValueError(
                f"interpolation_degree must be an integer; got {interpolation_degree!r}"
            )
        else:
            degree = interpolation_degree
        if not 1 <= degree <= n - 1:
            raise ValueError(
                f"interpolation_degree = {degree} needs {degree + 1} samples and 1 <= degree; "
                f"the file has {n} (504.0-B-2 4.2.4.8.4)"
            )
        if method == "LINEAR" and degree != 1:
            raise ValueError(f"interpolation LINEAR has degree 1; got {degree}")
        optional_interp = [("INTERPOLATION_METHOD", method), ("INTERPOLATION_DEGREE", str(degree))]
    else:
        optional_interp = []

    t0 = _as_time(epoch, "epoch", time_system)
    if _exact_decimals(t0.seconds - math.floor(t0.seconds)) > time_decimals:
        raise ValueError(
            f"epoch {t0} has more fractional digits than time_decimals = {time_decimals}"
        )
    created: str | _dt.datetime
    if creation_date is None:
        created = _dt.datetime.now(_dt.UTC).replace(tzinfo=None)
    else:
        created = creation_date
    created_str = _as_time(created, "creation_date", "UTC").format(
        None if isinstance(created, str) else 0
    )

    # Tags: epoch + t, t taken at its shortest round-trip decimal (repr: 64.1, not the binary
    # 64.09999999999999431...), rounded once (half to even) to time_decimals digits; integer
    # "ticks" of 10**-time_decimals s on the uniform count. A t of at most time_decimals
    # decimals (every t >= 1000 s) reads back bit for bit.
    scale = 10**time_decimals
    u0_ticks = int(
        t0.uniform_seconds() * scale
    )  # exact: the epoch has at most time_decimals digits
    ticks = []
    for i, x in enumerate(t_arr.tolist()):
        if i % CANCEL_EVERY == 0:
            check_cancel(cancel)
        num, den = Decimal(repr(x)).as_integer_ratio()
        quo, rem = divmod(num * scale, den)
        if 2 * rem > den or (2 * rem == den and quo % 2):
            quo += 1
        ticks.append(u0_ticks + quo)
    for i in range(1, n):
        if ticks[i] <= ticks[i - 1]:
            raise ValueError(
                f"t must be strictly increasing at a resolution of 1e-{time_decimals} s "
                f"(504.0-B-2 4.2.4.8.1); t[{i - 1}] = {float(t_arr[i - 1])!r}, "
                f"t[{i}] = {float(t_arr[i])!r}"
            )
    zeros = time_decimals
    for k in ticks:
        z = 0
        while z < zeros and k % 10 == 0:
            k //= 10
            z += 1
        zeros = min(zeros, z)
        if zeros == 0:
            break
    decimals = min(time_decimals, max(3, time_decimals - zeros))
    stamps = _format_ticks(ticks, time_decimals, decimals, time_system)

    def kv(key: str, value: str) -> str:
        return f"{key:<20} = {value}"

    lines = [
        kv("CCSDS_AEM_VERS", AEM_VERSION),
        kv("CREATION_DATE", created_str),
        kv("ORIGINATOR", originator),
        *(kv(k, v) for k, v in header_extra),
        "",
        "META_START",
        *comment_lines,
        kv("OBJECT_NAME", object_name),
        kv("OBJECT_ID", object_id),
        *(kv(k, v) for k, v in optional),
        kv("REF_FRAME_A", ref_frame_a),
        kv("REF_FRAME_B", ref_frame_b),
        kv("TIME_SYSTEM", time_system),
        kv("START_TIME", stamps[0]),
        kv("STOP_TIME", stamps[-1]),
        kv("ATTITUDE_TYPE", "QUATERNION"),
        *(kv(k, v) for k, v in optional_interp),
        "META_STOP",
        "",
        "DATA_START",
    ]
    for i, (stamp, q) in enumerate(zip(stamps, q_arr, strict=True)):
        if i % CANCEL_EVERY == 0:
            check_cancel(cancel)
        lines.append(f"{stamp} " + " ".join(_format_component(c) for c in q))
    lines.append("DATA_STOP")
    for i, line in enumerate(lines, start=1):
        if len(line) > _MAX_LINE:
            raise ValueError(
                f"line {i} of the AEM would be {len(line)} characters, over the 254 of "
                f"504.0-B-2 6.6.1: shorten it ({line[:40]!r}...)"
            )
    content = "\n".join(lines) + "\n"
    check_cancel(cancel)

    def write(fh: IO) -> None:
        fh.write(content)

    return atomic_write(path, write)


class RunSource(Protocol):
    """What :func:`write_run_aem` reads of the run's source (a
    :class:`~propagation.scenarios.scenario.Scenario` is one): its name and epoch."""

    @property
    def name(self) -> str: ...

    @property
    def epoch(self) -> str: ...


def write_run_aem(
    path: str | os.PathLike[str],
    scenario: RunSource,
    trajectory: Trajectory,
    *,
    ref_frame_a: str = "EME2000",
    cancel: CancelToken | None = None,
) -> Path:
    """Write a propagated scenario as the AEM that ``attitude propagate --out run.aem`` and the
    viewer's AEM download both give: ``trajectory.q`` ``(N, 4)`` unchanged, time 0 at the
    scenario's epoch, ``OBJECT_NAME`` the scenario's name in upper case, the method in a
    comment. A name, epoch or ``ref_frame_a`` the AEM cannot carry raises ``ValueError``.
    """
    return write_aem(
        path,
        trajectory.t,
        trajectory.q,
        epoch=scenario.epoch,
        object_name=scenario.name.upper(),
        object_id="UNKNOWN",  # the standard's value without an international designator
        ref_frame_a=ref_frame_a,
        comments=[f"Attitude Lab propagation, method {trajectory.method}"],
        cancel=cancel,
    )
