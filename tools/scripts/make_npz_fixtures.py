#!/usr/bin/python3
"""Fixtures for the .npy / .npz reader (tests/test_npz.cpp), written by numpy itself.

Run once with Debian's python3-numpy (/usr/bin/python3 tools/scripts/make_npz_fixtures.py);
it writes tests/data/npz/, which is committed. The C++ test suite needs no Python.
The C++ test mirrors the values of ARRAYS below; change both together.

  all_dtypes.npz             np.savez of ARRAYS (numpy 1.24: ZIP64 extras in the local headers)
  all_dtypes_compressed.npz  np.savez_compressed of ARRAYS
  comment.npz                two arrays, then a ZIP archive comment
  descriptor.npz             written to an unseekable stream: data descriptors, local
                             headers without sizes or CRC
  zip64.npz                  built by hand: ZIP64 extras in the central directory, the
                             ZIP64 end record and locator; one stored, one deflated entry
  v1.npy v2.npy v3.npy       np.lib.format.write_array with versions 1.0, 2.0, 3.0
  bad_*                      cases the reader must refuse: Fortran order (.npy and in an
                             .npz), big-endian, object (pickled), complex, an .npz cut in
                             the middle, an .npy whose data is cut short
  extras.npz                 one readable array beside arrays the reader cannot represent
                             (a string, a pickled dict, Fortran order, big-endian), as SMPL
                             files converted from pickles carry them: the load succeeds and
                             only asking for those keys is an error
"""
import io
import os
import struct
import zipfile
import zlib

import numpy as np

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tests", "data", "npz")

ARRAYS = {
    "f4": (np.arange(12, dtype=np.float32).reshape(3, 4) * np.float32(0.5) - np.float32(2)).astype(np.float32),
    "f8": np.arange(24, dtype=np.float64).reshape(2, 3, 4) / 8 - 1,
    "i1": np.array([-128, -1, 0, 127], dtype=np.int8),
    "i2": np.array([-32768, -1, 0, 32767], dtype=np.int16),
    "i4": (np.arange(6, dtype=np.int32) - 3) * 1000,
    "i8": np.array([-(2**62), -1, 0, 1, 2**40 + 3], dtype=np.int64),
    "u1": np.arange(250, 256, dtype=np.uint8),
    "u2": np.array([0, 1, 65535], dtype=np.uint16),
    "u4": np.array([0, 1, 2**32 - 1], dtype=np.uint32),
    "u8": np.array([0, 7, 2**40, 2**64 - 1], dtype=np.uint64),
    "b1": np.array([[True, False, True], [False, False, True]]),
    "scalar": np.array(3.25),
    "empty": np.zeros((0, 3), dtype=np.float32),
    "faces": (np.arange(300, dtype=np.int32) % 7).reshape(100, 3),
}


def path(name):
    return os.path.join(OUT, name)


def npy_bytes(a, version=None):
    f = io.BytesIO()
    np.lib.format.write_array(f, a, version=version)
    return f.getvalue()


def write_zip64_by_hand(name, members):
    """members: (entry name, bytes, deflate?). Every size and offset in the central
    directory is 0xFFFFFFFF with its value in the ZIP64 extra field (id 1)."""
    out = bytearray()
    central = bytearray()
    for entry, data, deflate in members:
        if deflate:
            c = zlib.compressobj(9, zlib.DEFLATED, -15)
            body = c.compress(data) + c.flush()
        else:
            body = data
        method = 8 if deflate else 0
        crc = zlib.crc32(data)
        fname = entry.encode()
        offset = len(out)
        local_extra = struct.pack("<HHQQ", 1, 16, len(data), len(body))
        out += struct.pack("<IHHHHHIIIHH", 0x04034B50, 45, 0, method, 0, 0x21, crc,
                           0xFFFFFFFF, 0xFFFFFFFF, len(fname), len(local_extra))
        out += fname + local_extra + body
        extra = struct.pack("<HHQQQ", 1, 24, len(data), len(body), offset)
        central += struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 45, 45, 0, method, 0, 0x21, crc,
                               0xFFFFFFFF, 0xFFFFFFFF, len(fname), len(extra), 0, 0, 0, 0, 0xFFFFFFFF)
        central += fname + extra
    cd_offset = len(out)
    out += central
    end64 = len(out)
    out += struct.pack("<IQHHIIQQQQ", 0x06064B50, 44, 45, 45, 0, 0, len(members), len(members),
                       len(central), cd_offset)
    out += struct.pack("<IIQI", 0x07064B50, 0, end64, 1)
    out += struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, 0xFFFF, 0xFFFF, 0xFFFFFFFF, 0xFFFFFFFF, 0)
    with open(path(name), "wb") as f:
        f.write(out)


