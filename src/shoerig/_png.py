"""A fast reader for the PNG frames cameras write: grey, 8 or 16 bits, not interlaced.

A campaign's folders of PNG frames are most of its decoding time: OpenCV's
``imread`` takes 3.9 ms for an 800×600 frame of camera noise, of which the
inflate is 2.2 ms through zlib. Here the inflate is Intel ISA-L's
(:mod:`isal.isal_zlib`, 1.2 ms on the same data; zlib where it is not
installed) and the rows are unfiltered by a compiled loop (PNG spec §9,
filter types 0-4).

Only the simple case is read here: a well-formed file, colour type 0
(grey), bit depth 8 or 16, no interlace, no ``tRNS``, ``PLTE`` or ``eXIf``
(an orientation OpenCV applies), no unknown critical chunk, every critical
chunk's CRC right, the image data in one run of ``IDAT`` chunks. Anything
else, and any file that does not parse, returns None and the caller reads it with OpenCV as
before, so its results and its errors are OpenCV's. The pixel values are
those OpenCV gives (it applies no gamma, nor ``sBIT``).
"""

from __future__ import annotations

import struct
import zlib

import numpy as np
from numba import njit

try:    # ISA-L's inflate: 1.9x zlib's on camera frames
    from isal.isal_zlib import decompressobj as _decompressobj
    from isal.isal_zlib import error as _InflateError
except ImportError:  # pragma: no cover - isal is a dependency; zlib is the fallback
    from zlib import decompressobj as _decompressobj
    from zlib import error as _InflateError

__all__ = ["decode_png_gray"]

_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@njit(cache=True, nogil=True)
def _unfilter(raw, h, stride, bpp, out):
    """Undo the rows' PNG filters (spec §9.2) into ``out`` (h * stride,) uint8.

    ``raw`` is the inflated stream: each row a filter-type byte then
    ``stride`` bytes; ``bpp`` bytes per pixel. Returns -1, or the first row
    whose filter type is not 0-4. (The left neighbour is carried in a
    register, byte by byte of a pixel: the loops are the filters' own chains.)
    """
    for r in range(h):
        f = raw[r * (stride + 1)]
        s = r * (stride + 1) + 1
        o = r * stride
        p = o - stride          # the row above (not read in row 0)
        if f == 0 or (f == 2 and r == 0):        # None; Up with no row above
            for i in range(stride):
                out[o + i] = raw[s + i]
        elif f == 1 or (f == 4 and r == 0):      # Sub; Paeth with no row above is Sub
            for k in range(bpp):                 # each byte of a pixel is its own running sum
                acc = np.int32(0)
                for i in range(k, stride, bpp):
                    acc = (acc + np.int32(raw[s + i])) & 255
                    out[o + i] = acc
        elif f == 2:                             # Up
            for i in range(stride):
                out[o + i] = (np.int32(raw[s + i]) + np.int32(out[p + i])) & 255
        elif f == 3:                             # Average
            for k in range(bpp):
                a = np.int32(0)
                for i in range(k, stride, bpp):
                    b = np.int32(out[p + i]) if r > 0 else np.int32(0)
                    a = (np.int32(raw[s + i]) + ((a + b) >> 1)) & 255
                    out[o + i] = a
        elif f == 4:                             # Paeth
            for k in range(bpp):
                a = np.int32(0)                  # (left and upper-left are 0 at the row's start)
                c = np.int32(0)
                for i in range(k, stride, bpp):
                    b = np.int32(out[p + i])
                    pa = abs(b - c)
                    pb = abs(a - c)
                    pc = abs(a + b - 2 * c)
                    if pa <= pb and pa <= pc:
                        pr = a
                    elif pb <= pc:
                        pr = b
                    else:
                        pr = c
                    a = (np.int32(raw[s + i]) + pr) & 255
                    out[o + i] = a
                    c = b
        else:
            return r
    return -1


def decode_png_gray(data: bytes):
    """The pixels of a grey PNG file's bytes, or None where this reader does not apply.

    Parameters
    ----------
    data : bytes
        The whole file.

    Returns
    -------
    ndarray (H, W) uint8 or uint16, or None
        None for anything but the simple case of the module docstring (the
        caller then reads the file with OpenCV). (The stream is inflated only
        as far as the image: its checksum is not reached, the chunks' CRCs
        stand for it.)
    """
    if data[:8] != _SIGNATURE:
        return None
    pos, n = 8, len(data)
    hdr = None
    idat = []
    ended = after_idat = False
    while pos + 12 <= n:
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        end = pos + 12 + length
        if end > n:
            return None
        body = data[pos + 8:pos + 8 + length]
        if kind in (b"IHDR", b"IDAT") and zlib.crc32(data[pos + 4:pos + 8 + length]) != \
                struct.unpack(">I", data[pos + 8 + length:end])[0]:
            return None       # (a critical chunk's CRC error is fatal to libpng)
        if hdr is None:
            if kind != b"IHDR" or length != 13:
                return None
            hdr = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            if after_idat:
                return None   # (image data split by another chunk: libpng refuses it)
            idat.append(body)
        elif kind == b"IEND":
            ended = True
            break
        elif kind in (b"tRNS", b"PLTE", b"eXIf", b"IHDR") or not (kind[0] & 0x20):
            # transparency, a palette, an EXIF orientation OpenCV applies, a second header, an
            # unknown critical chunk (upper-case first letter): OpenCV's to read or refuse
            return None
        else:
            after_idat = after_idat or bool(idat)
        pos = end
    if hdr is None or not ended or not idat:
        return None
    w, h, depth, colour, method, filt, interlace = hdr
    if colour != 0 or depth not in (8, 16) or method != 0 or filt != 0 or interlace != 0 or w == 0 or h == 0:
        return None
    bpp = depth // 8
    stride = w * bpp
    size = h * (stride + 1)
    try:
        # (no more than the image holds: a stream that inflates beyond it is not inflated further)
        raw = _decompressobj().decompress(b"".join(idat), size)
    except _InflateError:
        return None
    if len(raw) < size:
        return None
    out = np.empty(h * stride, np.uint8)
    if _unfilter(np.frombuffer(raw, np.uint8), h, stride, bpp, out) != -1:
        return None
    if depth == 8:
        return out.reshape(h, w)
    return out.view(">u2").astype(np.uint16).reshape(h, w)
