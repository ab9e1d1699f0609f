"""CSV rows of whole columns at once, byte for byte what per-cell %-formatting gives.

``trace.csv`` was written with one ``row_format % row`` per tick: on a long replay about a
fifth of the time (issue 14), nearly all of it C's correctly rounded ``"%.9g"`` conversion
of one Python float at a time.  :func:`csv_rows` makes the same bytes with numpy on whole
blocks of rows:

* every float is scaled to its 9 significant digits in float64 and rounded to an integer
  mantissa; only cells where that could differ from the correctly rounded conversion (a
  scaled value within 1e-6 of a rounding tie, magnitudes outside 1e-35 to 1e30, NaN, inf)
  are formatted with ``"%.9g" %`` itself;
* each float cell is 32 bytes, four 8-byte words (sign and ``0.000``, the nine digits each
  followed by a decimal-point byte, the exponent and the separator), assembled from lookup
  tables by a layout code (sign, decimal exponent, number of significant digits) and the
  mantissa's digits four at a time; the bytes a cell does not use are NUL;
* bool columns are ``0``/``1`` directly, any other column (text, other dtypes) is
  %-formatted per cell, each distinct text encoded once;
* the NUL bytes of the whole block are then deleted in one ``bytes.translate``.

Why the fast cells are exact: ``m = |x| 10^(8-X)`` takes at most two correctly rounded
float64 operations with exact powers of ten (10^0 to 10^22), so it is within 2.3e-7 of the
exact product for ``m < 1e9``, and rounding it to the nearest integer gives the correctly
rounded 9-digit mantissa unless the exact product is within that distance of a
half-integer (those cells are within 1e-6 and take the slow path).  ``X`` from ``log10``
is checked by ``1e8 <= m < 1e9`` and moved by one where it is off; a mantissa rounded up
to 10^9 becomes 10^8 at X + 1, as C does.  ``tests/test_csvtext.py`` checks the bytes
against ``%``-formatting on random and adversarial values.

Run as a script, this file is the helper process that formats a run's ``trace.csv`` on
another core while the replaying process writes the other files (issue 14;
:class:`wmr_limit.run._CsvRows` starts it as it starts :mod:`wmr_limit._jsontext`'s: by
path, in an isolated interpreter, numpy and the standard library only).  Its standard input
carries pickles: the cell formats and the rows formatted at a time, then one block of
columns after another, then None; for each block it writes the block's row count and its
text's size (two little-endian u64), then the text, to its standard output.  It never touches a
file; it ends at the None, at the end of its input, or when it is killed.
"""

from __future__ import annotations

import contextlib
import pickle
import signal
import struct
import sys
from collections.abc import Sequence
from typing import IO, Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["BLOCK_HEAD", "CsvTable", "block_text", "csv_rows", "serve"]

_U8 = NDArray[np.uint8]
_U64 = NDArray[np.uint64]

#: A float cell's bytes: sign, "0." and three zeros (fixed notation below 1), nine digits
#: each followed by a decimal-point byte, "e", the exponent's sign and two digits, the
#: separator, padding.  Every byte a cell does not use is NUL.
_TEMPLATE = b"-0.000" + b"0." * 9 + b"e+00" + b",\0\0\0"
_CELL = len(_TEMPLATE)  # 32: four words
#: The format the float cells follow (the slow ones are formatted with it).
_G9 = "%.9g"
_SEPARATOR = 28  # the separator's byte in a float cell
#: Decimal exponents of the fast cells: magnitudes 1e-35 to 1e30, one off either way.
_X_MIN, _X_MAX = -36, 30
_EXPONENTS = _X_MAX - _X_MIN + 1
_FAST_MIN, _FAST_MAX = 1e-35, 1e30
#: Cells whose scaled value is this close to a rounding tie take the slow path.
_TIE_BAND = 1e-6


def _powers() -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """By exponent X (index X - _X_MIN): the factors that scale 10^X to 10^8, as one or two
    multiplications and a division by exact powers of ten."""
    k = 8 - np.arange(_X_MIN, _X_MAX + 1)
    exact = np.array([10.0**i for i in range(23)])
    return exact[np.clip(k, 0, 22)], exact[np.clip(k - 22, 0, 22)], exact[np.clip(-k, 0, 22)]