class Unseekable(io.RawIOBase):
    def __init__(self):
        self.buf = bytearray()

    def writable(self):
        return True

    def write(self, b):
        self.buf += b
        return len(b)


def check_same(name, expected):
    with np.load(path(name)) as z:
        assert sorted(z.files) == sorted(expected), (name, z.files)
        for k, v in expected.items():
            assert z[k].dtype == v.dtype and z[k].shape == v.shape and np.array_equal(z[k], v), (name, k)


def write_extras():
    np.savez(path("extras.npz"), betas=np.arange(3.0), bs_style=np.array("lbs"),
             pose_training_info=np.array({"a": 1}, dtype=object),
             shapedirs=np.asfortranarray(np.ones((3, 2))), big=np.arange(4, dtype=">f8"))


def main():
    os.makedirs(OUT, exist_ok=True)
    np.savez(path("all_dtypes.npz"), **ARRAYS)
    np.savez_compressed(path("all_dtypes_compressed.npz"), **ARRAYS)
    check_same("all_dtypes.npz", ARRAYS)
    check_same("all_dtypes_compressed.npz", ARRAYS)

    small = {"f8": ARRAYS["f8"], "u1": ARRAYS["u1"]}
    with zipfile.ZipFile(path("comment.npz"), "w") as z:
        for k, v in small.items():
            z.writestr(zipfile.ZipInfo(k + ".npy"), npy_bytes(v))  # 1980-01-01: reproducible
        z.comment = b"a trailing archive comment"
    check_same("comment.npz", small)

    stream = Unseekable()
    with zipfile.ZipFile(stream, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for k, v in small.items():
            with z.open(k + ".npy", "w") as f:
                np.lib.format.write_array(f, v)
    with open(path("descriptor.npz"), "wb") as f:
        f.write(bytes(stream.buf))
    check_same("descriptor.npz", small)
    with zipfile.ZipFile(path("descriptor.npz")) as z:
        assert all(i.flag_bits & 8 for i in z.infolist())

    write_zip64_by_hand("zip64.npz", [("i4.npy", npy_bytes(ARRAYS["i4"]), False),
                                      ("faces.npy", npy_bytes(ARRAYS["faces"]), True)])
    with zipfile.ZipFile(path("zip64.npz")) as z:
        assert z.testzip() is None
    check_same("zip64.npz", {"i4": ARRAYS["i4"], "faces": ARRAYS["faces"]})

    for version in (1, 2, 3):
        with open(path("v%d.npy" % version), "wb") as f:
            f.write(npy_bytes(ARRAYS["f8"], version=(version, 0)))
        assert np.array_equal(np.load(path("v%d.npy" % version)), ARRAYS["f8"])

    np.save(path("bad_fortran.npy"), np.asfortranarray(np.arange(6.0).reshape(2, 3)))
    np.savez(path("bad_fortran.npz"), betas=np.zeros(3), shapedirs=np.asfortranarray(np.ones((3, 2))))
    np.save(path("bad_bigendian.npy"), np.arange(4, dtype=">f8"))
    np.save(path("bad_object.npy"), np.array([1, "a", None], dtype=object), allow_pickle=True)
    np.save(path("bad_complex.npy"), np.array([1 + 2j]))
    write_extras()
    whole = open(path("all_dtypes.npz"), "rb").read()
    with open(path("bad_truncated.npz"), "wb") as f:
        f.write(whole[: len(whole) // 2])
    v1 = open(path("v1.npy"), "rb").read()
    with open(path("bad_truncated.npy"), "wb") as f:
        f.write(v1[:-5])

    total = sum(os.path.getsize(path(n)) for n in os.listdir(OUT))
    assert total < 50 * 1024, total
    print("wrote %d files, %d bytes, to %s" % (len(os.listdir(OUT)), total, os.path.normpath(OUT)))


if __name__ == "__main__":
    main()
