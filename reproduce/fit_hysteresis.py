"""``python -m reproduce.fit_hysteresis``: rerun the piezo's Bouc-Wen fit (``reproduce.piezo_hysteresis``,
Table 7.7's 2-mode ZV steady states) and print it as JSON, as the report computes it."""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

from reproduce.piezo_hysteresis import fit
from reproduce.report import Context


def main(argv: Sequence[str] | None = None) -> int:
    """Fit and print."""
    parser = argparse.ArgumentParser(description="Fit the piezo's Bouc-Wen hysteresis to Table 7.7's ZV.")
    parser.parse_args(argv)
    print(json.dumps(asdict(fit(Context(out=Path("."), quick=False))), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
