"""The fast grey-PNG reader gives OpenCV's pixels, and leaves every other file to OpenCV.

The files are written here by an independent encoder (each row filtered by a
chosen PNG filter type, spec §9.2) and by OpenCV itself; the reference is
``cv2.imread``.
"""

import struct
import zlib

import cv2
import numpy as np
import pytest

from shoerig._png import decode_png_gray
from shoerig.errors import ShoerigInputError
from shoerig.io import imread_gray, read_image_gray


def _chunk(kind, body):
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def _paeth(a, b, c):
    p = a + b - c
    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
    return np.where((pa <= pb) & (pa <= pc), a, np.where(pb <= pc, b, c))


def _encode(img, filters, *, extra=(), interlace=0, colour=0):
    """PNG bytes of a grey uint8/uint16 image, row r filtered by ``filters[r % len(filters)]``."""
    depth = 16 if img.dtype == np.uint16 else 8
    rows = img.astype(">u2").view(np.uint8) if depth == 16 else img
    rows = rows.reshape(img.shape[0], -1).astype(np.int64)
    bpp = depth // 8
    out = []
    prev = np.zeros(rows.shape[1], np.int64)
    for r, row in enumerate(rows):
        f = filters[r % len(filters)]
        left = np.concatenate([np.zeros(bpp, np.int64), row[:-bpp]])
        upleft = np.concatenate([np.zeros(bpp, np.int64), prev[:-bpp]])
        pred = {0: 0, 1: left, 2: prev, 3: (left + prev) // 2, 4: _paeth(left, prev, upleft), 5: 0}[f]  # (5: invalid)
        out.append(bytes([f]) + ((row - pred) % 256).astype(np.uint8).tobytes())
        prev = row
    h, w = img.shape
    ihdr = struct.pack(">IIBBBBB", w, h, depth, colour, 0, 0, interlace)
    z = zlib.compress(b"".join(out), 6)
    # the stream split over several IDAT chunks, as encoders do
    idats = b"".join(_chunk(b"IDAT", z[i:i + 1000]) for i in range(0, len(z), 1000))
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + b"".join(_chunk(k, v) for k, v in extra)
            + idats + _chunk(b"IEND", b""))


