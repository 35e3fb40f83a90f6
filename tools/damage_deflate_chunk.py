#!/usr/bin/python3
"""Rewrites one deflated chunk of an HDF5 file so that it inflates to more or
fewer bytes than its layout says, with a valid zlib stream and, when the
dataset has HDF5's Fletcher32 filter, a valid checksum: the damage that only
a size check can see (issue 24; the inputs of tests/data/fuzz/regress/h5md/
inflate_*.h5 were made with it from tests/data/fuzz/store/fcc.h5).

Usage: tools/damage_deflate_chunk.py IN OUT DATASET DELTA
  DELTA: bytes to take off (negative) or add to (positive) the inflated chunk.
Needs /usr/bin/python3 with h5py."""
import shutil
import sys
import zlib

import h5py


def fletcher32(data: bytes) -> int:
    # HDF5's H5_checksum_fletcher32: big-endian 16-bit words (io/h5.cpp)
    sum1 = sum2 = 0
    words = len(data) // 2
    i = 0
    while words:
        n = min(words, 360)
        words -= n
        for _ in range(n):
            sum1 += (data[i] << 8) | data[i + 1]
            i += 2
            sum2 += sum1
        sum1 = (sum1 & 0xFFFF) + (sum1 >> 16)
        sum2 = (sum2 & 0xFFFF) + (sum2 >> 16)
    if len(data) % 2:
        sum1 += data[i] << 8
        sum2 += sum1
        sum1 = (sum1 & 0xFFFF) + (sum1 >> 16)
        sum2 = (sum2 & 0xFFFF) + (sum2 >> 16)
    sum1 = (sum1 & 0xFFFF) + (sum1 >> 16)
    sum2 = (sum2 & 0xFFFF) + (sum2 >> 16)
    return (sum2 << 16) | sum1


def main() -> None:
    src, dst, name, delta = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
    shutil.copyfile(src, dst)
    with h5py.File(dst, "r+") as f:
        d = f[name]
        filters = [d.id.get_create_plist().get_filter(i)[0] for i in range(d.id.get_create_plist().get_nfilters())]
        if h5py.h5z.FILTER_DEFLATE not in filters:
            sys.exit(f"{name}: not deflated")
        summed = h5py.h5z.FILTER_FLETCHER32 in filters
        offset = (0,) * d.ndim
        mask, raw = d.id.read_direct_chunk(offset)
        body = raw[:-4] if summed else raw
        inflated = zlib.decompress(body)
        inflated = inflated[:len(inflated) + delta] if delta < 0 else inflated + bytes(delta)
        out = zlib.compress(inflated, 1)
        if summed:
            out += fletcher32(out).to_bytes(4, "little")  # as HDF5 stores it
        d.id.write_direct_chunk(offset, out, mask)


if __name__ == "__main__":
    main()
