#!/usr/bin/env python3
"""Load safetensors files, such as navlab's model.safetensors, into numpy or PyTorch.

Debian 12 has no package of the `safetensors` Python library; this file is a
small stand-in for reading. It needs numpy (Debian: python3-numpy); PyTorch is
optional. Listing a file's tensors needs neither.

As a program, it prints the metadata and each tensor's name, dtype and shape:

    /usr/bin/python3 scripts/safetensors_torch.py runs/exp/trial/model.safetensors

As a module:

    import sys
    sys.path.insert(0, "scripts")  # the folder of this file
    import safetensors_torch

    arrays = safetensors_torch.load("model.safetensors")  # {name: numpy.ndarray}
    meta = safetensors_torch.load_metadata("model.safetensors")  # {str: str}
    model.load_state_dict(safetensors_torch.load_torch("model.safetensors"))

The format (https://github.com/huggingface/safetensors): an 8-byte
little-endian header length N, N bytes of JSON mapping each tensor name to
{"dtype", "shape", "data_offsets": [begin, end]} (plus an optional
"__metadata__" string map), then the data; offsets count from the start of
the data, every tensor is contiguous and row-major. A file that breaks these
rules raises SafetensorsError (a ValueError) naming the file and the fault.

navlab records a checksum of the data in the metadata: "navlab.checksum" =
"crc32:" + 8 hex digits, zlib.crc32 of every byte after the header. load()
and load_torch() verify it when it is there (files of other writers have
none).
"""

import json
import struct
import sys
import zlib

__all__ = ["SafetensorsError", "read_header", "load", "load_metadata", "load_torch"]

# safetensors dtype -> numpy dtype (little-endian). BF16 has no numpy type and
# is widened to float32, which holds every bfloat16 value exactly.
_NUMPY_DTYPES = {
    "BOOL": "?",
    "U8": "u1", "I8": "i1",
    "U16": "<u2", "I16": "<i2", "F16": "<f2", "BF16": "<u2",
    "U32": "<u4", "I32": "<i4", "F32": "<f4",
    "U64": "<u8", "I64": "<i8", "F64": "<f8",
}
_ITEM_SIZES = {"BOOL": 1, "U8": 1, "I8": 1, "U16": 2, "I16": 2, "F16": 2, "BF16": 2,
               "U32": 4, "I32": 4, "F32": 4, "U64": 8, "I64": 8, "F64": 8}
_MAX_HEADER_BYTES = 100_000_000
CHECKSUM_KEY = "navlab.checksum"


class SafetensorsError(ValueError):
    """A file that is not a valid safetensors file (or holds an unknown dtype)."""


def _reject_duplicates(pairs):
    out = dict(pairs)
    if len(out) != len(pairs):
        seen = set()
        dup = next(k for k, _ in pairs if k in seen or seen.add(k))
        raise SafetensorsError(f"duplicate key {dup!r}")
    return out


def read_header(path):
    """Parses and checks the header of `path`.

    Returns (tensors, metadata, data_start): tensors maps each name, in data
    order, to {"dtype": str, "shape": [int], "data_offsets": [begin, end]};
    metadata is the "__metadata__" map ({} if absent); data_start is the file
    offset of the data section.
    """
    with open(path, "rb") as f:
        f.seek(0, 2)
        size = f.tell()
        f.seek(0)
        if size < 8:
            raise SafetensorsError(f"{path}: {size} bytes, too short for a safetensors file")
        (n,) = struct.unpack("<Q", f.read(8))
        if n > size - 8 or n > _MAX_HEADER_BYTES:
            raise SafetensorsError(
                f"{path}: header length {n} does not fit the {size}-byte file")
        raw = f.read(n)
    try:
        header = json.loads(raw.decode("utf-8"), object_pairs_hook=_reject_duplicates)
    except (UnicodeDecodeError, json.JSONDecodeError, SafetensorsError) as e:
        raise SafetensorsError(f"{path}: malformed JSON header: {e}") from None
    if not isinstance(header, dict):
        raise SafetensorsError(f"{path}: the JSON header is not an object")

    metadata = header.pop("__metadata__", {})
    if not isinstance(metadata, dict) or not all(
            isinstance(v, str) for v in metadata.values()):
        raise SafetensorsError(f"{path}: __metadata__ must map strings to strings")

    data_size = size - 8 - n
    covered = 0
    entries = sorted(header.items(), key=lambda kv: tuple(_offsets(path, *kv)))
    for name, info in entries:
        dtype, shape = info.get("dtype"), info.get("shape")
        if dtype not in _ITEM_SIZES:
            raise SafetensorsError(f"{path}: tensor {name!r}: unknown dtype {dtype!r}")
        if not isinstance(shape, list) or not all(
                isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in shape):
            raise SafetensorsError(f"{path}: tensor {name!r}: bad shape {shape!r}")
        begin, end = _offsets(path, name, info)
        count = 1
        for d in shape:
            count *= d
        if end - begin != count * _ITEM_SIZES[dtype]:
            raise SafetensorsError(
                f"{path}: tensor {name!r}: data_offsets {[begin, end]} do not match "
                f"shape {shape} of {dtype}")
        if end > data_size:
            raise SafetensorsError(
                f"{path}: tensor {name!r}: data_offsets {[begin, end]} reach beyond "
                f"the {data_size}-byte data section (is the file truncated?)")
        if begin != covered:
            raise SafetensorsError(
                f"{path}: tensor {name!r}: tensors overlap or leave a gap at byte {covered}")
        covered = end
    if covered != data_size:
        raise SafetensorsError(f"{path}: bytes {covered}..{data_size} belong to no tensor")
    return dict(entries), metadata, 8 + n


