"""Figures. The only subpackage that imports matplotlib (Agg backend, no display)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402


def save(fig, path: str | os.PathLike) -> Path:
    """Save a figure atomically (temporary file, then rename) and close it.

    Args:
        fig: the matplotlib figure.
        path: destination; its suffix picks the format.

    Returns:
        The path written.
    """
    path = Path(path)
    if not path.suffix:
        raise ValueError(f"figure path {str(path)!r} has no suffix (.png, .pdf, .svg)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix
    )
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=120, bbox_inches="tight", format=path.suffix[1:])
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


__all__ = ["plt", "save"]
