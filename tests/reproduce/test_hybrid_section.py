"""The report's hybrid-stage section: its tables carry the measured moves, the raster and the Monte Carlo's
counts."""

from __future__ import annotations

import re
from pathlib import Path

from reproduce import hybrid
from reproduce.report import Context


def test_the_hybrid_section_reports_each_move_and_each_monte_carlo_case(tmp_path: Path) -> None:
    ctx = Context(out=tmp_path, quick=True, workers=1)
    text = hybrid.section(ctx).markdown()
    assert text.startswith(f"## {hybrid.HEADING}")
    rows = [line for line in text.splitlines() if line.startswith("| ")]
    # 4 controllers (two dual-stage designs, the solenoid alone, the piezo alone) x 2 moves, and 2 designs
    moves = [r for r in rows if "step on x |" in r or "diagonal |" in r]
    assert len(moves) == 8
    for r in moves:
        cells = [c.strip() for c in r.strip("|").split("|")]
        if cells[0] in hybrid.DESIGNS:  # the claim: ends within 5 nm, settles within the goal
            assert all(c.endswith(" nm") and abs(float(c[:-3])) <= 5 for c in cells[2:4])
            assert all(float(c) < hybrid.GOAL * 1e3 for c in cells[4:6])
        elif cells[0].startswith("piezo"):
            assert cells[2].endswith("µm") and abs(float(cells[2][:-3])) > 900  # it stops at its stroke
    counts = [r for r in rows if r.startswith(("| mrzvb_pi | ", "| split | ")) and "%" in r and "mm" not in r]
    assert len(counts) == 2
    for r in counts:
        n = [int(m) for m in re.findall(r"(\d+) \(\d+ %\)", r)]
        assert sum(n) == 50  # quick: 50 draws, each in one case
    # the raster (quick: its first 4 lines): each design with and without coarse retries; without them the
    # fine stage scans alone (share 1.00) within a micrometre, and the retries' jumps are the peaks
    scans = {
        (c[0], c[1]): c
        for r in rows
        if (c := [x.strip() for x in r.strip("|").split("|")])[1] in ("on", "off")
    }
    assert set(scans) == {(d, retry) for d in hybrid.DESIGNS for retry in ("on", "off")}
    for d in hybrid.DESIGNS:
        off, on = scans[d, "off"], scans[d, "on"]
        assert off[2].endswith(" nm") and float(off[2][:-3]) < 1000 and off[6:8] == ["1.00", "1.00"]
        assert on[3].endswith("µm") and float(on[3][:-3]) > 3
    assert ctx.figures and ctx.figures[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not ctx.findings  # the goal is met, so nothing to record
