"""Downloads of stored samples: the media types and the attachment response the records routes share.

CSV exports have a header row with units (``t [s],position [m],...``); .mat exports are MATLAB 5 files
(``scipy.io.loadmat``) with ``t``, one variable per channel, ``sample_rate``, ``units``, ``metadata``.
"""

from __future__ import annotations

from fastapi import Response

from backend.api.deps import not_found
from backend.records.store import Trace

CSV = "text/csv; charset=utf-8"
MAT = "application/x-matlab-data"
ZIP = "application/zip"
PARQUET = "application/vnd.apache.parquet"


def download(content: str | bytes, media_type: str, filename: str) -> Response:
    """``content`` as an attachment named ``filename``."""
    return Response(
        content, media_type=media_type, headers={"Content-Disposition": f'attachment; filename="{filename}"'}
    )


def stored(trace: Trace | None, what: str) -> Trace:
    """The stored samples ``trace``, or a 404 saying ``what`` is missing."""
    if trace is None:
        raise not_found(what)
    return trace
