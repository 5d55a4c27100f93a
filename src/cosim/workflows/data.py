"""Measured damper-rig data: native CSV or any CSV described by a dataset card YAML.

Native CSV: header ``time, displacement, velocity, voltage, force`` (s, m, m/s, V, N),
optional ``temperature`` (K). A dataset card (see ``docs/rig-data.md`` and
``../shared/data/dyke-mr-damper/dataset.yaml``) names the file, maps project quantities
to its columns and gives each column's unit; values are converted to SI with pint.

Checks, each a :class:`DataError` naming the file, line and column, and never echoing the
file's text: a card's ``file:`` outside the card's folder, card fields of the wrong type,
duplicate keys and alias bombs (:func:`cosim.engine.scenario.read_yaml_text`); a file that
is not UTF-8 text (UTF-16, NUL bytes), lines longer than :data:`MAX_LINE` characters,
more than :data:`MAX_ROWS` rows; missing columns, non-numeric values, NaN and inf; unknown
or wrong-dimension units; non-increasing time; gaps and irregular sampling
(:func:`sampling`). A record with gaps is refused, never interpolated over: the error
lists its regular segments, and a card's ``segment: N`` (or ``segment=N``) loads one.

Time starts at 0: the first time stamp is subtracted (kept as ``meta["time_origin_s"]``);
stamps of 10^6 or more (epoch seconds) are subtracted in decimal arithmetic, so an epoch
record loads to the same times as the same record stamped from 0.

Memory: the file is read in blocks of :data:`CHUNK_CHARS` characters into preallocated
arrays of the mapped columns only; peak memory is about 8 bytes x (mapped columns + 3) per
row plus about 10 MB for the block being parsed, whatever the rows hold (a 278 MB file: 291 MB peak RSS).

Sign convention as the project's: displacement and velocity positive in compression,
force positive when it resists compression.
"""
from __future__ import annotations

import codecs
import math
import re
from dataclasses import dataclass, field
from decimal import Decimal, InvalidOperation
from pathlib import Path, PurePath

import numpy as np

from ..errors import CosimError

#: fewest data rows a record may have: a filter, a fit and a held-out part need more than a few
MIN_ROWS = 10
#: longest line [characters] of a rig CSV (a header of a few hundred columns fits easily)
MAX_LINE = 1 << 20
#: most data rows a rig CSV may have (20 M rows: 1.4 h at 4 kHz; about 1.1 GB of arrays)
MAX_ROWS = 20_000_000
#: largest dataset card [bytes]
MAX_CARD_BYTES = 1 << 20
#: characters of CSV text parsed at once
CHUNK_CHARS = 2 << 20
#: a sampling interval outside (1 -+ SAMPLING_TOLERANCE) x the typical step breaks the record there; a
#: time stamp further than SAMPLING_TOLERANCE steps from its segment's uniform grid makes it irregular
SAMPLING_TOLERANCE = 0.5
#: first time stamp (in the file's unit) from which the origin is subtracted in decimal arithmetic
EPOCH_STAMP = 1e6

QUANTITIES = {"time": "s", "displacement": "m", "velocity": "m/s", "voltage": "V", "force": "N"}
OPTIONAL = {"temperature": "K"}

#: a dataset card's keys and the type of each (text unless said)
CARD_KEYS = {"name": str, "description": str, "file": str, "columns": dict, "units": dict, "ignore": list,
             "segment": int, "source": str, "citation": str, "attribution": str, "doi": str, "license": str}
CARD_REQUIRED = ("file", "columns", "units")


class DataError(CosimError, ValueError):
    """Invalid measured data (names file, line, column)."""

    exit_code = 2


