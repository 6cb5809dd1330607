"""Decompressing voxel data in a stream, never past the size the header claims.

A few megabytes of gzip can claim gigabytes of zeros; reading the whole stream first and
checking its size after costs that memory before any error. :func:`inflate_exact` decodes in
pieces, stops at what the header needs plus one byte (to tell a stream that holds more), and
checks that the stream ends there with an intact checksum.
"""

from __future__ import annotations

import bz2
import zlib
from typing import BinaryIO

from voxray._errors import ReadError

__all__ = ["inflate_exact", "ENCODINGS"]

#: Compressed encodings by the names headers use, and how each stream is opened.
ENCODINGS = {
    "gzip": "gzip", "gz": "gzip",
    "zlib": "zlib",
    "bzip2": "bzip2", "bz2": "bzip2",
}

_PIECE = 1 << 20


def _decompressor(kind: str):
    if kind == "gzip":
        return zlib.decompressobj(zlib.MAX_WBITS | 16)
    if kind == "zlib":
        return zlib.decompressobj(zlib.MAX_WBITS | 32)  # zlib or gzip header, detected
    return bz2.BZ2Decompressor()


def inflate_exact(f: BinaryIO, kind: str, need: int, name: str, skip: int = 0) -> bytearray:
    """Exactly ``need`` bytes decompressed from ``f`` (after dropping ``skip`` decompressed
    bytes), or a ReadError naming ``name`` when the stream is damaged, ends short, or holds more.

    Parameters
    ----------
    f : binary file
        Positioned at the compressed stream.
    kind : {"gzip", "zlib", "bzip2"}
        The stream's format.
    need : int
        Bytes the header claims.
    name : str
        The file, for messages.
    skip : int
        Decompressed bytes before the voxels (NRRD's byte skip).

    Examples
    --------
    >>> import gzip, io
    >>> from voxray.io.compressed import inflate_exact
    >>> bytes(inflate_exact(io.BytesIO(gzip.compress(b"abcd")), "gzip", 4, "x.gz"))
    b'abcd'
    >>> inflate_exact(io.BytesIO(gzip.compress(bytes(10**6))), "gzip", 8, "bomb.gz")
    Traceback (most recent call last):
    ...
    voxray._errors.ReadError: cannot read 'bomb.gz': the compressed data holds more than the 8 bytes the header claims
    """
    d = _decompressor(kind)
    want = skip + need
    out = bytearray()
    bz = kind == "bzip2"
    carry = b""  # input past the end of one member: the next member's start
    try:
        while True:
            if d.eof:
                # Concatenated members (gzip and bzip2 allow them; block-gzip writers make
                # many) go on where the last one ended.
                carry = d.unused_data + carry
                if not carry:
                    carry = f.read(_PIECE)
                if not carry or kind == "zlib":
                    break
                d = _decompressor(kind)
            # zlib hands back the input it did not consume; bz2 keeps it inside.
            if carry:
                chunk, carry = carry, b""
            elif bz:
                chunk = f.read(_PIECE) if d.needs_input else b""
                if not chunk and d.needs_input:
                    break
            else:
                chunk = d.unconsumed_tail or f.read(_PIECE)
                if not chunk:
                    break
            # At most one byte beyond what is wanted: enough to tell excess, never a bomb.
            out += d.decompress(chunk, max_length=want + 1 - len(out)) if bz else d.decompress(chunk, want + 1 - len(out))
            if len(out) > want:
                raise ReadError(f"cannot read {name!r}: the compressed data holds more than the {need} bytes "
                                f"the header claims")
    except (zlib.error, OSError, EOFError, ValueError) as e:
        raise ReadError(f"cannot read {name!r}: the compressed data is damaged ({e})") from None
    if not d.eof:
        raise ReadError(f"cannot read {name!r}: the compressed data ends early ({max(0, len(out) - skip)} of "
                        f"{need} bytes)")
    if len(out) < want:
        raise ReadError(f"cannot read {name!r}: the compressed data holds {max(0, len(out) - skip)} bytes, the "
                        f"header claims {need}")
    del out[:skip]
    return out
