"""Loading MovingAI ``.map`` files and small ASCII maps.

MovingAI octile format (https://movingai.com/benchmarks/formats.html)::

    type octile
    height H
    width W
    map
    <H rows of exactly W characters>

Passable characters are ``.``, ``G`` and ``S``; blocked characters are ``@``, ``O``, ``T`` and ``W``
(``W`` is water, which a ground robot cannot cross).  The loader returns a boolean array of shape
``(H, W)`` that is ``True`` where a cell is blocked.
"""

from __future__ import annotations

import errno
import os
import re
import string
import textwrap

import numpy as np

__all__ = ["load_movingai", "parse_ascii_map", "PASSABLE_CHARS", "BLOCKED_CHARS"]

PASSABLE_CHARS = frozenset(".GS")
BLOCKED_CHARS = frozenset("@OTW")
_VALID_CHARS = PASSABLE_CHARS | BLOCKED_CHARS

# Byte -> blocked lookup table, used after every character has been validated.
_BLOCKED_LUT = np.zeros(256, dtype=bool)
for _c in BLOCKED_CHARS:
    _BLOCKED_LUT[ord(_c)] = True
del _c

_INT_RE = re.compile(r"[+-]?[0-9]+")
_HEADER_LINES = 4


def _fail(path: str, lineno: int, message: str) -> ValueError:
    return ValueError(f"{path}: line {lineno}: {message}")


def _parse_dimension(path: str, lines: list[str], index: int, key: str) -> int:
    lineno = index + 1
    if index >= len(lines):
        raise _fail(path, lineno, f"missing header line '{key} <positive integer>' (file ended)")
    line = lines[index]
    tokens = line.split()
    if len(tokens) != 2 or tokens[0] != key:
        raise _fail(path, lineno, f"expected header line '{key} <positive integer>', got {line!r}")
    raw = tokens[1]
    if not _INT_RE.fullmatch(raw):
        raise _fail(path, lineno, f"{key} must be a positive integer, got {raw!r}")
    value = int(raw)
    if value <= 0:
        raise _fail(path, lineno, f"{key} must be a positive integer, got {raw!r}")
    return value


def _read_lines(path: str) -> list[str]:
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except FileNotFoundError:
        raise FileNotFoundError(errno.ENOENT, "MovingAI map file not found", path) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        # Never fails; any non-ASCII character is then reported as unknown with its position.
        text = data.decode("latin-1")
    lines = text.split("\n")
    # Accept \r\n line endings: drop exactly one trailing \r per line.
    return [line[:-1] if line.endswith("\r") else line for line in lines]


def load_movingai(path: str | os.PathLike[str]) -> np.ndarray:
    """Load a MovingAI octile ``.map`` file.

    Args:
        path: path of the ``.map`` file.

    Returns:
        ``np.ndarray`` of dtype ``bool`` and shape ``(height, width)``; ``True`` where blocked
        (``@ O T W``), ``False`` where passable (``. G S``).

    Raises:
        FileNotFoundError: the file does not exist (the message names the path).
        ValueError: the file is malformed.  The message is ``"<path>: line <n>: <what is wrong>"``
            with the 1-based line number and the offending value (and the 1-based column for an
            unknown character).  Trailing blank lines (and a final newline) are tolerated; any other
            deviation from the header / row count / row width is an error.
    """
    path_str = os.fspath(path)
    lines = _read_lines(path_str)

    # Header.
    if not lines or lines[0].split() != ["type", "octile"]:
        got = lines[0] if lines else ""
        raise _fail(path_str, 1, f"expected header line 'type octile', got {got!r}")
    height = _parse_dimension(path_str, lines, 1, "height")
    width = _parse_dimension(path_str, lines, 2, "width")
    if len(lines) < _HEADER_LINES or lines[3].strip() != "map":
        got = lines[3] if len(lines) >= _HEADER_LINES else "<end of file>"
        raise _fail(path_str, 4, f"expected header line 'map', got {got!r}")

    # Map rows; tolerate trailing blank (whitespace-only) lines.
    rows = lines[_HEADER_LINES:]
    while rows and not rows[-1].strip():
        rows.pop()
    if len(rows) < height:
        lineno = _HEADER_LINES + len(rows) + 1
        raise _fail(
            path_str,
            lineno,
            f"too few map rows: header says height {height}, found {len(rows)} row(s) (file ended)",
        )
    if len(rows) > height:
        lineno = _HEADER_LINES + height + 1
        raise _fail(
            path_str,
            lineno,
            f"too many map rows: header says height {height}, found {len(rows)} rows; "
            f"unexpected row {rows[height]!r}",
        )

    for r, row in enumerate(rows):
        lineno = _HEADER_LINES + r + 1
        if len(row) != width:
            raise _fail(
                path_str,
                lineno,
                f"map row {r} has length {len(row)}, expected width {width}: {row!r}",
            )
        bad = set(row) - _VALID_CHARS
        if bad:
            col = next(i for i, ch in enumerate(row) if ch in bad)
            raise _fail(
                path_str,
                lineno,
                f"unknown map character {row[col]!r} at column {col + 1} (passable: '.GS', blocked: '@OTW')",
            )

    codes = np.frombuffer("".join(rows).encode("ascii"), dtype=np.uint8).reshape(height, width)
    return _BLOCKED_LUT[codes]


def parse_ascii_map(text: str) -> tuple[np.ndarray, dict[str, tuple[int, int]]]:
    """Parse a small ASCII grid, e.g. for tests::

        blocked, marks = parse_ascii_map('''
            S..#
            .#.G
        ''')

    ``#`` or ``@`` is a blocked cell, ``.`` a free cell, and any ASCII letter a free cell whose
    ``(row, col)`` is returned in the dict under that letter (each letter at most once; letters are
    case-sensitive).  Common indentation (``textwrap.dedent``), leading/trailing blank lines,
    trailing whitespace on each row and ``\\r`` line endings are stripped.

    Returns:
        ``(blocked, markers)``: a bool array ``(H, W)`` (``True`` = blocked) and the letter positions.

    Raises:
        ValueError: empty map, ragged rows, an unknown character, or a repeated letter.
    """
    lines = [line.rstrip() for line in textwrap.dedent(text.replace("\r\n", "\n")).split("\n")]
    while lines and not lines[0]:
        lines.pop(0)
    while lines and not lines[-1]:
        lines.pop()
    if not lines:
        raise ValueError("ASCII map is empty")
    width = len(lines[0])
    blocked = np.zeros((len(lines), width), dtype=bool)
    markers: dict[str, tuple[int, int]] = {}
    for r, row in enumerate(lines):
        if len(row) != width:
            raise ValueError(
                f"ASCII map row {r} has length {len(row)}, expected {width} (ragged rows): {row!r}"
            )
        for c, ch in enumerate(row):
            if ch in "#@":
                blocked[r, c] = True
            elif ch == ".":
                pass
            elif ch in string.ascii_letters:
                if ch in markers:
                    raise ValueError(
                        f"ASCII map letter {ch!r} appears more than once: at {markers[ch]} and {(r, c)}"
                    )
                markers[ch] = (r, c)
            else:
                raise ValueError(f"unknown ASCII map character {ch!r} at row {r}, column {c}")
    return blocked, markers
