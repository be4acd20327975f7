"""LZF compression as used by PCL's ``binary_compressed`` PCD files (numba kernels).

The format is Marc Lehmann's liblzf: a control byte below 32 starts a run of
``ctrl + 1`` literal bytes; otherwise its top three bits hold ``length - 2`` (7 meaning
"add the next byte") and its low five bits with the next byte hold a back-reference
distance minus one. PCL reads and writes it in ``pcl/io/src/lzf.cpp``; this is an
independent implementation of the same format.
"""

from __future__ import annotations

import numba as nb
import numpy as np

_MAX_LITERAL = 32
_MAX_OFFSET = 1 << 13
_MAX_REF = (1 << 8) + (1 << 3)  # 264: longest back-reference
_HASH_BITS = 14


@nb.njit(cache=True, nogil=True)
def _decompress_kernel(src, dst):
    """Decompress ``src`` into ``dst``; return bytes written or a negative error code.

    -1: output would overflow ``dst``; -2: back-reference before the start;
    -3: input ends inside a literal run or a reference.
    """
    ip = 0
    op = 0
    n_in = src.shape[0]
    n_out = dst.shape[0]
    while ip < n_in:
        ctrl = np.int64(src[ip])
        ip += 1
        if ctrl < 32:
            length = ctrl + 1
            if op + length > n_out:
                return -1
            if ip + length > n_in:
                return -3
            for i in range(length):
                dst[op + i] = src[ip + i]
            op += length
            ip += length
        else:
            length = ctrl >> 5
            if length == 7:
                if ip >= n_in:
                    return -3
                length += np.int64(src[ip])
                ip += 1
            if ip >= n_in:
                return -3
            ref = op - ((ctrl & 0x1F) << 8) - np.int64(src[ip]) - 1
            ip += 1
            length += 2
            if op + length > n_out:
                return -1
            if ref < 0:
                return -2
            # byte by byte: the source may overlap the destination (run-length copies)
            for i in range(length):
                dst[op + i] = dst[ref + i]
            op += length
    return op


@nb.njit(cache=True, nogil=True, inline="always")
def _emit_literals(src, dst, op, start, end):
    """Copy src[start:end] to dst as literal runs of at most 32 bytes; returns the new op."""
    while start < end:
        run = min(_MAX_LITERAL, end - start)
        dst[op] = run - 1
        op += 1
        for i in range(run):
            dst[op + i] = src[start + i]
        op += run
        start += run
    return op


@nb.njit(cache=True, nogil=True)
def _compress_kernel(src, dst):
    """Compress ``src`` into ``dst`` (sized for the worst case); return bytes written."""
    n = src.shape[0]
    table = np.full(1 << _HASH_BITS, -1, dtype=np.int64)
    ip = 0
    op = 0
    lit_start = 0  # first byte of the pending literal run
    while ip + 2 < n:
        h = ((np.int64(src[ip]) << 16) | (np.int64(src[ip + 1]) << 8) | np.int64(src[ip + 2]))
        h = ((h * 2654435761) >> (24 - _HASH_BITS + 8)) & ((1 << _HASH_BITS) - 1)
        ref = table[h]
        table[h] = ip
        off = ip - ref - 1
        if (
            ref >= 0
            and off < _MAX_OFFSET
            and src[ref] == src[ip]
            and src[ref + 1] == src[ip + 1]
            and src[ref + 2] == src[ip + 2]
        ):
            max_len = min(_MAX_REF, n - ip)
            length = 3
            while length < max_len and src[ref + length] == src[ip + length]:
                length += 1
            op = _emit_literals(src, dst, op, lit_start, ip)  # the pending literals first
            code = length - 2
            if code < 7:
                dst[op] = (code << 5) | (off >> 8)
                op += 1
            else:
                dst[op] = (7 << 5) | (off >> 8)
                dst[op + 1] = code - 7
                op += 2
            dst[op] = off & 0xFF
            op += 1
            ip += length
            lit_start = ip
        else:
            ip += 1
    return _emit_literals(src, dst, op, lit_start, n)


_ERRORS = {
    -1: "LZF data expands beyond the declared uncompressed size",
    -2: "LZF back-reference points before the start of the data",
    -3: "LZF data ends inside a block (truncated)",
}


def lzf_decompress(data: bytes | np.ndarray, uncompressed_size: int) -> np.ndarray:
    """Decompress LZF ``data`` that must expand to exactly ``uncompressed_size`` bytes.

    Returns
    -------
    ndarray of shape (uncompressed_size,), uint8

    Raises
    ------
    ValueError
        With a description of the defect if the data is corrupt or has another size.
    """
    src = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data
    dst = np.empty(int(uncompressed_size), dtype=np.uint8)
    written = _decompress_kernel(src, dst)
    if written < 0:
        raise ValueError(_ERRORS[int(written)])
    if written != uncompressed_size:
        raise ValueError(
            f"LZF data expands to {written} bytes, the header declares {uncompressed_size}"
        )
    return dst


def lzf_compress(data: bytes | np.ndarray) -> bytes:
    """Compress ``data`` with LZF; the result always decompresses to ``data``."""
    src = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data
    src = np.ascontiguousarray(src, dtype=np.uint8).reshape(-1)
    dst = np.empty(src.shape[0] + src.shape[0] // _MAX_LITERAL + 16, dtype=np.uint8)
    written = _compress_kernel(src, dst)
    return dst[:written].tobytes()
