"""Check the entropy-coded data of a sequential Huffman JPEG (SOF0/SOF1) before decoding it.

libjpeg decodes a JPEG whose scan data is corrupt into a picture anyway (it only prints a
"Corrupt JPEG data" warning to stderr, which OpenCV does not report), so :func:`scan_error`
replays the Huffman decoding of every scan, without the inverse DCT, and names the problems
libjpeg warns about:

- a bit pattern that is no code of the scan's Huffman table ("bad Huffman code");
- a scan that ends (marker or end of data) before all of its blocks were read ("premature end");
- more than :data:`EXTRANEOUS_SLACK` bytes after the last block of a scan or restart interval
  before the next marker ("extraneous bytes");
- a restart interval not closed by the expected RSTn marker.

Progressive, lossless and arithmetic-coded JPEGs are not checked (``None``), nor files whose
tables are incomplete (libjpeg refuses those itself).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np

from celldepth.core.jit import njit

EXTRANEOUS_SLACK = 8
"""Bytes tolerated between a scan's last block and its marker (decoders read ahead this far)."""
OK, BAD_CODE, PREMATURE, EXTRANEOUS, BAD_RESTART = range(5)
REASONS = {
    BAD_CODE: "bad Huffman code in the scan data",
    PREMATURE: "scan data ends before the last block",
    EXTRANEOUS: "extraneous bytes after the last block of a scan",
    BAD_RESTART: "restart marker missing or out of sequence",
}


LOOKAHEAD = 9
"""Huffman codes up to this many bits are decoded with one table look-up."""
Frame = tuple[tuple[int, int], dict[int, tuple[int, int, int]]]
"""A SOF0/SOF1 frame header: ((width, height), {component id: (h, v, quantization table)})."""


@njit
def _fill(data: np.ndarray, pos: int, acc: int, nbits: int, fake: int) -> tuple[int, ...]:
    """Top the bit buffer up to > 40 bits, un-stuffing FF 00; after the data ends (a marker or
    the end of the file) zero bits are padded in and counted in ``fake``."""
    while nbits <= 40:
        byte = 0
        if fake == 0 and pos < data.size:
            byte = data[pos]
            if byte != 0xFF:
                pos += 1
            elif pos + 1 < data.size and data[pos + 1] == 0:
                pos += 2
            else:
                byte = 0
                fake = 8
        else:
            fake += 8
        acc = ((acc << 8) | byte) & 0xFFFFFFFFFFFF
        nbits += 8
    return pos, acc, nbits, fake


@njit
def _marker_after(data: np.ndarray, pos: int, buffered: int) -> tuple[int, int, int]:
    """(status, position, code) of the next marker at or after byte ``pos``; ``buffered`` bytes
    were read but not used. EXTRANEOUS when more than EXTRANEOUS_SLACK bytes are unused."""
    skipped = buffered
    while pos + 1 < data.size:
        if data[pos] == 0xFF and data[pos + 1] == 0xFF:
            pos += 1  # fill byte
        elif data[pos] == 0xFF and data[pos + 1] != 0:
            status = EXTRANEOUS if skipped > EXTRANEOUS_SLACK else OK
            return status, pos, int(data[pos + 1])
        else:
            skipped += 1
            pos += 1
    return OK, data.size, -1