def _offsets(path, name, info):
    offsets = info.get("data_offsets") if isinstance(info, dict) else None
    if (not isinstance(offsets, list) or len(offsets) != 2
            or not all(isinstance(o, int) and not isinstance(o, bool) for o in offsets)
            or not 0 <= offsets[0] <= offsets[1]):
        raise SafetensorsError(f"{path}: tensor {name!r}: bad data_offsets")
    return offsets


def load_metadata(path):
    """The "__metadata__" map of `path`: {str: str}, {} if the file has none."""
    return read_header(path)[1]


def load(path):
    """Loads every tensor of `path`: {name: numpy.ndarray}, in data order.

    Arrays are writable copies in native byte order; BF16 becomes float32.
    """
    import numpy as np

    tensors, metadata, data_start = read_header(path)
    with open(path, "rb") as f:
        f.seek(data_start)
        data = f.read()
    recorded = metadata.get(CHECKSUM_KEY)
    if recorded is not None:
        actual = "crc32:%08x" % zlib.crc32(data)
        if recorded != actual:
            raise SafetensorsError(
                f"{path}: the data does not match its checksum ({CHECKSUM_KEY} "
                f"records {recorded}, the data has {actual}): the file is damaged")
    arrays = {}
    for name, info in tensors.items():
        begin, end = info["data_offsets"]
        dtype = np.dtype(_NUMPY_DTYPES[info["dtype"]])
        a = np.frombuffer(data, dtype=dtype, count=(end - begin) // dtype.itemsize,
                          offset=begin)
        if info["dtype"] == "BF16":
            a = (a.astype("<u4") << 16).view("<f4")
        arrays[name] = a.astype(a.dtype.newbyteorder("="), copy=True).reshape(info["shape"])
    return arrays


def load_torch(path):
    """Loads every tensor of `path` as {name: torch.Tensor}, for load_state_dict().

    Needs PyTorch. BF16 tensors come back as torch.bfloat16.
    """
    import torch

    tensors, _, _ = read_header(path)
    out = {}
    for name, array in load(path).items():
        t = torch.from_numpy(array)
        out[name] = t.to(torch.bfloat16) if tensors[name]["dtype"] == "BF16" else t
    return out


def main(argv):
    if len(argv) != 2 or argv[1].startswith("-"):
        print(f"usage: {argv[0]} FILE.safetensors\n\n"
              "Prints the metadata and each tensor's name, dtype and shape.",
              file=sys.stderr)
        return 2
    path = argv[1]
    try:
        tensors, metadata, _ = read_header(path)
    except (OSError, SafetensorsError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    total = 0
    for info in tensors.values():
        count = 1
        for d in info["shape"]:
            count *= d
        total += count
    print(f"{path}: {len(tensors)} tensors, {total} values")
    for key, value in sorted(metadata.items()):
        print(f"  metadata {key} = {value!r}")
    width = max((len(n) for n in tensors), default=0)
    dtype_width = max((len(i["dtype"]) for i in tensors.values()), default=0)
    for name, info in tensors.items():
        print(f"  {name:<{width}}  {info['dtype']:<{dtype_width}}  {info['shape']}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
