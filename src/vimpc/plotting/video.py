"""Videos of rendered frames: ``.gif`` (Pillow) or ``.mp4`` (ffmpeg), via matplotlib.

matplotlib's ``PillowWriter`` writes GIFs with Pillow (a matplotlib dependency);
``FFMpegWriter`` pipes the frames to the ``ffmpeg`` program, which must be on
``PATH``.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from vimpc.io import atomic_path
from vimpc.plotting import plt

#: File suffixes a video can be written as.
VIDEO_FORMATS = (".gif", ".mp4")


def check_video_path(path: str | os.PathLike) -> None:
    """Raise a one-line ValueError unless ``path`` can be written as a video here.

    Raises:
        ValueError: a suffix other than ``.gif`` / ``.mp4``, or ``.mp4`` without the
            ``ffmpeg`` program on ``PATH``.
    """
    suffix = Path(path).suffix.lower()
    if suffix not in VIDEO_FORMATS:
        raise ValueError(
            f"video file {str(path)!r} must end in {' or '.join(VIDEO_FORMATS)}"
        )
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise ValueError(
            f"writing {str(path)!r} needs the ffmpeg program (matplotlib's "
            "FFMpegWriter), which is not on PATH; install ffmpeg or write a .gif"
        )


def write_video(
    frames: np.ndarray, path: str | os.PathLike, *, fps: float = 15.0
) -> Path:
    """Write ``frames[T, height, width, 3]`` uint8 as a video, atomically.

    Args:
        frames: the frames in order.
        path: a ``.gif`` or ``.mp4`` file (see :func:`check_video_path`).
        fps: frames per second.

    Returns:
        The path written.
    """
    from matplotlib import animation

    check_video_path(path)
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[0] == 0 or frames.shape[-1] != 3:
        raise ValueError(f"frames must be [T, height, width, 3], got {frames.shape}")
    path = Path(path)
    height, width = frames.shape[1:3]
    dpi = 100
    fig = plt.figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_axis_off()
    image = ax.imshow(frames[0])
    writer = (
        animation.PillowWriter(fps=fps)
        if path.suffix.lower() == ".gif"
        else animation.FFMpegWriter(fps=fps, codec="h264")
    )
    try:
        with atomic_path(path) as tmp:
            # The writers pick the container from the suffix of the file name.
            target = tmp.with_name(tmp.name + path.suffix)
            try:
                with writer.saving(fig, str(target), dpi=dpi):
                    for frame in frames:
                        image.set_data(frame)
                        writer.grab_frame()
                os.replace(target, tmp)
            finally:
                if target.exists():
                    target.unlink()
    finally:
        plt.close(fig)
    return path
