"""Object arrays in .npy files (CALVIN's language annotations) read without running pickled code.

np.load(allow_pickle=True) unpickles whatever the file names, so a doctored download could run code. Here the
pickle may only rebuild numpy arrays, dtypes and scalars: dicts, lists, tuples, strings and numbers need no
global at all, and any other global is refused before it is looked up.
"""

from __future__ import annotations

import os
import pickle

import numpy as np

# (module, name) pairs numpy's own pickles of arrays use, old (numpy.core) and new (numpy._core) spellings
ALLOWED = {(core, name) for core in ("numpy.core.multiarray", "numpy._core.multiarray") for name in ("_reconstruct", "scalar")}
ALLOWED |= {("numpy", "ndarray"), ("numpy", "dtype"), ("_codecs", "encode")}  # _codecs.encode: protocol-2 bytes


class ArrayUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if (module, name) not in ALLOWED:
            raise pickle.UnpicklingError(f"the pickle calls {module}.{name}, which is not part of a numpy array")
        return super().find_class(module, name)


def load_object_npy(path: str | os.PathLike) -> np.ndarray:
    """The array in a .npy file, an object array unpickled by ArrayUnpickler. Raises pickle.UnpicklingError for
    a global outside numpy's arrays, ValueError or OSError for a file that is not a .npy."""
    with open(path, "rb") as f:
        version = np.lib.format.read_magic(f)
        if version not in ((1, 0), (2, 0)):  # 3.0 (utf-8 field names) is never used for an object array's header
            raise ValueError(f".npy format version {version} is not one an object array is saved in")
        read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, fortran, dtype = read_header(f)
        if not dtype.hasobject:
            return np.load(path, allow_pickle=False)
        array = ArrayUnpickler(f, encoding="latin1").load()  # latin1: what np.load uses for Python 2 pickles
    if not isinstance(array, np.ndarray) or array.shape != tuple(shape):
        raise ValueError(f"the pickled array does not match the header's shape {tuple(shape)}")
    return array
