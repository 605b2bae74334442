"""``python -m reproduce.calibrate [--quick]``: rerun the calibrated solenoid's friction fit
(``reproduce.calibration``, Tables 7.2/7.3 at 500 Hz) and print it as JSON, as the report computes it."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

from reproduce.calibration import RATE, calibrate
from reproduce.chapter4 import table_4_1
from reproduce.chapter7 import solenoid_tables
from reproduce.report import Context


def main(argv: Sequence[str] | None = None) -> int:
    """Fit and print; ``--quick`` uses the report's quick grid and shorter records."""
    parser = argparse.ArgumentParser(description="Fit the reproduction's solenoid friction (Tables 7.2/7.3).")
    parser.add_argument("--quick", action="store_true", help="coarser grid, shorter records")
    args = parser.parse_args(argv)
    ctx = Context(out=Path("."), quick=args.quick)
    row = next(r for r in table_4_1(ctx, RATE) if math.isclose(r.setpoint_prime, 1.8e-3))
    fitted = calibrate(solenoid_tables({RATE: row, 10_000.0: row}), args.quick, ctx.map)
    print(json.dumps({k: asdict(v) for k, v in fitted.items()}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
