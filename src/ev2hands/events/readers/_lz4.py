"""Structural check of LZ4 frames (no output written): used to refuse corrupt AEDAT4 packets before
dv-processing sees them. Follows the public LZ4 frame and block format descriptions."""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["lz4_frame_check"]

LZ4_MAGIC = 0x184D2204


@njit(cache=True)
def _u32(buf, i):  # pragma: no cover
    return (
        np.int64(buf[i])
        | (np.int64(buf[i + 1]) << 8)
        | (np.int64(buf[i + 2]) << 16)
        | (np.int64(buf[i + 3]) << 24)
    )


@njit(cache=True)
def _check_block(buf, start, end, produced, block_max):  # pragma: no cover
    """Walk the sequences of one compressed block; returns bytes produced, or a negative error code."""
    ip = start
    op = 0
    while ip < end:
        token = buf[ip]
        ip += 1
        lit = np.int64(token >> 4)
        if lit == 15:
            while True:
                if ip >= end:
                    return -11
                b = buf[ip]
                ip += 1
                lit += b
                if b != 255:
                    break
        if ip + lit > end:
            return -12
        ip += lit
        op += lit
        if op > block_max:
            return -13
        if ip == end:
            return op
        if ip + 2 > end:
            return -14
        offset = np.int64(buf[ip]) | (np.int64(buf[ip + 1]) << 8)
        ip += 2
        if offset == 0 or offset > produced + op:
            return -15
        mlen = np.int64(token & 15)
        if mlen == 15:
            while True:
                if ip >= end:
                    return -16
                b = buf[ip]
                ip += 1
                mlen += b
                if b != 255:
                    break
        op += mlen + 4
        if op > block_max:
            return -17
    return -18 if ip != end else op


@njit(cache=True)
def _check_frames(buf):  # pragma: no cover
    n = buf.shape[0]
    pos = 0
    frames = 0
    while pos < n:
        if pos + 7 > n or _u32(buf, pos) != LZ4_MAGIC:
            return -1
        flg = buf[pos + 4]
        bd = buf[pos + 5]
        if (flg >> 6) != 1 or (flg & 2) != 0 or (bd & 0x8F) != 0:
            return -2
        max_code = (bd >> 4) & 7
        if max_code < 4:
            return -3
        block_max = np.int64(1) << (2 * max_code + 8)
        independent = (flg >> 5) & 1
        block_checksum = (flg >> 4) & 1
        content_checksum = (flg >> 2) & 1
        pos += 6 + (8 if (flg >> 3) & 1 else 0) + (4 if flg & 1 else 0) + 1
        produced = np.int64(0)
        while True:
            if pos + 4 > n:
                return -4
            size = _u32(buf, pos)
            pos += 4
            if size == 0:
                break
            raw = (size >> 31) & 1
            size &= 0x7FFFFFFF
            if size > block_max or pos + size > n:
                return -5
            if raw:
                out = size
            else:
                out = _check_block(buf, pos, pos + size, 0 if independent else produced, block_max)
                if out < 0:
                    return out
            produced += out
            pos += size + (4 if block_checksum else 0)
        pos += 4 if content_checksum else 0
        if pos > n:
            return -6
        frames += 1
    return 0 if frames else -7


def lz4_frame_check(data: np.ndarray) -> int:
    """0 when ``data`` (uint8) is a sequence of well-formed LZ4 frames, else a negative error code."""
    return int(_check_frames(np.ascontiguousarray(data, dtype=np.uint8)))