@dataclass
class RigData:
    """Rig measurements in SI, each shape (n,): ``t`` [s], ``q`` [m], ``v`` [m/s], ``u`` [V], ``F`` [N]."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    u: np.ndarray
    F: np.ndarray
    T: np.ndarray | None = None
    source: str = ""
    meta: dict = field(default_factory=dict)

    @property
    def fs(self) -> float:
        return (len(self.t) - 1) / (self.t[-1] - self.t[0])

    def resample(self, fs: float, cutoff: float | None = None) -> "RigData":
        """Uniform grid at ``fs`` [Hz]: zero-phase Butterworth low-pass (``cutoff``, default 0.4 fs) then
        linear interpolation. Suitable for data band-limited below the cutoff; records from
        :func:`load_rig_data` are already uniform (gaps are refused), so this is for data built in Python."""
        from scipy.signal import butter, filtfilt

        fs0 = self.fs
        cutoff = cutoff or 0.4 * fs
        t_new = self.t[0] + np.arange(int(np.floor((self.t[-1] - self.t[0]) * fs)) + 1) / fs

        def rs(x):
            if x is None:
                return None
            if cutoff < 0.5 * fs0:
                b, a = butter(4, cutoff / (0.5 * fs0))
                x = filtfilt(b, a, x)
            return np.interp(t_new, self.t, x)

        u_new = np.interp(t_new, self.t, self.u)  # the command is piecewise constant: no filtering
        return RigData(t_new, rs(self.q), rs(self.v), u_new, rs(self.F), rs(self.T), self.source,
                       {**self.meta, "resampled_hz": fs, "lowpass_hz": cutoff})

    def window(self, t0: float, t1: float) -> "RigData":
        sel = (self.t >= t0) & (self.t <= t1)
        T = self.T[sel] if self.T is not None else None
        return RigData(self.t[sel], self.q[sel], self.v[sel], self.u[sel], self.F[sel], T, self.source, self.meta)


# ----------------------------------------------------------------------------------------------- dataset card

def _kind(x) -> str:
    """What a YAML value is, in words (for 'must be text, got ...')."""
    import datetime

    if x is None:
        return "nothing (null)"
    if isinstance(x, bool):
        return f"a boolean ({str(x).lower()})"
    if isinstance(x, (int, float)):
        return f"a number ({x!r})"
    if isinstance(x, bytes):
        return "binary data (!!binary)"
    if isinstance(x, (datetime.date, datetime.datetime)):
        return "a date (quote it)"
    if isinstance(x, list):
        return "a list"
    if isinstance(x, dict):
        return "a mapping"
    if isinstance(x, str):
        return f"the text {_text(x, 30)}"
    return type(x).__name__


def _text(x, limit: int = 60) -> str:
    """``x`` quoted for a message, cut at ``limit`` characters (a 1 MB value is not echoed in full)."""
    s = str(x)
    return repr(s) if len(s) <= limit else repr(s[:limit]) + f"... ({len(s)} characters)"


@dataclass
class Card:
    """A checked dataset card: the data file, ``columns`` (quantity -> column), ``units`` (quantity -> unit)."""

    path: Path
    csv: Path
    columns: dict
    units: dict
    segment: int | None
    meta: dict


def _card_fields(card: dict, bad) -> tuple[dict, dict]:
    """Check a card's keys and field types (each problem through ``bad(message, *key)``); returns its
    ``columns`` and ``units`` mappings, stripped."""
    for key in card:
        if key not in CARD_KEYS:
            bad(f"unknown key (a dataset card has {', '.join(CARD_KEYS)})", key)
    for key in CARD_REQUIRED:
        if key not in card:
            bad(f"missing '{key}' (a dataset card needs {', '.join(CARD_REQUIRED)})")
    for key, typ in CARD_KEYS.items():
        if key not in card:
            continue
        x = card[key]
        if typ is int:
            if isinstance(x, bool) or not isinstance(x, int) or x < 1:
                bad(f"must be a segment number 1, 2, ... (see the error listing the record's segments), got {_kind(x)}",
                    key)
        elif typ is str and not isinstance(x, str):
            bad(f"must be text, got {_kind(x)}", key)
        elif typ is dict and not isinstance(x, dict):
            bad(f"must be a mapping of quantity: {'column' if key == 'columns' else 'unit'}, got {_kind(x)}", key)
        elif typ is list and not (isinstance(x, list) and all(isinstance(c, str) for c in x)):
            bad(f"must be a list of column names, got {_kind(x)}", key)
    known = {**QUANTITIES, **OPTIONAL}
    columns, units = {}, {}
    for key, target in (("columns", columns), ("units", units)):
        m = card.get(key)
        if not isinstance(m, dict):
            continue
        for qty, x in m.items():
            if qty not in known:
                bad(f"unknown quantity (one of {', '.join(known)})", key, qty)
            elif not isinstance(x, str) or not x.strip():
                what = "a column name" if key == "columns" else f"a unit such as {known[qty]!r}"
                bad(f"must be {what} (text), got {_kind(x) if isinstance(x, str) is False else 'an empty text'}",
                    key, qty)
            else:
                target[qty] = x.strip()
    if isinstance(card.get("columns"), dict):
        for qty in QUANTITIES:
            if qty not in card["columns"]:
                bad(f"no column for {qty} (a record needs {', '.join(QUANTITIES)})", "columns")
    if isinstance(card.get("columns"), dict) and isinstance(card.get("units"), dict):
        for qty in columns:
            if qty not in card["units"]:
                bad(f"no unit for {qty} (column {_text(columns[qty])}); give it, e.g. {qty}: {known[qty]}", "units")
    return columns, units


def read_card(path: str | Path) -> Card:
    """Read and check a dataset card; every problem at once, each located by card line, as :class:`DataError`.

    The YAML is read by :func:`cosim.engine.scenario.read_yaml_text` (no tags, no alias bombs, no duplicate
    keys). ``file:`` must be a relative path inside the card's folder (no absolute path, no ``..``, no
    symbolic link leading out)."""
    from ..engine.scenario import read_yaml_text
    from ..errors import ScenarioError

    path = Path(path)
    fname = str(path)
    _regular_file(path, "dataset card")
    try:
        with path.open("rb") as fh:
            raw = fh.read(MAX_CARD_BYTES + 1)
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror})") from None
    if len(raw) > MAX_CARD_BYTES:
        raise DataError(f"{path}: a dataset card is at most {MAX_CARD_BYTES // 1024} KiB; this file is larger "
                        f"(is it the data file rather than its card?)")
    try:
        card, lines = read_yaml_text(raw, fname, "dataset card")
    except ScenarioError as exc:
        n = len(exc.problems)
        raise DataError("\n".join([f"dataset card has {n} problem{'s' if n != 1 else ''}:"] +
                                  [f"  {p}" for p in exc.problems])) from None
    if not isinstance(card, dict):
        raise DataError(f"{path}:{lines.line() or 1}: a dataset card must be a mapping with 'file', 'columns' and "
                        f"'units', got {_kind(card)}")
    problems: list[str] = []

    def bad(msg, *key):
        problems.append(f"{path}:{lines.line(*key) or 1}: {'.'.join(map(str, key)) + ': ' if key else ''}{msg}")

    columns, units = _card_fields(card, bad)
    csv = None
    f = card.get("file")
    if isinstance(f, str):
        csv = _inside(path, f, lambda msg: bad(msg, "file"))
    if problems:
        n = len(problems)
        raise DataError("\n".join([f"dataset card has {n} problem{'s' if n != 1 else ''}:"] +
                                  [f"  {p}" for p in problems]))
    meta = {"card": str(path), "name": card.get("name"), "description": card.get("description")}
    for key in ("attribution", "citation", "source", "doi", "license"):
        if card.get(key):
            meta[key] = card[key].strip()
    return Card(path, csv, columns, units, card.get("segment"), meta)


def _inside(card: Path, f: str, bad) -> Path | None:
    """The card's data file ``f`` as a path inside the card's folder, or None after ``bad(message)``."""
    if not f.strip():
        bad("must name the data file, got an empty text")
        return None
    p = PurePath(f)
    if p.is_absolute() or re.match(r"^[A-Za-z]:[\\/]", f) or f.startswith("\\"):
        bad(f"{_text(f)} is an absolute path; give the data file relative to the card's folder (the file must sit "
            f"in that folder or below it)")
        return None
    if ".." in p.parts or ".." in re.split(r"[\\/]", f):
        bad(f"{_text(f)} climbs out of the card's folder with '..'; the data file must sit in the card's folder "
            f"or below it")
        return None
    folder = card.parent.resolve()
    target = (card.parent / p).resolve()
    if target != folder and folder not in target.parents:
        bad(f"{_text(f)} leads out of the card's folder (through a symbolic link); the data file must sit in "
            f"the card's folder or below it")
        return None
    if not target.exists():
        bad(f"{_text(f)}: no such file in {card.parent}")
        return None
    return card.parent / p


# ------------------------------------------------------------------------------------------------- CSV reading

def _regular_file(path: Path, what: str) -> None:
    if not path.exists():
        raise DataError(f"{path}: no such file")
    if path.is_dir():
        raise DataError(f"{path}: is a folder, not a {what}")
    if not path.is_file():
        raise DataError(f"{path}: not a regular file (a device or a pipe); give a {what} on disk")


NL = b"\n"


def _scan(path: Path) -> int:
    """First pass over the bytes, in 1 MiB blocks: the number of lines; refuses UTF-16, NUL bytes, invalid
    UTF-8 and lines longer than :data:`MAX_LINE`, each located by line."""
    dec = codecs.getincrementaldecoder("utf-8")()
    lines, run = 0, 0  # complete lines so far, characters of the current line so far (bytes, a bound)
    try:
        with path.open("rb") as fh:
            head = fh.read(4)
            if head[:2] in (b"\xff\xfe", b"\xfe\xff"):
                raise DataError(f"{path}: the file is UTF-16 text (byte-order mark {head[:2].hex(' ').upper()}); "
                                f"save it as UTF-8 (a UTF-8 byte-order mark is fine)")
            fh.seek(0)
            while True:
                block = fh.read(1 << 20)
                if not block:
                    break
                nul = block.find(b"\x00")
                if nul >= 0:
                    at = lines + block.count(NL, 0, nul) + 1
                    raise DataError(f"{path}: line {at}: a NUL byte: not a text "
                                    f"CSV file (a binary or UTF-16 file?)")
                try:
                    dec.decode(block)
                except UnicodeDecodeError as exc:
                    at = lines + block.count(NL, 0, exc.start) + 1
                    raise DataError(f"{path}: line {at}: not UTF-8 text "
                                    f"(byte {block[exc.start]:#04x}); save the file as UTF-8") from None
                nl = np.flatnonzero(np.frombuffer(block, np.uint8) == 10)
                if nl.size:
                    longest = max(run + int(nl[0]) + 1, int(np.max(np.diff(nl))) if nl.size > 1 else 0)
                    if longest > MAX_LINE + 2:
                        first = run + int(nl[0]) + 1 > MAX_LINE + 2
                        k = 0 if first else int(np.flatnonzero(np.diff(nl) > MAX_LINE + 2)[0]) + 1
                        _too_long(path, lines + k + 1, block)
                    lines += int(nl.size)
                    run = len(block) - int(nl[-1]) - 1
                else:
                    run += len(block)
                if run > MAX_LINE + 2:
                    _too_long(path, lines + 1, block)
            dec.decode(b"", final=True)
    except UnicodeDecodeError:
        raise DataError(f"{path}: line {lines + 1}: not UTF-8 text (the file ends inside a character)") from None
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror})") from None
    return lines + (run > 0)


def _too_long(path: Path, line: int, block: bytes) -> None:
    hint = " (its lines end in CR only: save it with LF or CRLF line ends)" if b"\r" in block and b"\n" not in block \
        else ""
    raise DataError(f"{path}: line {line} is longer than {MAX_LINE // 1024} KiB: not a rig CSV{hint}")


def _split_header(line: str) -> list[str]:
    return [h.strip().strip('"').strip() for h in line.strip().split(",")]


_NAME = re.compile(r"^[\w .()\[\]/%*+\-^°µ]{1,40}$")


def _header_words(names: list[str]) -> str:
    """The header for a message: its column names if they look like names, else only their count (an error
    never echoes a file's content: a card might have pointed at a file that is not rig data)."""
    shown = [n for n in names if n]
    if len(shown) >= 2 and all(_NAME.match(n) for n in shown) and not any(_is_number(n) for n in shown):
        return f"the header's columns: {', '.join(shown)}"
    if any(_is_number(n) for n in shown):
        return "the first line holds numbers: the file has no header line of column names"
    if len(names) == 1 and ";" in names[0]:
        return "the first line separates its fields with ';': a rig CSV separates them with ','"
    if len(names) == 1 and "\t" in names[0]:
        return "the first line separates its fields with tabs: a rig CSV separates them with ','"
    return (f"the first line ({len(names)} field{'s' if len(names) != 1 else ''}) is not a comma-separated header "
            f"of column names")


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _parse(lines: list[str], cols: tuple[int, ...], dtype=float) -> np.ndarray:
    """``lines`` parsed by numpy's C reader (empty and '#' lines skipped): shape (rows, len(cols))."""
    import warnings

    if not lines:
        return np.zeros((0, len(cols)), dtype)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "input contained no data": only comments, 0 rows
        return np.loadtxt(lines, delimiter=",", usecols=cols, dtype=dtype, ndmin=2, quotechar='"', comments="#")


def _locate(path: Path, lines: list[str], linenos: list[int], cols: tuple[int, ...], names: list[str],
            qty_of: dict) -> None:
    """Raise the located error of the first line of ``lines`` that does not parse (bisection)."""
    lo, hi = 0, len(lines)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        try:
            _parse(lines[lo:mid], cols)
            lo = mid
        except (ValueError, IndexError):
            hi = mid
    line, no = lines[lo], linenos[lo]
    fields = line.rstrip("\r\n").split(",")
    if len(fields) <= max(cols):
        raise DataError(f"{path}: line {no} has {len(fields)} field{'s' if len(fields) != 1 else ''}, the header "
                        f"{len(names)}")
    for c in cols:
        s = fields[c].strip().strip('"').strip()
        try:
            _parse([s], (0,))
        except (ValueError, IndexError):
            what = "is empty" if not s else f"is not a number ({len(s)} character{'s' if len(s) != 1 else ''})"
            raise DataError(f"{path}: line {no}, column {names[c]!r} ({qty_of[c]}) {what}") from None
    shown = ", ".join(repr(names[c]) for c in cols)
    raise DataError(f"{path}: line {no} is not a row of numbers in the columns {shown}")


def _file_lines(path: Path, rows) -> dict:
    """File line numbers of the data rows ``rows`` (0-based indices), by reading the file again (error paths
    only: nothing is kept per row while loading)."""
    want = sorted(set(int(r) for r in rows))
    out, k, j = {}, 0, 0  # data rows seen, next wanted
    if not want:
        return out
    with path.open(encoding="utf-8-sig", newline="\n") as fh:
        fh.readline()
        for no, line in enumerate(fh, start=2):
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            while j < len(want) and want[j] == k:
                out[k] = no
                j += 1
            if j == len(want):
                break
            k += 1
    return out


def _read_csv(path: Path, columns: dict, optional=(), missing_hint: str = "") -> tuple[dict, Decimal | float]:
    """The mapped columns of a rig CSV (quantity -> float array in the file's units, time relative to its first
    stamp) and that first stamp. Missing columns, bad values and non-finite numbers are located errors."""
    _regular_file(path, "CSV file")
    n_lines = _scan(path)
    with path.open(encoding="utf-8-sig", newline="\n") as fh:
        header = fh.readline()
        if not header.strip():
            raise DataError(f"{path}: empty file: a rig CSV starts with a header line of column names")
        if "\r" in header.strip():
            raise DataError(f"{path}: its lines end in CR only: save it with LF or CRLF line ends")
        names = _split_header(header)
        qty_col = {}
        for qty, col in columns.items():
            idx = [i for i, n in enumerate(names) if n == col]
            if not idx:
                if qty in optional:
                    continue
                raise DataError(f"{path}: no column {_text(col)} for {qty} ({_header_words(names)}){missing_hint}")
            if len(idx) > 1:
                raise DataError(f"{path}: column {_text(col)} ({qty}) appears {len(idx)} times in the header "
                                f"(fields {', '.join(str(i + 1) for i in idx)})")
            qty_col[qty] = idx[0]
        cols = tuple(sorted(set(qty_col.values())))
        qty_of = {c: "/".join(q for q, cc in qty_col.items() if cc == c) for c in cols}
        pos = {q: cols.index(c) for q, c in qty_col.items()}
        n_max = max(n_lines - 1, 0)
        if n_max > MAX_ROWS + 1000:
            raise DataError(f"{path}: {n_max} lines; a rig CSV may have at most {MAX_ROWS} rows (split the record)")
        out = {q: np.empty(n_max) for q in qty_col}
        n, no, t0, exact = 0, 1, None, False
        it = pos["time"]
        while True:
            chunk = fh.readlines(CHUNK_CHARS)
            if not chunk:
                break
            first = no + 1  # file line of chunk[0]
            no += len(chunk)
            try:  # the fast path: numpy's C reader skips empty and '#' lines itself
                arr = _parse(chunk, cols)
                keep = chunk
            except (ValueError, IndexError):
                keep, linenos = _rows(chunk, first)
                try:
                    arr = _parse(keep, cols)
                except (ValueError, IndexError):
                    _locate(path, keep, linenos, cols, names, qty_of)
            if not len(arr):
                continue
            bad = ~np.isfinite(arr)
            if bad.any():
                r, c = np.argwhere(bad)[0]
                _, linenos = _rows(chunk, first)
                raise DataError(f"{path}: line {linenos[r]}, column {names[cols[c]]!r} ({qty_of[cols[c]]}) is "
                                f"{'NaN' if np.isnan(arr[r, c]) else 'infinite'}: a record has a number in every "
                                f"mapped column")
            del bad
            m = len(arr)
            if n + m > MAX_ROWS:
                raise DataError(f"{path}: more than {MAX_ROWS} data rows (split the record)")
            if t0 is None:
                t0 = float(arr[0, it])
                exact = abs(t0) >= EPOCH_STAMP
            if exact:  # epoch stamps: subtract the origin in decimal, not after rounding to a double
                strs = _parse(keep, (qty_col["time"],), str)[:, 0]
                try:
                    if not isinstance(t0, Decimal):
                        t0 = Decimal(strs[0].strip())
                    arr[:, it] = [float(Decimal(s.strip()) - t0) for s in strs]
                except InvalidOperation:
                    raise DataError(f"{path}: column {names[qty_col['time']]!r} (time): a time stamp is not a "
                                    f"decimal number") from None
            else:
                arr[:, it] -= t0
            for q, k in pos.items():
                out[q][n:n + m] = arr[:, k]
            n += m
    for x in out.values():
        x.resize(n, refcheck=False)
    return out, (t0 if t0 is not None else 0.0)


def _rows(chunk: list[str], first: int) -> tuple[list[str], list[int]]:
    """The data lines of ``chunk`` (not empty, not a '#' comment) and their file line numbers (``chunk[0]`` is
    line ``first``); the same rule as :func:`_file_lines`."""
    keep, linenos = [], []
    for no, line in enumerate(chunk, start=first):
        s = line.strip()
        if s and not s.startswith("#"):
            keep.append(line)
            linenos.append(no)
    return keep, linenos


# --------------------------------------------------------------------------------------------------- sampling

@dataclass(frozen=True)
class Sampling:
    """How a record is sampled: the typical step ``h`` [s], the breaks (sample index ``i`` where the interval
    to ``i + 1`` is not within :data:`SAMPLING_TOLERANCE` of ``h``), the regular ``segments`` (first, last
    sample index; at least :data:`MIN_ROWS` samples each) and the segments whose stamps drift from a uniform
    grid (``drift``: index into ``segments`` -> largest deviation [s])."""

    h: float
    breaks: np.ndarray
    segments: list
    drift: dict

    @property
    def regular(self) -> bool:
        return len(self.breaks) == 0 and not self.drift


def sampling(t: np.ndarray) -> Sampling:
    """Check the sampling of increasing time stamps ``t`` (shape (n,), n >= 2; see :class:`Sampling`).

    The typical step is the mean of the intervals within 50 % of the median interval. An interval longer than
    1.5 steps is a gap (samples missing), one shorter than 0.5 steps an extra sample; either breaks the record
    into segments. Inside a segment, stamps that stray more than half a step from the uniform grid of the
    segment's mean step (a drifting or changing rate) make it irregular. Rounded stamps (3 kHz at 0.1 ms
    resolution: intervals of 0.3 and 0.4 ms) are regular."""
    d = np.diff(t)
    h0 = float(np.median(d))
    ok = np.abs(d - h0) < SAMPLING_TOLERANCE * h0
    h = float(np.mean(d[ok])) if ok.any() else h0
    ok = np.abs(d - h) < SAMPLING_TOLERANCE * h
    breaks = np.flatnonzero(~ok)
    del ok
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [len(t) - 1]])
    long = ends - starts + 1 >= MIN_ROWS
    segments = [(int(a), int(b)) for a, b in zip(starts[long], ends[long])]
    drift = {}
    for k, (a, b) in enumerate(segments):
        if b - a < 1:
            continue
        hs = (t[b] - t[a]) / (b - a)
        dev = float(np.max(np.abs(t[a:b + 1] - (t[a] + np.arange(b - a + 1) * hs))))
        if dev > SAMPLING_TOLERANCE * hs:
            drift[k] = dev
    return Sampling(h, breaks, segments, drift)


