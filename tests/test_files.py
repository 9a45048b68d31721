"""Output files are written atomically, readable by everyone."""

from __future__ import annotations

import stat

import pytest

from hybridnav.files import FILE_MODE, write_atomic


def test_a_written_file_is_complete_and_world_readable(tmp_path):
    path = write_atomic(tmp_path / "sub" / "out.txt", lambda tmp: tmp.write_text("hello"))
    assert path.read_text() == "hello"
    assert stat.S_IMODE(path.stat().st_mode) == FILE_MODE == 0o644
    assert [p.name for p in path.parent.iterdir()] == ["out.txt"]  # no temporary file left behind


def test_a_failed_write_keeps_the_previous_file(tmp_path):
    path = write_atomic(tmp_path / "out.txt", lambda tmp: tmp.write_text("old"))

    def crash(tmp):
        tmp.write_text("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        write_atomic(path, crash)
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]
