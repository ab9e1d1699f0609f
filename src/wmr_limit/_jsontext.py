"""The ``/wmr/limiter`` diagnostics of a run as JSON text, a block of ticks at a time; and,
run as a script, the helper process that formats them on another core.

Most of what writing a run still costs is the ``repr`` of sixteen floats a tick here (the
shortest text that reads back as the same float), and ``repr`` holds the GIL: a thread
does not help, a second process does (issue 14).  :func:`block_messages` is the one
formatter, used in the replaying process (:func:`wmr_limit.run._diagnostics`) and in the
helper alike, so both give the same bytes.

The same holds for ``commands.csv``'s rows (:func:`command_rows`, the ``repr`` of four floats
a tick): the helper fed while the loop runs formats them too, so that they are ready when
the loop ends.

The helper is this file run by path (``python -I .../_jsontext.py``: it imports numpy,
zstandard when asked to compress, and the standard library only, not the package, so it
starts in a tenth of a second and formats with this very code).  Its standard input carries
pickles: the message template and whether to compress, then one :data:`Block` after
another, then None; for each block it writes one frame to its standard output: the message
count (u32), the body's size (u32), the rows' size (u32), every message's length (u32
each), the body (the messages one after another), then the block's ``commands.csv`` rows;
body and rows each one zstd frame when compressing.  (Compressed, a block's
messages take a third of their size: a replay feeding the helper while its loop runs keeps
every frame until ``commands.mcap`` is written, 50 MB for an hour at 100 Hz instead of
150 MB.)  It never touches a file; it ends at the None, at the end of its input, or when it
is killed.
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import signal
import struct
import sys
from collections.abc import Sequence
from typing import IO, Any, NamedTuple, Protocol

import numpy as np

__all__ = [
    "COMMANDS_CSV_HEADER",
    "Block",
    "Frame",
    "block_messages",
    "block_rows",
    "command_rows",
    "frame_messages",
    "frame_rows",
    "message_template",
    "read_exactly",
    "read_frame",
    "serve",
    "take_frames",
    "write_frame",
]

Block = tuple[Any, ...]
"""One block of ticks: t, feasible, modified, case, icr_distance, violation, limiter_us
(one value a tick each), steer_lo, steer_hi, steer_set (ticks x wheels), vx_opt, vy_opt,
omega_opt (one value a tick each); numpy arrays, the cases a sequence of text.  The first ten
are the diagnostics' columns; t and the last three, ``commands.csv``'s."""

COMMANDS_CSV_HEADER = b"t,vx,vy,omega\n"
"""``commands.csv``'s first line (:func:`command_rows` gives the rest)."""

_FRAME_HEAD = struct.Struct("<III")  # message count, body size, rows' size
_FLAGS = ("false", "true")


def message_template(wheel_names: Sequence[str]) -> str:
    """The %-template of one tick's message (the wheel names in it as JSON)."""
    return (
        '{"t":%s,"feasible":%s,"modified":%s,"case":%s,"icr_distance":%s,"violation":%s,'
        '"limiter_us":%s,"wheels":'
        + json.dumps(list(wheel_names)).replace("%", "%%")
        + ',"steer_lo":[%s],"steer_hi":[%s],"steer_set":[%s]}'
    )


def block_messages(template: str, block: Block) -> list[bytes]:
    """Each tick's message of ``block``, as JSON bytes.

    Formatted a whole column at a time: every float by ``repr`` (valid JSON for a finite
    float; a non-finite one becomes null), then each tick's message by one %-template.
    """
    t, feasible, modified, case, icr_distance, violation, limiter_us, lo, hi, steer_set = block[:10]
    wheels = int(np.shape(lo)[1])
    columns = (
        _json_numbers(t),
        [_FLAGS[f] for f in np.asarray(feasible).tolist()],
        [_FLAGS[m] for m in np.asarray(modified).tolist()],
        [json.dumps(str(c)) for c in np.asarray(case).tolist()],
        _json_numbers(icr_distance),
        _json_numbers(violation),
        _json_numbers(limiter_us),
        *(_json_rows(_json_numbers(values), wheels) for values in (lo, hi, steer_set)),
    )
    return [(template % fields).encode() for fields in zip(*columns, strict=True)]


def command_rows(t: Any, vx: Any, vy: Any, omega: Any) -> bytes:
    """``commands.csv``'s rows of these ticks: ``t`` (s), ``vx``, ``vy`` (m/s), ``omega``
    (rad/s), each value by ``repr`` (the shortest text that reads back as the same float)."""
    columns = [np.asarray(c, dtype=np.float64).tolist() for c in (t, vx, vy, omega)]
    return "".join(
        f"{ti!r},{vxi!r},{vyi!r},{wi!r}\n" for ti, vxi, vyi, wi in zip(*columns, strict=True)
    ).encode("ascii")


def block_rows(block: Block) -> bytes:
    """:func:`command_rows` of ``block``'s ticks."""
    return command_rows(block[0], *block[10:13])


def _json_numbers(values: Any) -> list[str]:
    """Each value of ``values`` (flattened, row by row) as JSON: its ``repr``, or ``null``
    where it is not finite."""
    flat = np.asarray(values, dtype=np.float64).ravel()
    texts = list(map(repr, flat.tolist()))
    for i in np.flatnonzero(~np.isfinite(flat)).tolist():
        texts[i] = "null"
    return texts


def _json_rows(texts: list[str], width: int) -> list[str]:
    """``texts`` of ``width`` values a row, each row's joined by commas."""
    return [",".join(texts[i : i + width]) for i in range(0, len(texts), width)]


