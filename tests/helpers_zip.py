"""Hand-built zip archives for hostile-checkpoint tests (zipfile cannot write raw deflate).

:func:`deflate_bomb` is a small deflate stream that expands to ``size`` zero bytes: one
compressed 16 MiB block, repeated (a full flush resets the compressor, so each repeat is
byte-identical), made in well under a second whatever ``size`` is.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

CHUNK = 1 << 24


def npy_header(dtype, shape):
    """The bytes of a version-1.0 ``.npy`` header declaring ``dtype`` and ``shape``."""
    import io

    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": np.lib.format.dtype_to_descr(np.dtype(dtype)), "fortran_order": False,
              "shape": tuple(shape)})
    return buf.getvalue()


def deflate_bomb(prefix, size):
    """``(compressed, crc32, uncompressed_size)`` of ``prefix`` then ``size`` zero bytes."""
    assert size % CHUNK == 0
    comp = zlib.compressobj(9, zlib.DEFLATED, -15)
    head = comp.compress(prefix) + comp.flush(zlib.Z_FULL_FLUSH)
    block = comp.compress(bytes(CHUNK)) + comp.flush(zlib.Z_FULL_FLUSH)
    tail = comp.flush()
    zeros, crc = bytes(CHUNK), zlib.crc32(prefix)
    for _ in range(size // CHUNK):
        crc = zlib.crc32(zeros, crc)
    return head + block * (size // CHUNK) + tail, crc, len(prefix) + size


def write_zip(path, members):
    """Write ``members``: a list of ``(name, data, method, crc, uncompressed_size)``."""
    local, central, offset = [], [], 0
    for name, data, method, crc, size in members:
        raw = name.encode()
        header = struct.pack("<4s5H3I2H", b"PK\x03\x04", 20, 0, method, 0, 0, crc, len(data),
                             size, len(raw), 0) + raw
        local.append(header + data)
        central.append(struct.pack("<4s6H3I5H2I", b"PK\x01\x02", 20, 20, 0, method, 0, 0, crc,
                                   len(data), size, len(raw), 0, 0, 0, 0, 0, offset) + raw)
        offset += len(header) + len(data)
    directory = b"".join(central)
    end = struct.pack("<4s4H2IH", b"PK\x05\x06", 0, 0, len(members), len(members),
                      len(directory), offset, 0)
    with open(path, "wb") as fh:
        fh.write(b"".join(local) + directory + end)


def stored(name, data):
    """A stored (uncompressed) member for :func:`write_zip`."""
    return (name, data, 0, zlib.crc32(data), len(data))
