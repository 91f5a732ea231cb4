"""The thin orchestration layer: campaign files in, results out.

Each step reads what it needs (through :mod:`shoerig.io`), calls the pure
functions, and turns their failures into input errors that name the file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .campaign import Campaign
from .errors import ShoerigInputError
from .io import FrameSource, read_image_gray, read_timestamps
from .vision.calibration import Calibration, calibrate
from .vision.track import TrackResult, track_frames

__all__ = ["calibrate_campaign", "track_video", "frame_times", "pixel_maps"]


def calibrate_campaign(camp: Campaign) -> Calibration:
    """Calibrate the camera of a campaign (its chessboard and plane images)."""
    names = [str(p) for p in camp.camera.calibration_images]
    images = [read_image_gray(p) for p in camp.camera.calibration_images]
    plane = read_image_gray(camp.camera.plane_image)
    return calibrate(images, camp.camera.board.inner_corners, camp.camera.board.square, plane,
                     image_names=names, plane_name=str(camp.camera.plane_image))


def frame_times(source: FrameSource, timestamps=None, n=None):
    """Time of each frame [s]: from a timestamps CSV, else from the file's frame rate.

    Returns NaN times for a folder of frames without timestamps.
    """
    if timestamps is not None:
        frames, times = read_timestamps(timestamps)
        if np.any(frames != np.arange(len(frames))):
            raise ShoerigInputError(f"{timestamps}: frame column must count 0, 1, 2, ... (one row per frame)")
        if source.count is not None and len(frames) != source.count:
            raise ShoerigInputError(f"{timestamps}: {len(frames)} rows but {source.path} has {source.count} frames")
        return times
    count = source.count if source.count is not None else n
    if source.fps is None:
        return None
    return np.arange(count if count is not None else 0) / source.fps


def pixel_maps(size):
    """Identity "plate maps" for footage without a calibration: positions in pixels.

    Returns x = column, y = row (so the result's x, y are in px, y down) and
    unit areas.
    """
    W, H = size
    vv, uu = np.mgrid[0:H, 0:W].astype(float)
    return uu, vv, np.ones_like(uu)


def track_video(video, cal: Calibration | None, *, timestamps=None, roi=None, progress: bool = False,
                maps=None, shape: str = "plus", polarity: str = "bright") -> TrackResult:
    """Track the marker in one video (file or folder of frames).

    Parameters
    ----------
    video : str or Path
    cal : Calibration
    timestamps : str or Path, optional
        ``frame,time_s`` CSV; otherwise the file's frame rate gives the times.
    roi : tuple of int, optional
        ``(x, y, w, h)`` [px] to search first.
    progress : bool
        Progress bar on a terminal.
    maps : tuple of ndarray, optional
        Precomputed :meth:`Calibration.plate_maps` (reuse across videos).
    shape, polarity : str
        Target kind (:class:`shoerig.vision.track.MarkerTracker`).

    With ``cal=None`` the track's x, y are image pixels (x right, y down).
    """
    from tqdm.auto import tqdm

    src = FrameSource(video, keep_depth=True)
    if cal is not None and (src.size[0], src.size[1]) != tuple(cal.camera.image_size):
        raise ShoerigInputError(f"{video}: frames are {src.size[0]}x{src.size[1]} px but the camera was "
                                f"calibrated at {cal.camera.image_size[0]}x{cal.camera.image_size[1]}")
    times = frame_times(src, timestamps)
    if maps is None:
        maps = cal.plate_maps() if cal is not None else pixel_maps(src.size)
    bar = tqdm(total=src.count, desc=f"track {Path(video).name}", unit="frame", leave=False,
               disable=None if progress else True)
    try:
        res = track_frames(src, maps, times=times, roi=roi, progress=bar.update, shape=shape, polarity=polarity)
    except LookupError as e:
        raise ShoerigInputError(f"{video}: {e}") from None
    finally:
        bar.close()
    if times is None:
        res.time = np.full(len(res.frame), np.nan)
    elif len(times) != len(res.frame):
        raise ShoerigInputError(f"{video}: decoded {len(res.frame)} frames but expected {len(times)}")
    return res
