"""The ChArUco board to print for real photos: a PDF at exact scale, with a ruler to check the print.

``write_board_pdf(cfg, out)`` writes ``out`` (one page, the board at its true size, a 100 mm ruler and how to
print it) and the board's description beside it (``board.pdf`` -> ``board.json``), which ``reconstruct run
--board`` reads. The board is a
raster at 20 px/mm (508 dpi, a whole number of pixels a marker cell) placed at exactly its size in millimetres.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2

from graspkit.charuco import BoardConfig
from graspkit.errors import UserError
from graspkit.files import check_output_file, imwrite, write_bytes

PAPERS_MM = {"a4": (210.0, 297.0), "letter": (215.9, 279.4), "a3": (297.0, 420.0)}
MARGIN_MM = 12.0  # what office printers leave unprinted, with room to spare
RULER_MM = 100.0
FOOTER_MM = 22.0  # the ruler and two lines of text under the board
PRINT_PX_PER_MM = 20
MARKER_RATIO = 22.0 / 30.0  # marker side / square side, as the capture's default board


@dataclass(frozen=True)
class PrintConfig:
    """What to print: ``squares`` (x, y) of ``square_mm`` each (None: the largest whole millimetre that fits)
    on ``paper``."""

    squares: tuple[int, int] = (9, 7)
    square_mm: float | None = None
    paper: str = "a4"
    dictionary: str = "DICT_5X5_100"

    def __post_init__(self) -> None:
        if self.paper not in PAPERS_MM:
            raise UserError(f"--paper must be one of {', '.join(PAPERS_MM)}, got {self.paper!r}")
        if len(self.squares) != 2 or min(self.squares) < 3 or max(self.squares) > 30:
            raise UserError(f"--squares must be XxY with 3 to 30 squares a side, got {self.squares}")
        if self.square_mm is not None and not 5.0 <= self.square_mm <= 200.0:
            raise UserError(f"--square-mm must lie between 5 and 200, got {self.square_mm:g}")

    def page(self) -> tuple[str, float, float]:
        """(orientation 'P' or 'L', page width, page height) in mm: the board's long side along the page's."""
        w, h = PAPERS_MM[self.paper]
        return ("L", h, w) if self.squares[0] > self.squares[1] else ("P", w, h)

    def largest_square_mm(self) -> float:
        """The largest square (mm) that fits the page inside its margins."""
        _, pw, ph = self.page()
        return float(
            int(min((pw - 2 * MARGIN_MM) / self.squares[0], (ph - 2 * MARGIN_MM - FOOTER_MM) / self.squares[1]))
        )

    def board(self) -> BoardConfig:
        """The board this prints, in metres, as ``board.json`` records it."""
        fits = self.largest_square_mm()
        side = fits if self.square_mm is None else self.square_mm
        if side > fits:
            sx, sy = self.squares
            raise UserError(
                f"{sx}x{sy} squares of {side:g} mm ({sx * side:g} x {sy * side:g} mm) do not fit {self.paper} with "
                f"{MARGIN_MM:g} mm margins and the ruler; use --square-mm {fits:g} or less, fewer --squares, or "
                "a larger --paper"
            )
        if side < 10.0:
            fix = "fewer --squares or a larger --paper" if self.square_mm is None else "a --square-mm of 10 or more"
            raise UserError(f"squares of {side:g} mm are too small to find in photos; use {fix}")
        return BoardConfig(
            squares_x=self.squares[0],
            squares_y=self.squares[1],
            square_length=side / 1000.0,
            marker_length=round(side * MARKER_RATIO, 1) / 1000.0,
            dictionary=self._dictionary(),
        )

    def _dictionary(self) -> str:
        """``dictionary``, or for the default one a larger 5x5 dictionary where the board has more markers than
        its 100 (a 15 x 15 board has 112)."""
        markers = self.squares[0] * self.squares[1] // 2
        if self.dictionary != "DICT_5X5_100" or markers <= 100:
            return self.dictionary
        return "DICT_5X5_250" if markers <= 250 else "DICT_5X5_1000"


def write_board_pdf(cfg: PrintConfig, out: Path, overwrite: bool = False) -> tuple[Path, Path]:
    """Write the board PDF ``out`` and its description ``out`` with ``.json`` beside it. Returns (pdf, json)."""
    from fpdf import FPDF

    out = Path(out)
    if out.suffix.lower() != ".pdf":
        raise UserError(f"--out must name a .pdf file, got {out}")
    board = cfg.board()  # refuses a board that does not fit the paper
    record = out.with_suffix(".json")
    check_output_file(out, "--out", overwrite)
    check_output_file(record, "--out", overwrite)
    side_mm = board.square_length * 1000.0
    w_mm, h_mm = board.squares_x * side_mm, board.squares_y * side_mm
    orientation, pw, _ = cfg.page()
    x0, y0 = (pw - w_mm) / 2, MARGIN_MM
    pdf = FPDF(orientation=orientation, unit="mm", format=cfg.paper.upper() if cfg.paper != "letter" else "letter")
    pdf.set_auto_page_break(False)
    pdf.set_creator("graspkit reconstruct board")
    pdf.add_page()
    with tempfile.TemporaryDirectory() as tmp:
        png = Path(tmp) / "board.png"
        image = board.board().generateImage(
            (round(w_mm * PRINT_PX_PER_MM), round(h_mm * PRINT_PX_PER_MM)), marginSize=0
        )
        imwrite(png, cv2.cvtColor(image, cv2.COLOR_GRAY2BGR))
        pdf.image(str(png), x=x0, y=y0, w=w_mm, h=h_mm)
    ruler_y = y0 + h_mm + 8.0
    pdf.set_line_width(0.3)
    pdf.line(x0, ruler_y, x0 + RULER_MM, ruler_y)
    for k in range(11):  # a tick every centimetre, longer at the ends and the middle
        tick = 3.0 if k in (0, 5, 10) else 1.5
        pdf.line(x0 + 10.0 * k, ruler_y - tick, x0 + 10.0 * k, ruler_y)
    pdf.set_font("helvetica", size=8)
    pdf.set_xy(x0 + RULER_MM + 3.0, ruler_y - 2.5)
    pdf.cell(text=f"{RULER_MM:g} mm: measure it; print at 100% (actual size), never 'fit to page'")
    pdf.set_xy(x0, ruler_y + 2.0)
    pdf.cell(
        text=f"ChArUco {board.squares_x}x{board.squares_y}, squares {side_mm:g} mm, markers "
        f"{board.marker_length * 1000:g} mm, {board.dictionary}; keep {record.name} with the photos "
        f"(reconstruct run --board {record.name})"
    )
    write_bytes(out, bytes(pdf.output()))
    board.save(record)
    return out, record