def _s(x: float) -> str:
    return f"{x:.6g} s"


def _sampling_error(src: Path, t: np.ndarray, smp: Sampling, lines: dict, segment_hint: str) -> str:
    """The message of an irregular record: its breaks (gaps first), its regular segments, what to do."""
    h, br = smp.h, smp.breaks
    d = t[br + 1] - t[br]
    gaps, short = br[d > h], br[d <= h]
    fs = 1.0 / h
    parts = []
    if len(br) > max(10, 0.01 * len(t)):
        i = int(br[0])
        parts.append(f"irregular sampling: {len(br)} of {len(t) - 1} sample intervals differ from the typical step "
                     f"{1000 * h:.4g} ms ({fs:.5g} Hz) by more than {100 * SAMPLING_TOLERANCE:.0f} % (the first after "
                     f"line {lines.get(i, '?')}, t = {_s(t[i])}: {1000 * (t[i + 1] - t[i]):.4g} ms)")
    else:
        if len(gaps):
            desc = [f"t = {_s(t[i])} to {_s(t[i + 1])} after line {lines.get(int(i), '?')} ({_s(t[i + 1] - t[i])}, "
                    f"about {max(1, round((t[i + 1] - t[i]) / h) - 1)} sample"
                    f"{'s' if round((t[i + 1] - t[i]) / h) - 1 != 1 else ''} missing)" for i in gaps[:5]]
            more = f" and {len(gaps) - 5} more" if len(gaps) > 5 else ""
            parts.append(f"{len(gaps)} gap{'s' if len(gaps) != 1 else ''} in the time stamps at {fs:.5g} Hz: "
                         f"{'; '.join(desc)}{more}")
        if len(short):
            i = int(short[0])
            parts.append(f"{len(short)} sample interval{'s' if len(short) != 1 else ''} shorter than half the step "
                         f"{1000 * h:.4g} ms (the first after line {lines.get(i, '?')}, t = {_s(t[i])}: "
                         f"{1000 * (t[i + 1] - t[i]):.4g} ms)")
    for k, dev in smp.drift.items():
        a, b = smp.segments[k]
        parts.append(f"the sampling rate is not constant between lines {lines.get(a, '?')} and {lines.get(b, '?')}: "
                     f"the stamps stray up to {1000 * dev:.4g} ms from a uniform grid (more than half a step)")
    msg = f"{src}: {'; '.join(parts)}. Gaps and irregular sampling are not interpolated over"
    usable = [(k, s) for k, s in enumerate(smp.segments) if k not in smp.drift]
    if len(br) and usable:
        segs = [f"{k + 1}: lines {lines.get(a, '?')}-{lines.get(b, '?')}, t = {t[a]:.6g}-{t[b]:.6g} s, {b - a + 1} "
                f"samples" for k, (a, b) in usable[:8]]
        more = f"; and {len(usable) - 8} more" if len(usable) > 8 else ""
        msg += (f"; the record's regular segments of {MIN_ROWS} samples or more are {'; '.join(segs)}{more}. "
                f"Load one with {segment_hint}")
    elif not usable or not len(br):
        msg += "; resample the record onto a uniform time grid yourself, or export it again from the rig"
    return msg