@njit
def _scan(
    data: np.ndarray,
    start: int,
    mcus: int,
    layout: np.ndarray,
    restart: int,
    tabs: np.ndarray,
    look: np.ndarray,
    vals: np.ndarray,
) -> tuple[int, int]:
    """Replay one scan from byte ``start``: (status, position of the marker that ends it).

    layout: DC table index of each block of one MCU (its AC table is that + 4);
    tabs[t] = (mincode, maxcode, valptr) per code length; look[t]: (length << 8 | symbol)
    of every LOOKAHEAD-bit prefix, 0 where the code is longer.
    """
    pos, acc, nbits, fake = start, 0, 0, 0
    rst = 0
    for m in range(mcus):
        for b in range(layout.size):
            k = 0  # next coefficient of the block: the DC difference, then runs of AC values
            while k < 64:
                t = layout[b] if k == 0 else layout[b] + 4
                if nbits < 32:
                    pos, acc, nbits, fake = _fill(data, pos, acc, nbits, fake)
                peek = (acc >> (nbits - 16)) & 0xFFFF
                hit = look[t, peek >> (16 - LOOKAHEAD)]
                if hit:
                    nbits -= hit >> 8
                    symbol = hit & 0xFF
                else:
                    symbol = -1
                    for length in range(LOOKAHEAD + 1, 17):
                        code = peek >> (16 - length)
                        if code <= tabs[t, 1, length]:
                            nbits -= length
                            symbol = vals[t, tabs[t, 2, length] + code - tabs[t, 0, length]]
                            break
                    if symbol < 0:
                        return BAD_CODE, pos
                if k == 0:
                    if symbol > 16:
                        return BAD_CODE, pos
                    nbits -= symbol  # the bits of the DC difference
                    k = 1
                elif symbol & 15 == 0 and symbol >> 4 != 15:
                    k = 64  # end of block
                else:
                    nbits -= symbol & 15
                    k += (symbol >> 4) + 1
                if nbits < fake:
                    return PREMATURE, pos
        if restart > 0 and (m + 1) % restart == 0 and m + 1 < mcus:
            status, pos, marker = _marker_after(data, pos, max(0, nbits - fake) // 8)
            if status != OK:
                return status, pos
            if marker != 0xD0 + rst:
                return BAD_RESTART, pos
            pos, acc, nbits, fake = pos + 2, 0, 0, 0
            rst = (rst + 1) % 8
    status, pos, _ = _marker_after(data, pos, max(0, nbits - fake) // 8)
    return status, pos


def _tables(
    payload: bytes, tabs: np.ndarray, look: np.ndarray, vals: np.ndarray, defined: set[int]
) -> None:
    """Read the Huffman tables of one DHT segment into slots 0-3 (DC) and 4-7 (AC)."""
    i = 0
    while i + 17 <= len(payload):
        tc, th = payload[i] >> 4, payload[i] & 15
        counts = payload[i + 1 : i + 17]
        n = sum(counts)
        symbols = payload[i + 17 : i + 17 + n]
        if tc > 1 or th > 3 or n > 256 or len(symbols) != n:
            return  # not a table libjpeg accepts: it refuses the file itself
        slot = th + 4 * tc
        code = index = 0
        tabs[slot, 1, :] = -1
        look[slot, :] = 0
        for length in range(1, 17):
            tabs[slot, 0, length] = code
            tabs[slot, 2, length] = index
            for k in range(counts[length - 1]):
                if length <= LOOKAHEAD:  # every 9-bit prefix starting with this code
                    first = (code + k) << (LOOKAHEAD - length)
                    look[slot, first : first + (1 << (LOOKAHEAD - length))] = (
                        length << 8
                    ) | symbols[index + k]
            if counts[length - 1]:
                tabs[slot, 1, length] = code + counts[length - 1] - 1
            code = (code + counts[length - 1]) << 1
            index += counts[length - 1]
        vals[slot, :n] = np.frombuffer(symbols, np.uint8)
        defined.add(slot)
        i += 17 + n


def _ceil(a: int, b: int) -> int:
    return -(-a // b)


def _layout(
    frame: dict[int, tuple[int, int, int]], sos: bytes, size: tuple[int, int]
) -> tuple[int, np.ndarray, set[int]]:
    """(MCU count, DC-table index per block of one MCU, table slots used) of one scan."""
    ns = sos[0]
    comps = [(sos[1 + 2 * k], sos[2 + 2 * k]) for k in range(ns)]
    if any(h * v == 0 for h, v, _ in frame.values()):
        raise ValueError("zero sampling factor")
    hmax = max(h for h, _, _ in frame.values())
    vmax = max(v for _, v, _ in frame.values())
    width, height = size
    blocks: list[int] = []
    slots: set[int] = set()
    for cid, tables in comps:
        if tables >> 4 > 3 or tables & 15 > 3:
            raise ValueError("Huffman table index over 3")
        h, v, _ = frame[cid]
        per = 1 if ns == 1 else h * v
        blocks += [tables >> 4] * per
        slots |= {tables >> 4, (tables & 15) + 4}
    if ns == 1:
        h, v, _ = frame[comps[0][0]]
        cols = _ceil(_ceil(width * h, hmax), 8)
        rows = _ceil(_ceil(height * v, vmax), 8)
        return cols * rows, np.array(blocks, np.int64), slots
    mcus = _ceil(width, 8 * hmax) * _ceil(height, 8 * vmax)
    return mcus, np.array(blocks, np.int64), slots


def _frame(payload: bytes) -> Frame | None:
    """((width, height), {component id: (h, v, quantization table)}) of a SOF0/SOF1 payload."""
    if len(payload) < 6 or len(payload) < 6 + 3 * payload[5]:
        return None  # a frame header libjpeg refuses itself
    height, width = struct.unpack(">HH", payload[1:5])
    frame = {}
    for k in range(payload[5]):
        cid, hv, tq = payload[6 + 3 * k : 9 + 3 * k]
        frame[cid] = (hv >> 4, hv & 15, tq)
    return (width, height), frame


@dataclass
class _Tables:
    """The Huffman tables defined so far: slots 0-3 DC, 4-7 AC (see :func:`_scan`)."""

    tabs: np.ndarray = field(default_factory=lambda: np.zeros((8, 3, 17), np.int64))
    look: np.ndarray = field(default_factory=lambda: np.zeros((8, 1 << LOOKAHEAD), np.int64))
    vals: np.ndarray = field(default_factory=lambda: np.zeros((8, 256), np.uint8))
    defined: set[int] = field(default_factory=set)


def _replay(
    data: bytes, start: int, sos: bytes, frame: Frame | None, restart: int, t: _Tables
) -> tuple[int, int] | None:
    """(status, end) of the scan whose header is ``sos`` and data begin at ``start``; None when
    the header is one libjpeg refuses itself (unknown component or table, zero sampling)."""
    if frame is None:
        return None
    try:
        mcus, layout, slots = _layout(frame[1], sos, frame[0])
    except (KeyError, ValueError, IndexError):
        return None
    if not slots <= t.defined:
        return None
    buf = np.frombuffer(data, np.uint8)
    return _scan(buf, start, mcus, layout, restart, t.tabs, t.look, t.vals)


def scan_error(data: bytes) -> str | None:
    """Why the scans of a sequential Huffman JPEG are corrupt, or None (sound or not checked)."""
    tables = _Tables()
    frame: Frame | None = None
    restart, i = 0, 2
    while i + 4 <= len(data) and data[i] == 0xFF:
        marker = data[i + 1]
        if marker == 0xFF or marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 1 if marker == 0xFF else 2
            continue
        if marker == 0xD9:
            return None
        (length,) = struct.unpack(">H", data[i + 2 : i + 4])
        payload = data[i + 4 : i + 2 + length]
        if marker in (0xC0, 0xC1):
            frame = _frame(payload)
        elif 0xC2 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            return None  # progressive, lossless or arithmetic: not checked
        elif marker == 0xC4:
            _tables(payload, tables.tabs, tables.look, tables.vals, tables.defined)
        elif marker == 0xDD and len(payload) >= 2:
            (restart,) = struct.unpack(">H", payload[:2])
        elif marker == 0xDA:
            replayed = _replay(data, i + 2 + length, payload, frame, restart, tables)
            if replayed is None:
                return None
            status, i = replayed
            if status != OK:
                return REASONS[status]
            continue
        i += 2 + length
    return None
