"""Figures. The only subpackage that imports matplotlib (Agg backend, no display)."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402

from vimpc.io import atomic_path  # noqa: E402


def save(fig, path: str | os.PathLike) -> Path:
    """Save a figure atomically (:func:`vimpc.io.atomic_path`) and close it.

    Args:
        fig: the matplotlib figure.
        path: destination; its suffix picks the format.

    Returns:
        The path written.
    """
    path = Path(path)
    if not path.suffix:
        raise ValueError(f"figure path {str(path)!r} has no suffix (.png, .pdf, .svg)")
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=120, bbox_inches="tight", format=path.suffix[1:])
    finally:
        plt.close(fig)
    return path


__all__ = ["plt", "save"]
