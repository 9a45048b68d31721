"""MovingAI loader on the shared benchmark maps, malformed-file errors, and parse_ascii_map."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import numpy as np
import pytest

from hybridnav.maps import load_movingai, parse_ascii_map

# name -> (height, width, (min, max) plausible blocked fraction)
MAPS = {
    "den312d.map": (81, 65, (0.45, 0.62)),
    "empty-48-48.map": (48, 48, (0.0, 0.0)),
    "maze-32-32-2.map": (32, 32, (0.25, 0.45)),
    "random-32-32-20.map": (32, 32, (0.15, 0.25)),
    "random-64-64-10.map": (64, 64, (0.07, 0.13)),
    "random-64-64-20.map": (64, 64, (0.15, 0.25)),
    "room-64-64-8.map": (64, 64, (0.15, 0.3)),
    "warehouse-10-20-10-2-1.map": (63, 161, (0.35, 0.5)),
}


def movingai_dir() -> Path:
    """The eight MovingAI maps shipped in the repository (``data/movingai``)."""
    return Path(__file__).resolve().parents[1] / "data" / "movingai"


def map_path(name: str) -> Path:
    path = movingai_dir() / name
    return path


def reference_decode(path: Path) -> tuple[int, int, np.ndarray]:
    """Independent decoder: header dims and a char-by-char blocked mask."""
    lines = path.read_text().splitlines()
    h = int(lines[1].split()[1])
    w = int(lines[2].split()[1])
    rows = lines[4 : 4 + h]
    mask = np.array([[ch in "@OTW" for ch in row] for row in rows], dtype=bool)
    return h, w, mask


# ---------------------------------------------------------------------------------------------
# Shared benchmark maps


@pytest.mark.parametrize("name", sorted(MAPS))
def test_load_shared_map(name):
    path = map_path(name)
    exp_h, exp_w, (lo, hi) = MAPS[name]
    blocked = load_movingai(path)
    h, w, ref = reference_decode(path)
    assert (h, w) == (exp_h, exp_w)
    assert blocked.shape == (h, w)
    assert blocked.dtype == np.bool_
    np.testing.assert_array_equal(blocked, ref)
    frac = float(blocked.mean())
    assert lo <= frac <= hi, f"{name}: blocked fraction {frac:.3f} outside [{lo}, {hi}]"
    # str and Path both accepted.
    np.testing.assert_array_equal(load_movingai(str(path)), blocked)


def test_known_characters_map_right():
    den = load_movingai(map_path("den312d.map"))
    assert den[0].all()  # first row is all 'T'
    # line 7 of the file (row 2): "TTTTT.TTTTT.TTTTTTT.........TTTT..."
    assert den[2, 4] and not den[2, 5] and den[2, 6] and not den[2, 11]
    assert not den[2, 19:28].any() and den[2, 28]

    empty = load_movingai(map_path("empty-48-48.map"))
    assert not empty.any()

    rnd = load_movingai(map_path("random-32-32-20.map"))
    # line 22 (row 17): ".@......@@@..@.@..@.@..@@....@T@" -- '@' and 'T' blocked, '.' free
    assert not rnd[17, 0] and rnd[17, 1] and rnd[17, 8] and rnd[17, 29] and rnd[17, 30] and rnd[17, 31]
    assert not rnd[17, 28] and not rnd[17, 11]


def test_sha256sums_match():
    folder = movingai_dir()
    sums_file = folder / "SHA256SUMS"
    entries = {}
    for line in sums_file.read_text().splitlines():
        if not line.strip():
            continue
        digest, name = line.split(maxsplit=1)
        entries[name.lstrip("*").strip()] = digest.lower()
    assert set(entries) == set(MAPS)
    for name, digest in entries.items():
        actual = hashlib.sha256((folder / name).read_bytes()).hexdigest()
        assert actual == digest, f"{name}: sha256 {actual} != {digest}"


# ---------------------------------------------------------------------------------------------
# Synthetic files

VALID = "type octile\nheight 3\nwidth 4\nmap\n.@..\nGSTW\n..O.\n"
VALID_MASK = np.array(
    [[0, 1, 0, 0], [0, 0, 1, 1], [0, 0, 1, 0]],
    dtype=bool,
)


def write(tmp_path: Path, text: str, name: str = "bad.map") -> Path:
    path = tmp_path / name
    path.write_bytes(text.encode("utf-8"))
    return path


def test_valid_synthetic_file(tmp_path):
    np.testing.assert_array_equal(load_movingai(write(tmp_path, VALID, "ok.map")), VALID_MASK)


@pytest.mark.parametrize(
    "text",
    [
        VALID.replace("\n", "\r\n"),  # Windows line endings
        VALID.rstrip("\n"),  # no final newline
        VALID + "\n\n",  # trailing blank lines
        VALID + "\r\n  \n",  # trailing whitespace-only lines
    ],
    ids=["crlf", "no-final-newline", "trailing-blank-lines", "trailing-whitespace-lines"],
)
def test_tolerated_variants(tmp_path, text):
    np.testing.assert_array_equal(load_movingai(write(tmp_path, text, "variant.map")), VALID_MASK)


MALFORMED = {
    # id: (text, line number, substring of the bad value)
    "bad-first-header": (VALID.replace("type octile", "type hexagon"), 1, "type hexagon"),
    "missing-type-line": (VALID.replace("type octile\n", ""), 1, "height 3"),
    "empty-file": ("", 1, "type octile"),
    "height-abc": (VALID.replace("height 3", "height abc"), 2, "abc"),
    "height-zero": (VALID.replace("height 3", "height 0"), 2, "'0'"),
    "height-float": (VALID.replace("height 3", "height 3.0"), 2, "3.0"),
    "width-negative": (VALID.replace("width 4", "width -3"), 3, "-3"),
    "width-missing-value": (VALID.replace("width 4", "width"), 3, "width"),
    "swapped-height-width": (VALID.replace("height 3\nwidth 4", "width 4\nheight 3"), 2, "width 4"),
    "bad-map-line": (VALID.replace("\nmap\n", "\nmapp\n"), 4, "mapp"),
    "header-only": ("type octile\nheight 3\nwidth 4\n", 4, "map"),
    "too-few-rows": ("type octile\nheight 3\nwidth 4\nmap\n.@..\nGSTW\n", 7, "found 2"),
    "no-rows": ("type octile\nheight 3\nwidth 4\nmap\n\n", 5, "found 0"),
    "too-many-rows": (VALID + "....\n", 8, "'....'"),
    "row-too-short": (VALID.replace("GSTW", "GST"), 6, "length 3"),
    "row-too-long": (VALID.replace("..O.", "..O.."), 7, "length 5"),
    "blank-row-inside": ("type octile\nheight 3\nwidth 4\nmap\n.@..\n\n..O.\n", 6, "length 0"),
    "unknown-char": (VALID.replace(".@..", ".@X."), 5, "'X' at column 3"),
    "unknown-char-crlf": (VALID.replace(".@..", ".@X.").replace("\n", "\r\n"), 5, "'X' at column 3"),
    "space-in-row": (VALID.replace("GSTW", "GS W"), 6, "' ' at column 3"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_files_raise_value_error(tmp_path, case):
    text, lineno, value = MALFORMED[case]
    path = write(tmp_path, text, f"{case}.map")
    with pytest.raises(ValueError) as excinfo:
        load_movingai(path)
    msg = str(excinfo.value)
    assert path.name in msg and str(path) in msg, msg
    assert re.search(rf"\bline {lineno}\b", msg), msg
    assert value in msg, msg


def test_missing_file_raises_file_not_found(tmp_path):
    missing = tmp_path / "does-not-exist.map"
    with pytest.raises(FileNotFoundError) as excinfo:
        load_movingai(missing)
    assert str(missing) in str(excinfo.value)
    assert excinfo.value.filename == str(missing)


# ---------------------------------------------------------------------------------------------
# parse_ascii_map


def test_parse_ascii_map_basic():
    blocked, marks = parse_ascii_map(
        """
        S..#
        .@.G
        A...
        """
    )
    assert blocked.dtype == np.bool_
    np.testing.assert_array_equal(blocked, [[0, 0, 0, 1], [0, 1, 0, 0], [0, 0, 0, 0]])
    assert marks == {"S": (0, 0), "G": (1, 3), "A": (2, 0)}
    for r, c in marks.values():
        assert not blocked[r, c]


def test_parse_ascii_map_no_markers_and_crlf():
    blocked, marks = parse_ascii_map("..\r\n#.\r\n")
    np.testing.assert_array_equal(blocked, [[0, 0], [1, 0]])
    assert marks == {}


def test_parse_ascii_map_letters_case_sensitive():
    _, marks = parse_ascii_map("aA\nbB")
    assert marks == {"a": (0, 0), "A": (0, 1), "b": (1, 0), "B": (1, 1)}


@pytest.mark.parametrize(
    "text, match",
    [
        ("S.\n.S", "more than once"),
        ("...\n..\n...", "ragged"),
        ("..\n.*", r"unknown .*'\*'"),
        ("..\n1.", "unknown"),
        ("", "empty"),
        ("\n   \n\n", "empty"),
        (". .\n...", "unknown"),
    ],
)
def test_parse_ascii_map_errors(text, match):
    with pytest.raises(ValueError, match=match):
        parse_ascii_map(text)