class Readable(Protocol):
    """What frames are read from: a binary stream's ``read``."""

    def read(self, size: int, /) -> bytes: ...


class Frame(NamedTuple):
    """One block's messages as the helper sent them (see the module docstring)."""

    message_count: int
    lengths: bytes  # u32 each, little-endian
    body: bytes  # the messages joined, zstd-compressed when the helper compresses
    rows: bytes = b""  # the block's commands.csv rows, compressed as the body is


def write_frame(
    stream: IO[bytes], messages: list[bytes], compressor: Any = None, rows: bytes = b""
) -> None:
    """One block's messages (and ``commands.csv``'s ``rows``, where given) as a frame, each
    compressed by ``compressor`` (a ``zstandard.ZstdCompressor``) when given."""
    lengths = np.fromiter(map(len, messages), dtype="<u4", count=len(messages))
    body = b"".join(messages)
    if compressor is not None:
        body = compressor.compress(body)
        rows = compressor.compress(rows) if rows else rows
    head = _FRAME_HEAD.pack(len(messages), len(body), len(rows))
    stream.write(head + lengths.tobytes() + body + rows)
    stream.flush()


def read_frame(stream: Readable) -> Frame | None:
    """The next frame as it came; None at the end of the stream or a cut frame."""
    head = read_exactly(stream, _FRAME_HEAD.size)
    if head is None:
        return None
    count, size, rows_size = _FRAME_HEAD.unpack(head)
    lengths = read_exactly(stream, 4 * count)
    body = read_exactly(stream, size) if lengths is not None else None
    rows = read_exactly(stream, rows_size) if body is not None else None
    if lengths is None or body is None or rows is None:
        return None
    return Frame(count, lengths, body, rows)


def take_frames(buffer: bytearray) -> list[Frame]:
    """The whole frames at the start of ``buffer``, removed from it (a frame's beginning
    stays for the next call)."""
    frames: list[Frame] = []
    position = 0
    while len(buffer) - position >= _FRAME_HEAD.size:
        count, size, rows_size = _FRAME_HEAD.unpack_from(buffer, position)
        start = position + _FRAME_HEAD.size
        body = start + 4 * count
        rows = body + size
        end = rows + rows_size
        if len(buffer) < end:
            break
        frames.append(
            Frame(
                count,
                bytes(buffer[start:body]),
                bytes(buffer[body:rows]),
                bytes(buffer[rows:end]),
            )
        )
        position = end
    del buffer[:position]
    return frames


def frame_messages(frame: Frame, decompressor: Any = None) -> list[bytes] | None:
    """The messages of ``frame`` (its body decompressed by ``decompressor``, a
    ``zstandard.ZstdDecompressor``, when given); None where the body does not hold the
    messages its lengths announce (a garbled frame)."""
    body = frame.body
    if decompressor is not None:
        try:
            body = decompressor.decompress(body)
        except Exception:  # zstandard's own ZstdError, and whatever a garbled frame raises
            return None
    ends = np.cumsum(np.frombuffer(frame.lengths, dtype="<u4"), dtype=np.int64).tolist()
    if len(ends) != frame.message_count or (ends[-1] if ends else 0) != len(body):
        return None
    starts = [0, *ends][:-1]
    return [body[a:b] for a, b in zip(starts, ends, strict=True)]


def frame_rows(frame: Frame, ticks: int, decompressor: Any = None) -> bytes | None:
    """``commands.csv``'s rows of ``frame`` (decompressed by ``decompressor`` when given), a
    block of ``ticks`` ticks; None where they are not one line for each tick of the block
    (garbled, a frame short of its block, or no rows)."""
    rows = frame.rows
    if not rows:
        return None
    if decompressor is not None:
        try:
            rows = decompressor.decompress(rows)
        except Exception:  # as in frame_messages
            return None
    if rows.count(b"\n") != ticks or not rows.endswith(b"\n"):
        return None
    return rows


def read_exactly(stream: Readable, size: int) -> bytes | None:
    """``size`` bytes of ``stream``; None where it ends before."""
    chunks: list[bytes] = []
    left = size
    while left:
        chunk = stream.read(left)
        if not chunk:
            return None
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def serve(source: IO[bytes], sink: IO[bytes]) -> None:
    """The helper's work: a template and whether to compress, then blocks, each answered by
    its frame (the block's messages and ``commands.csv`` rows), until None."""
    template, compress = pickle.load(source)
    compressor = None
    if compress:
        import zstandard  # (only here: the helper that does not compress starts without it)

        # With the frame's checksum: a body damaged on the way does not decompress.
        compressor = zstandard.ZstdCompressor(level=1, write_checksum=True)
    while True:
        try:
            block = pickle.load(source)
        except EOFError:
            return
        if block is None:
            return
        write_frame(sink, block_messages(template, block), compressor, block_rows(block))


if __name__ == "__main__":
    # Ctrl-C at a terminal reaches the whole process group: the replaying process handles
    # it (and ends this one); a broken pipe ends this one quietly.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # Below the replaying process: fed while the replay's loop runs, this one is to use a
    # core that is free, never to take turns with the loop (which times each limiter call):
    # Linux's idle policy runs it only on a CPU that has nothing else to do; elsewhere, the
    # lowest priority.
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))  # type: ignore[attr-defined,unused-ignore]
    except (AttributeError, OSError):
        with contextlib.suppress(AttributeError, OSError):  # (no os.nice on Windows)
            os.nice(19)
    with contextlib.suppress(BrokenPipeError, EOFError):
        serve(sys.stdin.buffer, sys.stdout.buffer)