_UP, _UP_MORE, _DOWN = _powers()


def _layouts() -> _U64:
    """By layout code (:func:`_float_cells`): a cell's four words, but for its digits; in
    the two words of digits 1 to 8, the mask of the digit and point bytes it uses.

    A cell's layout depends on its sign, its decimal exponent X and its number of
    significant digits s (1 to 9, without trailing zeros): fixed notation for -4 <= X < 9
    (the integer digits, a point only when a fraction follows; below 1, "0." and -X - 1
    zeros), else d.ddde+XX (a point only when s > 1; the exponent has two digits here).
    Zero is X = 0, s = 1, digit 0.
    """
    codes = np.arange(2 * _EXPONENTS * 10)
    negative = codes // (10 * _EXPONENTS)
    X = (codes // 10) % _EXPONENTS + _X_MIN
    s = codes % 10
    fixed = (X >= -4) & (X < 9)
    above_one, below_one, scientific = fixed & (X >= 0), fixed & (X < 0), ~fixed
    digit = np.arange(9)
    used = np.zeros((len(codes), _CELL), dtype=np.bool_)
    used[:, 0] = negative == 1
    used[:, 1] = used[:, 2] = below_one
    used[:, 3:6] = below_one[:, None] & (np.arange(3) < (-X - 1)[:, None])
    used[:, 6:24:2] = (digit < s[:, None]) | (above_one[:, None] & (digit <= X[:, None]))
    used[:, 7:24:2] = (above_one[:, None] & (digit == X[:, None]) & (s > X + 1)[:, None]) | (
        (scientific & (s > 1))[:, None] & (digit == 0)
    )
    used[:, 24:28] = scientific[:, None]
    used[:, _SEPARATOR] = True
    chars = np.tile(np.frombuffer(_TEMPLATE, dtype=np.uint8), (len(codes), 1))
    chars[:, 25] = np.where(X < 0, ord("-"), ord("+"))
    chars[:, 26] = np.abs(X) // 10 + ord("0")
    chars[:, 27] = np.abs(X) % 10 + ord("0")
    chars[:, 6] = 0  # the first digit is added to the word
    chars *= used
    chars[:, 8:24] = np.where(used[:, 8:24], 0xFF, 0)  # masks of digits 1 to 8
    return chars.view(np.uint64)


_LAYOUT = _layouts()
#: The four digits of 0 .. 9999, each followed by a decimal point, as a word.
_FOUR_DIGITS = (
    np.array([[d, ord(".")] for i in range(10_000) for d in b"%04d" % i], dtype=np.uint8)
    .reshape(10_000, 8)
    .view(np.uint64)
    .ravel()
)
#: The first word of a cell with only its first digit, 0 .. 9 (byte 6; built from bytes,
#: as every table here, so that the words mean the same bytes on any byte order).
_FIRST_DIGIT = (
    np.array([[0] * 6 + [ord("0") + d, 0] for d in range(10)], dtype=np.uint8)
    .view(np.uint64)
    .ravel()
)
#: How many of the four digits of 0 .. 9999 are trailing zeros (4 for 0).
_TRAILING_ZEROS = np.array(
    [4 if i == 0 else len(str(i)) - len(str(i).rstrip("0")) for i in range(10_000)],
    dtype=np.intp,
)


def csv_rows(columns: Sequence[NDArray[Any]], formats: Sequence[str]) -> bytes:
    """The CSV rows of ``columns`` (equal lengths), each cell ``formats[i] % (value,)``.

    Byte for byte ``"".join(",".join(f % (v,) for f, v in zip(formats, row)) + "\\n" for
    row in zip(*(c.tolist() for c in columns)))`` in UTF-8: every row, the last one too,
    ends with a newline; no rows, no bytes.  ``"%.9g"`` on float arrays and ``"%d"`` on bool
    arrays are vectorised; anything else is formatted per distinct value.
    """
    if len(columns) != len(formats):
        raise ValueError(f"{len(columns)} columns but {len(formats)} formats")
    arrays = [np.asarray(c) for c in columns]
    n = len(arrays[0]) if arrays else 0
    if any(len(a) != n for a in arrays):
        raise ValueError("the columns have different lengths")
    if n == 0:
        return b""
    # Each column's bytes go into words of the row: a float cell is 4 words, another cell
    # as many as its longest text and separator need (the padding is NUL, deleted below).
    pieces: list[tuple[int, int, _U8 | None]] = []  # (first word, words, bytes or None)
    words = 0
    for array, format in zip(arrays, formats, strict=True):
        if format == _G9 and array.dtype.kind == "f":
            pieces.append((words, 4, None))
        else:
            cells = _other_cells(array, format)
            if cells is None:  # a NUL in a text: the deletion below would take it
                return _slow_rows(arrays, formats)
            pieces.append((words, cells.shape[1] // 8, cells))
        words += pieces[-1][1]
    row = np.empty((n, words), dtype=np.uint64)  # every word is written below
    floats = [i for i, (_, _, cells) in enumerate(pieces) if cells is None]
    if floats:
        float_words = _float_cells(np.column_stack([arrays[i] for i in floats]))
        j = 0
        while j < len(floats):  # runs of adjacent float columns in one copy each
            run = j + 1
            while run < len(floats) and floats[run] == floats[j] + run - j:
                run += 1
            first = pieces[floats[j]][0]
            row[:, first : first + 4 * (run - j)] = float_words[:, j:run].reshape(n, -1)
            j = run
    for first, count, cells in pieces:
        if cells is not None:
            row[:, first : first + count] = cells.view(np.uint64)
    text = row.view(np.uint8)
    first, count, cells = pieces[-1]
    # The row's last separator becomes its newline.
    text[:, 8 * first + _SEPARATOR if cells is None else 8 * (first + count) - 1] = ord("\n")
    return text.tobytes().translate(None, b"\0")


def _float_cells(values: NDArray[Any]) -> _U64:
    """``"%.9g"`` of every cell of ``values`` (rows, columns): (rows, columns, 4) words."""
    values = values.astype(np.float64, copy=False)
    magnitude = np.abs(values)
    fast = (magnitude >= _FAST_MIN) & (magnitude < _FAST_MAX)  # NaN, inf, 0: False
    slow = ~fast & (magnitude != 0)  # NaN, inf, extreme magnitudes; ties are added below
    magnitude[~fast] = 1.0  # what the others compute with (no overflow, no NaN)
    X = np.floor(np.log10(magnitude)).astype(np.intp) - _X_MIN  # an index into the tables
    scaled = _scaled(magnitude, X)
    low, high = scaled < 1e8, scaled >= 1e9
    low &= fast
    high &= fast
    if low.any() or high.any():  # log10 one off next to a power of ten
        X -= low
        X += high
        np.clip(X, 0, _EXPONENTS - 1, out=X)
        scaled = _scaled(magnitude, X)
    rounded = np.floor(scaled + 0.5)
    exact = (scaled >= 1e8) & (scaled < 1e9)
    exact &= np.abs(rounded - scaled) < 0.5 - _TIE_BAND  # not next to a tie
    slow |= fast & ~exact
    fast &= exact
    mantissa = np.where(fast, rounded, 0.0).astype(np.intp)
    carry = mantissa == 1_000_000_000  # 999999999.5 and up: the next power of ten
    mantissa[carry] = 100_000_000
    X += carry
    X[~fast] = -_X_MIN  # X = 0: zeros print as "0" ("-0"); the rest is overwritten below

    first, rest = np.divmod(mantissa, 100_000_000)
    middle, last = np.divmod(rest, 10_000)
    trailing = np.take(_TRAILING_ZEROS, middle)
    trailing += 4
    np.putmask(trailing, last != 0, np.take(_TRAILING_ZEROS, last))
    code = np.signbit(values) * (10 * _EXPONENTS)
    code += 10 * X + 9
    code -= trailing
    words: _U64 = np.take(_LAYOUT, code, axis=0)  # (rows, columns, 4)
    words[..., 0] |= np.take(_FIRST_DIGIT, first)
    words[..., 1] &= np.take(_FOUR_DIGITS, middle)
    words[..., 2] &= np.take(_FOUR_DIGITS, last)

    if slow.any():
        where = np.nonzero(slow)
        cells = np.zeros((len(where[0]), _CELL), dtype=np.uint8)
        for k, value in enumerate(values[where].tolist()):
            data = (_G9 % value).encode("ascii")
            cells[k, : len(data)] = np.frombuffer(data, dtype=np.uint8)
        cells[:, _SEPARATOR] = ord(",")
        words[where] = cells.view(np.uint64)
    return words


def _scaled(magnitude: NDArray[np.float64], X: NDArray[np.intp]) -> NDArray[np.float64]:
    """``magnitude * 10^(8 - exponent)`` in at most two roundings (``X`` = exponent -
    _X_MIN); the second multiplication and the division only where a cell needs them."""
    scaled = magnitude * np.take(_UP, X)
    if X.size and X.min() < -14 - _X_MIN:
        scaled *= np.take(_UP_MORE, X)
    if X.size and X.max() > 8 - _X_MIN:
        scaled /= np.take(_DOWN, X)
    return scaled


def _slow_rows(arrays: Sequence[NDArray[Any]], formats: Sequence[str]) -> bytes:
    """The rows as :func:`csv_rows` promises, one ``%`` per row (the reference)."""
    row_format = ",".join(formats)
    lists = [a.tolist() for a in arrays]
    return "".join(row_format % row + "\n" for row in zip(*lists, strict=True)).encode("utf-8")


def _other_cells(array: NDArray[Any], format: str) -> _U8 | None:
    """A column that is not floats: (rows, 8 k) bytes, each cell's text, NUL padding and
    the separator (the last byte); None when a text holds a NUL byte."""
    if format == "%d" and array.dtype == np.bool_:
        cells = np.zeros((len(array), 8), dtype=np.uint8)
        cells[:, 0] = array.view(np.uint8) + ord("0")
        cells[:, 7] = ord(",")
        return cells
    index: dict[str, int] = {}
    codes = np.array([index.setdefault(format % (v,), len(index)) for v in array.tolist()])
    encoded = [text.encode("utf-8") for text in index]
    if any(b"\0" in data for data in encoded):
        return None
    width = max(len(data) for data in encoded) + 1
    width = 8 * -(-width // 8)
    table = np.zeros((len(encoded), width), dtype=np.uint8)
    for code, data in enumerate(encoded):
        table[code, : len(data)] = np.frombuffer(data, dtype=np.uint8)
    table[:, -1] = ord(",")  # after the padding: the same byte in every row
    return np.take(table, codes, axis=0)


class CsvTable(NamedTuple):
    """A CSV file's contents: its header line (with the newline), its columns (equal
    lengths) and each column's cell format (see :func:`csv_rows`)."""

    header: str
    columns: Sequence[NDArray[Any]]
    formats: Sequence[str]


def block_text(columns: Sequence[NDArray[Any]], formats: Sequence[str], chunk: int) -> bytes:
    """:func:`csv_rows` of ``columns``, ``chunk`` rows at a time (small blocks keep its
    arrays in the cache; the bytes do not depend on ``chunk``)."""
    rows = len(columns[0]) if columns else 0
    return b"".join(
        csv_rows([c[start : start + chunk] for c in columns], formats)
        for start in range(0, rows, chunk)
    )


#: What the helper writes before each block's text: its rows and the text's size in bytes.
BLOCK_HEAD = struct.Struct("<QQ")


def serve(source: IO[bytes], sink: IO[bytes]) -> None:
    """The helper's work: the formats and the chunk, then blocks of columns, each answered
    by its head and text, until None."""
    formats, chunk = pickle.load(source)
    while True:
        try:
            block = pickle.load(source)
        except EOFError:
            return
        if block is None:
            return
        text = block_text(block, formats, chunk)
        sink.write(BLOCK_HEAD.pack(len(block[0]) if block else 0, len(text)))
        sink.write(text)
        sink.flush()


if __name__ == "__main__":
    # Ctrl-C at a terminal reaches the whole process group: the replaying process handles
    # it (and ends this one); a broken pipe ends this one quietly.  (No idle priority, as
    # the diagnostics' helper takes: this one runs after the replay's loop, and the run
    # waits for it.)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with contextlib.suppress(BrokenPipeError, EOFError):
        serve(sys.stdin.buffer, sys.stdout.buffer)