def _select(src: Path, out: dict, smp: Sampling, segment: int | None, hint: str, path: Path) -> tuple[dict, dict]:
    """The columns of the chosen segment (copies), or a :class:`DataError` for an irregular record."""
    t = out["time"]
    if segment is None:
        if smp.regular:
            return out, {}
        idx = list(smp.breaks[:5]) + list(smp.breaks[:5] + 1) + [i for s in smp.segments[:8] for i in s]
        raise DataError(_sampling_error(src, t, smp, _file_lines(src, idx), hint))
    if segment > len(smp.segments):
        n = len(smp.segments)
        raise DataError(f"{path}: segment {segment}: the record has {n} regular segment{'s' if n != 1 else ''} of "
                        f"{MIN_ROWS} samples or more")
    k = segment - 1
    a, b = smp.segments[k]
    if k in smp.drift:
        raise DataError(_sampling_error(src, t, Sampling(smp.h, np.zeros(0, int), [smp.segments[k]],
                                                         {0: smp.drift[k]}), _file_lines(src, [a, b]), hint))
    t_a = float(t[a])
    sel = {q: np.array(x[a:b + 1]) for q, x in out.items()}
    sel["time"] -= t_a
    return sel, {"segment": segment, "segment_rows": [a, b], "segment_t0": t_a}


