"""reconstruct board: the printed board at exact scale (issue 19, point 4)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from graspkit.charuco import BoardConfig, detect
from reconstruct.board import PrintConfig, write_board_pdf

pdfium = pytest.importorskip("pypdfium2")
DPI = 300


def _render(pdf_path) -> np.ndarray:
    """The PDF's page as a 300 dpi grey image, as a printer at 100% would lay it on paper."""
    doc = pdfium.PdfDocument(str(pdf_path))
    page = doc[0]
    img = page.render(scale=DPI / 72.0, grayscale=True).to_numpy()
    doc.close()
    return np.ascontiguousarray(img if img.ndim == 2 else img[..., 0])


@pytest.mark.parametrize(
    ("paper", "squares", "square_mm"), [("a4", (9, 7), None), ("letter", (7, 5), 30.0), ("a3", (15, 15), None)]
)
def test_rendered_board_is_found_and_its_squares_measure_what_the_json_says(tmp_path, paper, squares, square_mm):
    pdf, record = write_board_pdf(PrintConfig(squares=squares, square_mm=square_mm, paper=paper), tmp_path / "b.pdf")
    board = BoardConfig.load(record)
    assert (board.squares_x, board.squares_y) == squares
    if square_mm is not None:
        assert board.square_length == pytest.approx(square_mm / 1000)
    image = _render(pdf)
    ids, px = detect(board, image)
    assert len(ids) == (squares[0] - 1) * (squares[1] - 1)  # every inner corner found
    # Square side measured on the render: a least-squares scale from the board's corner grid (metres) to pixels.
    grid = board.board().getChessboardCorners()[ids][:, :2]
    a, b = grid - grid.mean(0), px - px.mean(0)
    px_per_m = float(np.sum(a * b) / np.sum(a * a))
    measured = px_per_m * board.square_length / (DPI / 0.0254)  # metres on paper
    assert measured == pytest.approx(board.square_length, rel=0.002)
    assert np.abs(a * px_per_m - b).max() < 1.5  # no skew or stretch: corners within 1.5 px of the fit


def test_a_board_that_does_not_fit_the_paper_is_refused_before_writing(tmp_path):
    out = tmp_path / "b.pdf"
    done = subprocess.run(
        [sys.executable, "-m", "reconstruct.cli", "board", "--out", str(out), "--square-mm", "30"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [done.stderr.strip()]  # one line
    assert "do not fit a4" in done.stderr
    assert "--square-mm 23" in done.stderr
    assert list(tmp_path.iterdir()) == []


def test_the_board_json_is_what_reconstruct_run_reads(tmp_path):
    _, record = write_board_pdf(PrintConfig(squares=(6, 4), paper="a4"), tmp_path / "desk.pdf")
    assert record.name == "desk.json"
    d = json.loads(record.read_text())
    assert BoardConfig(**d) == BoardConfig.load(record)
    assert d["marker_length"] < d["square_length"]