def _opencv(data):
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE | cv2.IMREAD_ANYDEPTH)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
@pytest.mark.parametrize("filters", [[0], [1], [2], [3], [4], [4, 3, 2, 1, 0]])
def test_every_filter_type_gives_opencvs_pixels(dtype, filters):
    rng = np.random.default_rng(3)
    hi = 255 if dtype == np.uint8 else 65535
    # an odd width, a smooth ramp (small residuals) plus noise that wraps the byte arithmetic
    img = np.clip(np.add.outer(np.arange(37) * 5, np.arange(53) * 3) * (hi / 400)
                  + rng.integers(0, hi // 4, (37, 53)), 0, hi).astype(dtype)
    data = _encode(img, filters)
    got = decode_png_gray(data)
    assert got is not None and got.dtype == dtype
    assert np.array_equal(got, img)
    assert np.array_equal(got, _opencv(data))


def test_opencvs_own_pngs_read_the_same(tmp_path):
    rng = np.random.default_rng(4)
    for i, img in enumerate([rng.integers(0, 256, (60, 81)).astype(np.uint8),
                             np.tile(np.arange(81, dtype=np.uint8), (60, 1)),
                             rng.integers(0, 4096, (60, 81)).astype(np.uint16)]):
        for level in (0, 1, 9):
            p = tmp_path / f"f{i}_{level}.png"
            cv2.imwrite(str(p), img, [cv2.IMWRITE_PNG_COMPRESSION, level])
            got = imread_gray(p)
            assert np.array_equal(got, cv2.imread(str(p), cv2.IMREAD_GRAYSCALE | cv2.IMREAD_ANYDEPTH))
            assert decode_png_gray(p.read_bytes()) is not None   # (read by the fast path)


def test_ancillary_chunks_do_not_change_the_pixels():
    img = np.random.default_rng(5).integers(0, 256, (20, 30)).astype(np.uint8)
    # gamma and significant bits: OpenCV applies neither
    data = _encode(img, [1], extra=[(b"gAMA", struct.pack(">I", 45455)), (b"sBIT", b"\x05"),
                                    (b"tEXt", b"Software\x00test")])
    assert np.array_equal(decode_png_gray(data), _opencv(data))


def test_what_the_fast_path_does_not_read_goes_to_opencv(tmp_path):
    img = np.random.default_rng(6).integers(0, 256, (20, 30)).astype(np.uint8)
    good = _encode(img, [1])
    colour = np.dstack([img, img // 2, 255 - img])
    p = tmp_path / "c.png"
    cv2.imwrite(str(p), colour)
    assert decode_png_gray(p.read_bytes()) is None                      # colour
    assert np.array_equal(imread_gray(p), cv2.imread(str(p), cv2.IMREAD_GRAYSCALE))   # OpenCV's luma
    assert decode_png_gray(_encode(img, [1], interlace=1)) is None      # Adam7 (the bytes are not)
    assert decode_png_gray(_encode(img, [1], extra=[(b"tRNS", b"\x00\x07")])) is None
    assert decode_png_gray(good[:-30]) is None                          # truncated: no IEND
    bad_crc = bytearray(good)
    bad_crc[19] ^= 2                    # IHDR's width 30 -> 28, its CRC kept (the data would still do)
    assert decode_png_gray(bytes(bad_crc)) is None
    bad_idat = bytearray(good)
    bad_idat[33 + 20] ^= 0x10                                            # a byte of the first IDAT's data
    assert decode_png_gray(bytes(bad_idat)) is None                      # (its CRC: libpng refuses it)
    head, rest = good[:33], good[33:]                                    # signature + IHDR | IDATs, IEND
    assert decode_png_gray(head + _chunk(b"ABCD", b"x") + rest) is None  # an unknown critical chunk
    assert decode_png_gray(head + _chunk(b"eXIf", b"MM\x00*") + rest) is None   # an orientation OpenCV applies
    split = _encode(np.random.default_rng(9).integers(0, 256, (60, 60)).astype(np.uint8), [1])  # 4 IDATs
    i = split.index(b"IDAT") - 4
    j = split.index(b"IDAT", i + 8) - 4
    assert decode_png_gray(split) is not None
    assert decode_png_gray(split[:j] + _chunk(b"tEXt", b"a\x00b") + split[j:]) is None  # data split by a chunk
    assert _opencv(split[:j] + _chunk(b"tEXt", b"a\x00b") + split[j:]) is None          # (OpenCV refuses it too)
    assert decode_png_gray(_encode(img, [1, 5])) is None               # filter type 5 does not exist
    assert decode_png_gray(b"GIF89a" + good[6:]) is None


def test_a_broken_png_is_still_an_input_error_naming_it(tmp_path):
    img = np.random.default_rng(7).integers(0, 256, (20, 30)).astype(np.uint8)
    p = tmp_path / "frame_00003.png"
    p.write_bytes(_encode(img, [1])[:-40])
    with pytest.raises(ShoerigInputError, match="frame_00003.png"):
        read_image_gray(p)
    p.write_bytes(b"")                          # (an empty file: OpenCV's decoder would raise on it)
    with pytest.raises(ShoerigInputError, match="frame_00003.png"):
        read_image_gray(p)


def test_a_stream_longer_than_the_image_is_inflated_only_as_far_as_it():
    img = np.random.default_rng(8).integers(0, 256, (20, 30)).astype(np.uint8)
    rows = b"".join(b"\x00" + r.tobytes() for r in img)
    z = zlib.compress(rows + b"\x00" * 10_000_000, 9)                   # 10 MB more than the 620 bytes
    data = (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", struct.pack(">IIBBBBB", 30, 20, 8, 0, 0, 0, 0))
            + _chunk(b"IDAT", z) + _chunk(b"IEND", b""))
    got = decode_png_gray(data)
    assert np.array_equal(got, img) and np.array_equal(got, _opencv(data))
