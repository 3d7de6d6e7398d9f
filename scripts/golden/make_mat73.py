#!/usr/bin/env python3
"""MATLAB v7.3 (HDF5) golden files for the v7.3 reader (crates/beadtrack-io/tests/mat73.rs).

MATLAB's `save -v7.3` writes an HDF5 file with a 512-byte user block that
starts with the text header `MATLAB 7.3 MAT-file`. Each variable is a dataset
at the root, with a `MATLAB_class` attribute; dimensions are stored reversed
(an H×W×N MATLAB array is an N×W×H HDF5 dataset, because MATLAB is
column-major). Empty arrays hold their dimensions and carry `MATLAB_empty`;
complex arrays are a compound of `real` and `imag`; structs are groups; cells
are datasets of object references into `#refs#`. This script writes those
layouts with h5py, as MATLAB does. Run from the repository root:

    python3 -m venv target/cv-venv && target/cv-venv/bin/pip install numpy h5py
    target/cv-venv/bin/python scripts/golden/make_mat73.py

Pixel (row r, column c) of frame k holds r + 10 c + 100 k, as in make_mat.py,
so a reader that forgets the reversed dimensions fails.
"""
import os

import h5py
import numpy as np

OUT = "data/golden/mat73"
os.makedirs(OUT, exist_ok=True)

HEADER = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Tue Dec 15 03:00:00 2026 HDF5 schema 1.00 ."


def stack(h, w, n, dtype):
    r, c, k = np.meshgrid(np.arange(h), np.arange(w), np.arange(n), indexing="ij")
    return (r + 10 * c + 100 * k).astype(dtype)


def matlab_class(obj, name):
    obj.attrs.create("MATLAB_class", np.bytes_(name))


def put(f, name, array, cls):
    """Stores a MATLAB array the way MATLAB does: dimensions reversed."""
    ds = f.create_dataset(name, data=np.ascontiguousarray(array.T))
    matlab_class(ds, cls)
    return ds


def mat73(name, fill):
    path = f"{OUT}/{name}"
    with h5py.File(path, "w", userblock_size=512, libver="earliest") as f:
        fill(f)
    with open(path, "r+b") as raw:
        head = HEADER.ljust(116, b" ") + b"\0" * 8 + b"\x00\x02" + b"IM"
        raw.write(head)


CLASS = {np.int16: "int16", np.uint8: "uint8", np.uint16: "uint16", np.float32: "single", np.float64: "double"}


def numeric(name, arrays):
    def fill(f):
        for var, a in arrays.items():
            put(f, var, a, CLASS[a.dtype.type])
    mat73(name, fill)


numeric("stack_u16.mat", {"frames": stack(4, 5, 3, np.uint16), "gain": np.array([[2.5]])})
numeric("image_u8.mat", {"img": stack(3, 4, 1, np.uint8)[:, :, 0]})
numeric("stack_single.mat", {"t_celsius": stack(2, 3, 2, np.float32) + np.float32(0.25)})
numeric("two_vars.mat", {"small": stack(2, 2, 1, np.float64)[:, :, 0], "big": stack(6, 7, 2, np.float64)})
numeric("four_d.mat", {"v": np.zeros((2, 3, 4, 5), dtype=np.uint16)})
numeric("int16.mat", {"i": stack(2, 2, 1, np.int16)[:, :, 0]})


def chunked(f):
    # Large recordings are saved chunked and compressed, one frame per chunk.
    a = stack(16, 12, 5, np.uint16)
    ds = f.create_dataset("frames", data=np.ascontiguousarray(a.T), chunks=(1, 12, 16), compression="gzip")
    matlab_class(ds, "uint16")


mat73("stack_u16_chunked.mat", chunked)


def complex_(f):
    z = (stack(2, 2, 2, np.float64) + 1j).T
    dt = np.dtype([("real", "<f8"), ("imag", "<f8")])
    c = np.empty(z.shape, dtype=dt)
    c["real"], c["imag"] = z.real, z.imag
    ds = f.create_dataset("z", data=c)
    matlab_class(ds, "double")


mat73("complex.mat", complex_)


def struct_(f):
    g = f.create_group("s")
    matlab_class(g, "struct")
    put(g, "a", np.array([[1.0]]), "double")


mat73("struct_only.mat", struct_)


def cell_(f):
    refs = f.create_group("#refs#")
    a = put(refs, "a", np.zeros((2, 2)), "double")
    b = put(refs, "b", np.ones((3, 3)), "double")
    ds = f.create_dataset("c", data=np.array([[a.ref], [b.ref]]), dtype=h5py.ref_dtype)
    matlab_class(ds, "cell")


mat73("cell_only.mat", cell_)


def empty(f):
    # MATLAB stores an empty array as its dimensions, flagged MATLAB_empty.
    ds = f.create_dataset("e", data=np.array([0, 3], dtype=np.uint64))
    matlab_class(ds, "uint16")
    ds.attrs.create("MATLAB_empty", np.uint8(1))


mat73("empty.mat", empty)


def chars(f):
    put(f, "label", np.frombuffer("bead".encode("utf-16-le"), dtype=np.uint16).reshape(1, 4), "char")


mat73("char_only.mat", chars)

# A file cut off in the middle of its data: the reader must say so.
with open(f"{OUT}/stack_u16.mat", "rb") as src:
    whole = src.read()
with open(f"{OUT}/truncated.mat", "wb") as dst:
    dst.write(whole[: len(whole) * 2 // 3])

print("wrote", sorted(os.listdir(OUT)))
