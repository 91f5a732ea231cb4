"""All file I/O: TOML/JSON/CSV writing, video and image writing, atomic output.

Physics and vision functions never open files; they take and return arrays.
Everything written goes through :func:`atomic_path` or :func:`atomic_dir`, so
an interrupted run never leaves a half-written file that a later run would
trust.
"""

from __future__ import annotations

import functools

import contextlib
import json
import math
import os
import re
import shutil
import struct
import tempfile
from pathlib import Path

import cv2
import numpy as np

from .errors import ShoerigInputError

__all__ = ["atomic_path", "atomic_dir", "write_json", "read_json", "dumps_toml", "write_toml",
           "MjpgAviWriter", "VideoSink", "write_image", "write_timestamps", "to_jsonable",
           "write_track_csv", "read_timestamps", "imread_gray", "read_image_gray", "FrameSource"]


def _umask() -> int:
    old = os.umask(0)
    os.umask(old)
    return old


def _publish(tmp):
    """Give a temporary file or folder the permissions a normal one would have."""
    mode = 0o777 if Path(tmp).is_dir() else 0o666
    os.chmod(tmp, mode & ~_umask())


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; rename it into place on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        _publish(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.remove(tmp)
        raise


@contextlib.contextmanager
def atomic_dir(path, *, overwrite: bool = False):
    """Yield a temporary folder beside ``path``; move its entries into place on success.

    Parameters
    ----------
    path : str or Path
        The folder to produce.
    overwrite : bool
        Allow an existing non-empty folder: each top-level entry written
        replaces the entry of the same name (each one atomically); other
        entries are left alone. Without it such a folder is an input error and
        nothing is touched.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ShoerigInputError(f"{path}: exists and is not a folder")
    if path.exists() and any(path.iterdir()) and not overwrite:
        raise ShoerigInputError(f"{path}: exists and is not empty (use --force to replace its campaign)")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent))
    try:
        yield tmp
        _publish(tmp)
        if not path.exists():
            os.replace(tmp, path)
            return
        # the files first, folders after, a campaign.toml last: a reader that
        # finds the new campaign.toml finds everything it names
        entries = sorted(tmp.iterdir(), key=lambda p: (p.name == "campaign.toml", p.is_file()))
        for entry in entries:
            dest = path / entry.name
            if dest.exists():
                old = path / f".{entry.name}.old-{os.getpid()}"
                os.replace(dest, old)
                os.replace(entry, dest)
                if old.is_dir():
                    shutil.rmtree(old, ignore_errors=True)
                else:
                    old.unlink()
            else:
                os.replace(entry, dest)
        tmp.rmdir()
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def to_jsonable(o):
    """Plain JSON types for dicts, lists, NumPy values and paths (NaN and inf become None)."""
    if isinstance(o, dict):
        return {str(k): to_jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [to_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return to_jsonable(o.tolist())
    if isinstance(o, (np.floating, float)):
        f = float(o)
        return f if math.isfinite(f) else None
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.bool_,)):
        return bool(o)
    if isinstance(o, Path):
        return str(o)
    return o


def write_json(path, data):
    """Write JSON atomically (NaN and inf become null)."""
    with atomic_path(path) as tmp:
        with open(tmp, "w") as fh:
            json.dump(to_jsonable(data), fh, indent=1)
            fh.write("\n")


def read_json(path):
    """Read a JSON file; a missing or malformed one is an input error naming it."""
    try:
        with open(path) as fh:
            return json.load(fh)
    except FileNotFoundError:
        raise ShoerigInputError(f"{path}: file not found") from None
    except json.JSONDecodeError as e:
        raise ShoerigInputError(f"{path}: not valid JSON: {e}") from None


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(round(v, 10))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dumps_toml(data: dict, comments: dict | None = None) -> str:
    """TOML text for a dict of tables and arrays of tables (what campaigns need).

    ``comments`` maps a table name to a comment line written above it.
    """
    comments = comments or {}
    lines = []
    for name, table in data.items():
        if isinstance(table, list):
            for item in table:
                lines.append(f"[[{name}]]")
                lines += [f"{k} = {_toml_value(v)}" for k, v in item.items()]
                lines.append("")
        else:
            if name in comments:
                lines.append(f"# {comments[name]}")
            lines.append(f"[{name}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in table.items()]
            lines.append("")
    return "\n".join(lines)


def write_toml(path, data: dict, comments: dict | None = None):
    """Write TOML atomically (see :func:`dumps_toml`)."""
    with atomic_path(path) as tmp:
        Path(tmp).write_text(dumps_toml(data, comments))


def write_image(path, img):
    """Write an 8-bit image (PNG) atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ok, buf = cv2.imencode(path.suffix or ".png", img)
    if not ok:
        raise OSError(f"{path}: could not encode image")
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(buf.tobytes())


class MjpgAviWriter:
    """Minimal streaming writer of Motion-JPEG in an AVI (RIFF) container.

    OpenCV's writers either ignore the JPEG quality (FFmpeg backend) or
    corrupt single-channel frames (built-in MJPEG backend); this writes each
    frame as a JPEG from ``cv2.imencode`` at the requested quality into a
    standard AVI 1.0 file with an ``idx1`` index, which OpenCV, FFmpeg and
    common players read. Frame count and sizes are patched in at ``close``.

    Parameters
    ----------
    path : str or Path
    fps : float
        Frame rate [1/s] (stored as a rational with denominator 1000).
    size : tuple of int
        ``(width, height)`` [px].
    quality : int
        JPEG quality [0–100].
    """

    def __init__(self, path, fps: float, size, quality: int = 85):
        self.f = open(path, "wb")
        self.w, self.h = int(size[0]), int(size[1])
        self.fps = float(fps)
        self.quality = int(quality)
        self.index = []
        self.max_chunk = 0
        f = self.f
        f.write(b"RIFF\0\0\0\0AVI ")
        f.write(b"LIST" + struct.pack("<I", 4 + 8 + 56 + 8 + 4 + 8 + 56 + 8 + 40) + b"hdrl")
        self._avih_pos = f.tell()
        f.write(b"avih" + struct.pack("<I", 56) + bytes(56))
        f.write(b"LIST" + struct.pack("<I", 4 + 8 + 56 + 8 + 40) + b"strl")
        self._strh_pos = f.tell()
        f.write(b"strh" + struct.pack("<I", 56) + bytes(56))
        f.write(b"strf" + struct.pack("<I", 40))
        f.write(struct.pack("<IiiHH4sIiiII", 40, self.w, self.h, 1, 24, b"MJPG", self.w * self.h * 3,
                            0, 0, 0, 0))
        self._movi_pos = f.tell()
        f.write(b"LIST\0\0\0\0movi")
        self._write_headers()

    def _write_headers(self):
        f = self.f
        here = f.tell()
        n = len(self.index)
        us = int(round(1e6 / self.fps))
        f.seek(self._avih_pos + 8)
        f.write(struct.pack("<IIIIIIIIII16x", us, int(self.max_chunk * self.fps), 0, 0x10, n, 0, 1,
                            self.max_chunk, self.w, self.h))
        f.seek(self._strh_pos + 8)
        f.write(struct.pack("<4s4sIHHIIIIIIIIhhhh", b"vids", b"MJPG", 0, 0, 0, 0, 1000,
                            int(round(self.fps * 1000)), 0, n, self.max_chunk, 0xFFFFFFFF, 0,
                            0, 0, self.w, self.h))
        f.seek(here)

    def write(self, frame):
        """Append one 8-bit frame (grey or BGR)."""
        ok, buf = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if not ok:
            raise OSError("JPEG encoding failed")
        data = buf.tobytes()
        pos = self.f.tell()
        self.f.write(b"00dc" + struct.pack("<I", len(data)) + data + (b"\0" if len(data) % 2 else b""))
        self.index.append((pos - (self._movi_pos + 8), len(data)))
        self.max_chunk = max(self.max_chunk, len(data))

    def close(self):
        """Write the index, patch the sizes and close the file."""
        f = self.f
        movi_end = f.tell()
        f.write(b"idx1" + struct.pack("<I", 16 * len(self.index)))
        for off, size in self.index:
            f.write(b"00dc" + struct.pack("<III", 0x10, off, size))
        end = f.tell()
        f.seek(4)
        f.write(struct.pack("<I", end - 8))
        f.seek(self._movi_pos + 4)
        f.write(struct.pack("<I", movi_end - self._movi_pos - 8))
        self._write_headers()
        f.close()


class VideoSink:
    """Streams 8-bit grey frames to an MJPG AVI or to a folder of PNG frames.

    Parameters
    ----------
    path : str or Path
        ``*.avi`` for MJPG video; anything else is a folder of
        ``frame_00000.png`` files.
    fps : float
        Frame rate written in the file [1/s].
    size : tuple of int
        ``(width, height)`` [px].
    quality : int
        JPEG quality of MJPG frames [0–100].
    """

    def __init__(self, path, fps: float, size, quality: int = 85):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.size = tuple(size)
        self.n = 0
        self.is_video = self.path.suffix.lower() == ".avi"
        if self.is_video:
            fd, tmp = tempfile.mkstemp(prefix=f".{self.path.stem}.", suffix=".avi", dir=self.path.parent)
            os.close(fd)
            self.tmp = Path(tmp)
            self.w = MjpgAviWriter(self.tmp, fps, self.size, quality)
        else:
            self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.", dir=self.path.parent))

    def write(self, frame):
        """Append one frame (uint8, shape (height, width))."""
        if frame.dtype != np.uint8 or frame.shape != (self.size[1], self.size[0]):
            raise ValueError("frame must be uint8 of shape (height, width)")
        if self.is_video:
            self.w.write(frame)
        else:
            cv2.imwrite(str(self.tmp / f"frame_{self.n:05d}.png"), frame)
        self.n += 1

    def close(self):
        """Finish and move the video into place."""
        if self.is_video:
            self.w.close()
        _publish(self.tmp)
        if self.path.exists():
            if self.path.is_dir():
                shutil.rmtree(self.path)
            else:
                self.path.unlink()
        os.replace(self.tmp, self.path)

    def abort(self):
        """Drop what was written."""
        if self.is_video:
            self.w.f.close()
            with contextlib.suppress(FileNotFoundError):
                self.tmp.unlink()
        else:
            shutil.rmtree(self.tmp, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False


def write_track_csv(path, df):
    """Write a track CSV (CONTRACT §3) atomically: empty cells where the marker was not found."""
    with atomic_path(path) as tmp:
        df.to_csv(tmp, index=False, na_rep="", float_format="%.6f")


def write_timestamps(path, frames, times):
    """Write a ``frame,time_s`` CSV atomically (frame: index in the video; time [s])."""
    with atomic_path(path) as tmp:
        with open(tmp, "w") as fh:
            fh.write("frame,time_s\n")
            for f, t in zip(frames, times):
                fh.write(f"{int(f)},{float(t):.9f}\n")


# ------------------------------------------------------------------ reading
_IMAGE_EXT = {".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp", ".pgm"}


def imread_gray(path):
    """An image file's pixels as grey at its own depth (uint8 or uint16); None if unreadable.

    OpenCV's ``imread(IMREAD_GRAYSCALE | IMREAD_ANYDEPTH)``, with grey PNGs of 8
    or 16 bits read by :func:`shoerig._png.decode_png_gray` (1.8x faster, the
    same pixels).
    """
    path = Path(path)
    flags = cv2.IMREAD_GRAYSCALE | cv2.IMREAD_ANYDEPTH
    if path.suffix.lower() == ".png":
        from ._png import decode_png_gray

        try:
            data = path.read_bytes()
        except OSError:
            return None
        img = decode_png_gray(data)
        if img is not None or not data:   # (OpenCV's decoder refuses an empty buffer by raising)
            return img
        # (a PNG the fast reader leaves: OpenCV's decoder on the bytes already read)
        return cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    return cv2.imread(str(path), flags)


def read_image_gray(path, bits: int | None = None):
    """Read an image as 8-bit grey; an unreadable file is an input error naming it.

    A 16-bit image is scaled from ``bits`` significant bits (default: the
    smallest number that holds its maximum, so a 12-bit camera's 0–4095 maps
    to 0–255).
    """
    img = imread_gray(path)
    if img is None:
        raise ShoerigInputError(f"{path}: not an image OpenCV can read")
    if img.dtype == np.uint16:
        bits = bits or max(8, int(img.max()).bit_length())
        img = np.clip(np.rint(img.astype(np.float32) * (255.0 / (2**bits - 1))), 0, 255).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise ShoerigInputError(f"{path}: {img.dtype} images are not supported (8- or 16-bit grey)")
    return img


def read_timestamps(path):
    """Read a ``frame,time_s`` CSV. Returns (frames int array, times [s] array)."""
    import pandas as pd

    try:
        df = pd.read_csv(path)
    except FileNotFoundError:
        raise ShoerigInputError(f"{path}: file not found") from None
    except Exception as e:  # pandas raises many kinds on malformed text
        raise ShoerigInputError(f"{path}: not a readable CSV ({e})") from None
    missing = {"frame", "time_s"} - set(df.columns)
    if missing:
        raise ShoerigInputError(f"{path}: missing column(s) {', '.join(sorted(missing))} (need frame,time_s)")
    try:
        frames = df["frame"].to_numpy(dtype=np.int64)
        times = df["time_s"].to_numpy(dtype=float)
    except (ValueError, TypeError):
        raise ShoerigInputError(f"{path}: frame and time_s must be numbers") from None
    if np.any(np.diff(times) <= 0):
        raise ShoerigInputError(f"{path}: time_s must increase from frame to frame")
    return frames, times


def _last_good(i):
    return f"last good frame {i - 1}" if i > 0 else "no frame readable"


def frame_files(folder) -> list:
    """A folder's image frames in numeric order (``frame_9`` before ``frame_10``)."""
    return sorted((p for p in Path(folder).iterdir() if p.suffix.lower() in _IMAGE_EXT),
                  key=lambda p: [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)])


def _open_luma(path):
    """A capture of the video at ``path``, and whether it hands out MJPG packets undecoded.

    A motion-JPEG frame is a JPEG: decoded to grey directly (``cv2.imdecode`` with
    ``IMREAD_GRAYSCALE``), libjpeg reconstructs the luma plane alone, without the chroma
    upsampling and colour conversion that ``VideoCapture.read`` does and ``cvtColor`` then
    undoes: 0.88-0.95 s against 1.19-1.70 s for 240 frames of 800 x 600 here, the grey
    levels within 1 DN of the colour path's (1.8 % of the pixels differ by 1). Only where
    OpenCV's FFmpeg backend gives the raw stream (``CAP_PROP_FORMAT = -1``) and the first
    packet decodes so; every other video is decoded as before.
    """
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    if cap.isOpened():
        fourcc = int(cap.get(cv2.CAP_PROP_FOURCC)).to_bytes(4, "little").decode("latin-1").upper()
        if fourcc == "MJPG" and cap.set(cv2.CAP_PROP_FORMAT, -1):
            ok, pkt = cap.read()
            if (ok and pkt is not None and pkt.dtype == np.uint8 and pkt.size > 4
                    and cv2.imdecode(pkt.reshape(-1), cv2.IMREAD_GRAYSCALE) is not None):
                cap.release()
                cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
                cap.set(cv2.CAP_PROP_FORMAT, -1)
                return cap, True
        cap.release()
    return cv2.VideoCapture(str(path)), False


class FrameSource:
    """Frames of a video file or of a folder of numbered images, as 8-bit grey.

    Frames are decoded in a background thread into a small bounded queue, so
    decoding overlaps the caller's work and memory does not grow with the
    video's length.

    Parameters
    ----------
    path : str or Path
        A video OpenCV reads (AVI/MJPG, MP4/H.264 where this OpenCV build
        decodes it, ...) or a folder of PNG/TIFF/JPEG frames, 8- or 16-bit,
        sorted by name with numbers in numeric order. Colour is converted to
        grey (OpenCV's luma weights). A file that cannot be read, or a video
        that decodes fewer frames than its container says (truncated), is a
        :class:`ShoerigInputError` naming the file and the last good frame.
    prefetch : int, optional
        Frames decoded ahead [-]. Default: as many as fit in 64 MiB of grey
        frames (at least 16), so that decoding runs on while the caller
        searches the first frame for its marker.
    keep_depth : bool
        Yield 16-bit frames as they are (uint16) instead of scaling them to
        8 bits, so that sub-LSB motion is not lost.

    Attributes
    ----------
    fps : float or None
        Frame rate from the file [1/s]; None for a folder of images.
    count : int or None
        Number of frames if the container says.
    size : tuple of int
        ``(width, height)`` [px].
    """

    def __init__(self, path, prefetch: int | None = None, keep_depth: bool = False):
        self.path = Path(path)
        self.keep_depth = keep_depth
        if not self.path.exists():
            raise ShoerigInputError(f"{self.path}: video not found")
        if self.path.is_dir():
            # numbered frames in numeric order (frame_9 before frame_10)
            self.files = frame_files(self.path)
            if not self.files:
                raise ShoerigInputError(f"{self.path}: folder holds no image frames")
            raw = imread_gray(self.files[0])
            # one scale for the whole video: the bit depth the first frame needs
            self.bits = max(8, int(raw.max()).bit_length()) if raw is not None and raw.dtype == np.uint16 else None
            first = read_image_gray(self.files[0], self.bits)
            self.fps = None
            self.count = len(self.files)
            self.size = (first.shape[1], first.shape[0])
        else:
            self.files = None
            cap = cv2.VideoCapture(str(self.path))
            ok, frame = cap.read() if cap.isOpened() else (False, None)
            if not ok:
                cap.release()
                raise ShoerigInputError(f"{self.path}: not a video OpenCV can read")
            fps = cap.get(cv2.CAP_PROP_FPS)
            self.fps = float(fps) if fps and fps > 0 else None
            n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
            self.count = n if n > 0 else None
            self.size = (frame.shape[1], frame.shape[0])
            cap.release()
        if prefetch is None:
            prefetch = max(16, (64 << 20) // max(1, self.size[0] * self.size[1] * (2 if self.keep_depth else 1)))
        self.prefetch = int(prefetch)

    def _decode(self):
        if self.files is not None:
            for i, p in enumerate(self.files):
                if self.keep_depth and self.bits is not None:
                    img = imread_gray(p)
                    if img is None:
                        raise ShoerigInputError(f"{p}: not an image OpenCV can read ({_last_good(i)})")
                else:
                    try:
                        img = read_image_gray(p, self.bits)
                    except ShoerigInputError as e:
                        raise ShoerigInputError(f"{e} ({_last_good(i)})") from None
                if (img.shape[1], img.shape[0]) != self.size:
                    raise ShoerigInputError(f"{p}: {img.shape[1]}x{img.shape[0]} px, but the frames before it are "
                                            f"{self.size[0]}x{self.size[1]} ({_last_good(i)})")
                yield img
            return
        cap, luma = _open_luma(self.path)
        n = 0
        try:
            while True:
                ok, frame = cap.read()
                if not ok:
                    break
                if luma:
                    frame = cv2.imdecode(frame.reshape(-1), cv2.IMREAD_GRAYSCALE)
                    if frame is None:
                        break   # (an undecodable packet ends the video, as a failed read does)
                n += 1
                yield frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        finally:
            cap.release()
        # the container's count is exact for AVI and MP4 indexes; one frame of
        # slack for writers that count a trailing empty frame
        if self.count is not None and n < self.count - 1:
            raise ShoerigInputError(f"{self.path}: truncated or unreadable: the file says {self.count} frames "
                                    f"but only {n} decode ({_last_good(n)})")

    def __iter__(self):
        import queue
        import threading

        q: queue.Queue = queue.Queue(maxsize=self.prefetch)
        stop = threading.Event()
        done = object()

        def worker():
            try:
                for f in self._decode():
                    while not stop.is_set():
                        try:
                            q.put(f, timeout=0.1)
                            break
                        except queue.Full:
                            continue
                    if stop.is_set():
                        return
                q.put(done)
            except BaseException as e:  # hand the error to the consumer
                q.put(e)

        th = threading.Thread(target=worker, daemon=True)
        th.start()
        try:
            while True:
                item = q.get()
                if item is done:
                    return
                if isinstance(item, BaseException):
                    raise item
                yield item
        finally:
            stop.set()
            th.join(timeout=5)


# ------------------------------------------------------------ outputs of the steps
def output_dir(path) -> Path:
    """An output folder, created if needed; an unusable path is an input error naming it.

    Raises :class:`~shoerig.errors.ShoerigInputError` (exit 2) when the path
    exists and is not a folder, or the folder cannot be created.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ShoerigInputError(f"{p}: exists and is not a folder: choose another --out")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ShoerigInputError(f"{p}: cannot create the output folder: {e.strerror}") from None
    if not os.access(p, os.W_OK):
        raise ShoerigInputError(f"{p}: the output folder is not writable")
    return p


def output_file(path) -> Path:
    """An output file's path, its folder created; a folder or an unwritable place is an input error."""
    p = Path(path)
    if p.is_dir():
        raise ShoerigInputError(f"{p}: is a folder: --out names the file to write")
    output_dir(p.parent if str(p.parent) else ".")
    return p


def write_identification(out, ident) -> Path:
    """Write an :class:`~shoerig.results.Identification` into ``out``: ``tracks/*.csv``, ``camera.json``,
    and ``identification.json`` last (a folder with it is complete). Returns the JSON's path."""
    out = output_dir(out)
    stale = out / "identification.json"
    if stale.exists():
        stale.unlink()  # the old result must not sit beside new tracks
    with atomic_dir(out / "tracks", overwrite=True) as tmp:
        for stem, df in ident.tracks.items():
            write_track_csv(tmp / f"{stem}.csv", df)
    if ident.camera:  # a campaign of track CSVs has no camera
        write_json(out / "camera.json", ident.camera)
    write_json(out / "identification.json", ident.to_json())
    return out / "identification.json"


def read_identification(path):
    """An :class:`~shoerig.results.Identification` from ``identification.json`` (a file or its folder).

    ``camera.json`` and ``tracks/*.csv`` beside it are read when present,
    and a virtual campaign's truth when its provenance names a file that exists.
    """
    import pandas as pd

    from .results import Identification

    p = Path(path)
    folder, file = (p, p / "identification.json") if p.is_dir() else (p.parent, p)
    data = read_json(file)
    if not isinstance(data, dict) or "static" not in data:
        raise ShoerigInputError(f"{file}: not an identification.json (no 'static' section)")
    cam = read_json(folder / "camera.json") if (folder / "camera.json").is_file() else {}
    tracks = {}
    if (folder / "tracks").is_dir():
        tracks = {q.stem: pd.read_csv(q) for q in sorted((folder / "tracks").glob("*.csv"))}
    truth = None
    tfile = ((data.get("provenance") or {}).get("generator") or {}).get("truth")
    if tfile and Path(tfile).is_file():
        truth = read_json(tfile)
    return Identification.from_json(data, camera=cam, tracks=tracks, truth=truth)


def write_simulation(out, sim) -> Path:
    """Write a :class:`~shoerig.results.Simulation` (CONTRACT §3): ``runs/<speed>.csv`` and
    ``sweep.csv`` first, each atomically, ``simulation.json`` (which names the verdict) last."""
    import pandas as pd

    out = output_dir(out)
    stale = out / "simulation.json"
    if stale.exists():
        stale.unlink()  # the old verdict must not sit beside new runs
    with atomic_dir(out / "runs", overwrite=True) as tmp:
        for speed, table in sim.runs.items():
            pd.DataFrame(table).to_csv(tmp / f"{speed:g}.csv", index=False, float_format="%.9g")
    with atomic_path(out / "sweep.csv") as tmp:
        sim.sweep.to_csv(tmp, index=False, float_format="%.9g")
    write_json(out / "simulation.json", sim.to_json())
    return out / "simulation.json"


def read_simulation(folder, label: str = ""):
    """A :class:`~shoerig.results.Simulation` from a folder written by :func:`write_simulation`."""
    import pandas as pd

    from .results import Simulation

    folder = Path(folder)
    data = read_json(folder / "simulation.json")
    sweep = pd.read_csv(folder / "sweep.csv")
    runs = {}
    if (folder / "runs").is_dir():
        for q in (folder / "runs").glob("*.csv"):
            try:
                runs[float(q.stem)] = pd.read_csv(q)
            except ValueError:
                continue
    return Simulation.from_json(data, sweep, runs, label)


def write_text(path, text: str) -> Path:
    """Write a text file (a report) atomically."""
    with atomic_path(path) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
    return Path(path)


def read_first_frame(video):
    """The first frame of a video or frame folder as 8-bit grey, or None if it cannot be read.

    The last 32 read are kept (keyed by the file's resolved path, inode, size and times): a campaign
    reads each record's first frame for the marker choice and again for its scenery. The array
    returned is read-only."""
    p = Path(video)
    f = p
    if p.is_dir():
        files = frame_files(p)
        if not files:
            return None
        f = Path(files[0])
    try:
        st = f.stat()
        p, f = p.resolve(), f.resolve()
    except OSError:
        return None
    return _first_frame(str(p), str(f), st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)


@functools.lru_cache(maxsize=32)   # (a campaign's records; 32 frames of 2048 x 2048 px are 134 MB)
def _first_frame(video, first, inode, size, mtime_ns, ctime_ns):
    img = _read_first_frame(Path(video), Path(first))
    if img is not None:
        img.setflags(write=False)
    return img


def _read_first_frame(p, first):
    if p.is_dir():
        img = read_image_gray(first)
        return (img / 256).astype(np.uint8) if img.dtype == np.uint16 else img
    cap = cv2.VideoCapture(str(p))
    ok, frame = cap.read()
    cap.release()
    if not ok:
        return None
    return cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame


def append_line(path, line: str):
    """Append one line to a text file (a log)."""
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(line + "\n")


def read_json_if_valid(path):
    """A JSON file's content, or None when it is missing or malformed (a cache record)."""
    try:
        with open(path) as fh:
            return json.load(fh)
    except (OSError, ValueError):
        return None


def file_digest(path) -> str:
    """SHA-256 of a file's bytes (hex)."""
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def file_signatures(files, root) -> list:
    """(path relative to root, size [B], modification time [ns]) of each file, and of each file in a folder."""
    out = []
    for f in files:
        p = Path(f)
        for q in (sorted(p.iterdir()) if p.is_dir() else [p]):
            st = q.stat()
            out.append((os.path.relpath(q, root), st.st_size, st.st_mtime_ns))
    return out


def read_toml(path, error=ShoerigInputError) -> dict:
    """A TOML file's content; unreadable or malformed → ``error`` naming the file."""
    import tomllib

    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as e:
        raise error(f"{path}: not valid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise error(f"{path}: not valid TOML: {e}") from None
    except OSError as e:
        raise error(f"{path}: cannot read: {e.strerror}") from None


def read_csv(path, what: str = "CSV"):
    """A CSV file as a DataFrame; unreadable or malformed → an input error naming the file."""
    import pandas as pd

    try:
        return pd.read_csv(path)
    except (OSError, ValueError) as e:
        raise ShoerigInputError(f"{path}: cannot read the {what}: {e}") from None
