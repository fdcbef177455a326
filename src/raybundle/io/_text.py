"""Shared pieces of the readers: reading a file's bytes, text or lines with a clear error, bounded decompression,
and telling numbers apart."""

from __future__ import annotations

import os

from raybundle.errors import InputError, MissingInputError


def read_bytes(path: str | os.PathLike) -> bytes:
    """The bytes of a file; MissingInputError when it is absent, InputError naming it when it cannot be read (a
    folder, no permission)."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            return fh.read()
    except FileNotFoundError:
        raise MissingInputError(path) from None
    except IsADirectoryError:
        raise InputError(path, "is a folder, expected a file") from None
    except OSError as exc:
        raise InputError(path, f"cannot read: {exc.strerror or exc}") from None


def read_text(path: str | os.PathLike) -> str:
    """The text of a UTF-8 file; errors as ``read_bytes``, and InputError when it is not UTF-8."""
    try:
        return read_bytes(path).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(os.fspath(path), f"cannot read as text: {exc}") from None


def read_lines(path: str | os.PathLike) -> list[str]:
    """The lines of a UTF-8 text file (errors as ``read_text``)."""
    return read_text(path).splitlines()


def is_float(text: str) -> bool:
    """Whether ``float(text)`` succeeds."""
    try:
        float(text)
    except ValueError:
        return False
    return True


# Decompressed input larger than this is refused unless the caller allows more (RAYBUNDLE_MAX_DECOMPRESSED_MB).
DEFAULT_MAX_DECOMPRESSED_BYTES = 512 * 2**20
# Text such as BAL compresses about 4:1 with bz2; a file that inflates more than 12 times is refused beyond
# MIN_CEILING bytes: the tokens of 120 MB of text take about 2 GB.
MAX_COMPRESSION_RATIO, MIN_CEILING = 12, 64 * 2**20
_BZ2_MAGIC, _GZIP_MAGIC = b"BZh", b"\x1f\x8b"
_CHUNK = 1 << 20


def max_decompressed_bytes() -> int:
    """The ceiling on decompressed input: ``RAYBUNDLE_MAX_DECOMPRESSED_MB`` (MiB) or 512 MiB."""
    text = os.environ.get("RAYBUNDLE_MAX_DECOMPRESSED_MB")
    try:
        return int(float(text) * 2**20) if text else DEFAULT_MAX_DECOMPRESSED_BYTES
    except ValueError:
        return DEFAULT_MAX_DECOMPRESSED_BYTES


def compression_of(path: str, raw: bytes) -> str | None:
    """"bz2", "gzip" or None, from the first bytes (or the suffix)."""
    if raw.startswith(_BZ2_MAGIC) or path.endswith(".bz2"):
        return "bz2"
    if raw.startswith(_GZIP_MAGIC) or path.endswith(".gz"):
        return "gzip"
    return None


def decompress_bounded(path: str, raw: bytes, limit=None) -> bytes:
    """The decompressed bytes of a bz2 or gzip file's contents ``raw``, streamed so that a decompression bomb fails
    fast: InputError once the output passes ``max_decompressed_bytes()`` or ``limit(head)``, a callable that sees
    the first MiB of output and returns the most bytes the file can sensibly hold (what its header implies), or
    None when it cannot tell, or past ``MAX_COMPRESSION_RATIO`` (12) times the compressed size (at least 64 MiB).
    Concatenated streams (pbzip2, ``cat a.gz b.gz``) are read in full."""
    import bz2
    import zlib

    kind = compression_of(path, raw)
    if os.environ.get("RAYBUNDLE_MAX_DECOMPRESSED_MB"):
        ceiling = max_decompressed_bytes()  # set by the user: no ratio test
    else:
        ceiling = min(DEFAULT_MAX_DECOMPRESSED_BYTES, max(MIN_CEILING, MAX_COMPRESSION_RATIO * len(raw)))
    configured = ceiling
    chunks: list[bytes] = []
    total = 0
    data = raw
    checked, why = False, None
    try:
        while data:
            dec = bz2.BZ2Decompressor() if kind == "bz2" else zlib.decompressobj(16 + zlib.MAX_WBITS)
            while True:
                if kind == "bz2":
                    out = dec.decompress(data, max_length=_CHUNK)
                    data = b""
                    done, rest = dec.eof, dec.unused_data if dec.eof else b""
                else:
                    out = dec.decompress(data, _CHUNK)
                    data = dec.unconsumed_tail
                    done, rest = dec.eof, dec.unused_data if dec.eof else b""
                chunks.append(out)
                total += len(out)
                if not checked and limit is not None and (total >= _CHUNK or done):
                    checked = True
                    implied = limit(b"".join(chunks)[:_CHUNK])
                    if implied is not None and implied < configured:
                        ceiling = implied
                        why = f"more than the {implied} bytes its header allows"
                if total > ceiling:
                    what = why or (f"more than {ceiling / 2**20:.0f} MiB, {ceiling // max(len(raw), 1)} times its "
                                   "size (RAYBUNDLE_MAX_DECOMPRESSED_MB sets the ceiling)")
                    raise InputError(path, f"decompresses to {what}; refusing to read it (a decompression bomb?)")
                if done:
                    data = rest
                    break
                if kind == "bz2" and dec.needs_input:
                    raise InputError(path, f"truncated {kind} stream")
                if kind == "gzip" and not out and not data:
                    raise InputError(path, f"truncated {kind} stream")
    except (OSError, EOFError, ValueError, zlib.error) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(path, f"not a valid {kind} file ({exc})") from None
    return b"".join(chunks)
