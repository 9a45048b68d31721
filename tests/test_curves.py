"""Learning curves from real TensorBoard event files, and the README results markers."""

from __future__ import annotations

import pytest
from torch.utils.tensorboard import SummaryWriter

from hybridnav.evaluation.curves import main as curves_main
from hybridnav.evaluation.curves import read_scalars
from hybridnav.evaluation.report import update_document


def write_run(path, points):
    writer = SummaryWriter(str(path))
    for step, value in points:
        writer.add_scalar("eval/success_rate", value, step)
    writer.close()


def test_curves_read_event_files_and_draw_them(tmp_path):
    write_run(tmp_path / "a", [(0, 0.1), (500_000, 0.5), (1_000_000, 0.8)])
    write_run(tmp_path / "b", [(250_000, 0.2)])
    assert read_scalars(tmp_path / "a") == [
        (0, pytest.approx(0.1)),
        (500_000, 0.5),
        (1_000_000, pytest.approx(0.8)),
    ]
    out = tmp_path / "fig" / "curves.png"
    curves_main([f"run a={tmp_path / 'a'}", f"b={tmp_path / 'b'}", "--out", str(out)])
    assert out.read_bytes()[:4] == b"\x89PNG"
    rows = out.with_suffix(".csv").read_text().splitlines()
    assert rows[0] == "label,frames,eval/success_rate" and len(rows) == 5 and rows[1].startswith("run a,0,")


def test_curves_name_a_folder_without_events(tmp_path):
    with pytest.raises(FileNotFoundError, match="no TensorBoard event files"):
        read_scalars(tmp_path)


def test_update_document_replaces_only_between_markers(tmp_path):
    doc = tmp_path / "README.md"
    doc.write_text("intro\n<!-- results:t -->\nold\n<!-- /results:t -->\nend\n")
    update_document(doc, "t", "| a |\n|---|\n")
    assert doc.read_text() == "intro\n<!-- results:t -->\n| a |\n|---|\n<!-- /results:t -->\nend\n"
    with pytest.raises(ValueError, match="results:other"):
        update_document(doc, "other", "x")