# --------------------------------------------------------------------------------------------------- loading

def load_rig_data(path: str | Path, segment: int | None = None) -> RigData:
    """Load a native CSV or a dataset card (``.yaml``/``.yml``); see the module docstring.

    ``segment`` (1-based; a card's ``segment:`` key does the same) picks one regular segment of a record with
    gaps; without it such a record is refused, its segments listed."""
    path = Path(path)
    if path.suffix.lower() in (".yaml", ".yml"):
        card = read_card(path)
        csv_path, columns, units, meta = card.csv, dict(card.columns), dict(card.units), dict(card.meta)
        segment = segment if segment is not None else card.segment
        hint = f"'segment: N' in {path.name}"
        card_mode = True
    else:
        csv_path = path
        columns = {q: q for q in list(QUANTITIES) + list(OPTIONAL)}
        units = {**QUANTITIES, **OPTIONAL}
        meta = {}
        card_mode = False
        hint = "a dataset card naming this file and 'segment: N' (docs/rig-data.md), or load_rig_data(path, segment=N)"
    if segment is not None and (isinstance(segment, bool) or not isinstance(segment, (int, np.integer)) or segment < 1):
        raise DataError(f"{path}: segment must be 1, 2, ..., got {segment!r}")
    from ..engine.units import unit_factor

    factors = {}
    for qty in columns:
        si = {**QUANTITIES, **OPTIONAL}[qty]
        unit = units.get(qty, si)
        try:
            factors[qty] = unit_factor(unit, si)
        except ValueError:
            raise DataError(f"{path}: unit {_text(unit)} of {qty} (column {_text(columns[qty])}) is unknown or not "
                            f"convertible to {si}") from None
        if not all(math.isfinite(x) for x in factors[qty]) or factors[qty][0] == 0:
            raise DataError(f"{path}: unit {_text(unit)} of {qty} does not convert to {si} by a finite factor")
    missing = (f"; the card {path.name} maps it" if card_mode else
               "; a native rig CSV has the header time,displacement,velocity,voltage,force in SI units (s, m, m/s, "
               "V, N); describe other column names or units with a dataset card (docs/rig-data.md)")
    out, t0 = _read_csv(csv_path, columns, optional=() if card_mode else tuple(OPTIONAL), missing_hint=missing)
    n = len(out["time"])
    if n < MIN_ROWS:
        raise DataError(f"{csv_path}: {n} data row{'s' if n != 1 else ''}; at least {MIN_ROWS} are needed")
    t = out["time"]
    d = np.diff(t)
    nonpos = np.flatnonzero(d <= 0)
    if len(nonpos):
        i = int(nonpos[0])
        ln = _file_lines(csv_path, [i, i + 1])
        raise DataError(f"{csv_path}: time is not increasing at line {ln.get(i + 1, '?')} (t = "
                        f"{float(t[i + 1]) + float(t0):.12g} after t = {float(t[i]) + float(t0):.12g}, in the file's "
                        f"unit)")
    del d, nonpos
    for qty, (gain, offset) in factors.items():
        if qty in out:
            x = out[qty]
            x *= gain
            if qty != "time":  # time is relative to its first stamp: an offset cancels
                x += offset
    smp = sampling(out["time"])
    out, seg_meta = _select(csv_path, out, smp, segment, hint, path)
    g, off = factors["time"]
    meta.update({"time_origin_s": float(t0) * g + off, **seg_meta})
    if seg_meta:
        meta["time_origin_s"] += seg_meta["segment_t0"]
    if not smp.regular:
        meta["sampling_breaks"] = int(len(smp.breaks))
    return RigData(out["time"], out["displacement"], out["velocity"], out["voltage"], out["force"],
                   out.get("temperature"), str(path), meta)
