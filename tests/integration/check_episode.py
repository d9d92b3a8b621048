#!/usr/bin/env python3
"""Reads an episode with h5py (an independent reader) and prints what it holds as JSON:
every dataset's shape and dtype, the root attributes, and a SHA-256 of each numeric dataset."""
import hashlib
import json
import sys

import h5py
import numpy as np


def main(path):
    out = {"datasets": {}, "attrs": {}, "sha256": {}, "recorded_sha256": {}}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                out["datasets"][name] = {
                    "shape": list(obj.shape),
                    "dtype": str(obj.dtype),
                    "chunks": list(obj.chunks) if obj.chunks else None,
                    "compression": obj.compression,
                }
                if "sha256" in obj.attrs:  # what the recorder hashed, to compare with ours
                    v = obj.attrs["sha256"]
                    out["recorded_sha256"][name] = v.decode() if isinstance(v, bytes) else str(v)
                if obj.dtype.kind == "f":
                    out["sha256"][name] = hashlib.sha256(obj[()].tobytes()).hexdigest()
                elif name.startswith("observations/images/") and obj.shape[0] > 0:
                    frame = obj[obj.shape[0] - 1]
                    out["datasets"][name]["last_frame_mean"] = float(frame.mean())
        f.visititems(visit)
        for k, v in f.attrs.items():
            if isinstance(v, np.ndarray):
                v = [x.decode() if isinstance(x, bytes) else str(x) for x in v.tolist()]
            elif isinstance(v, (np.bool_, bool)):
                v = bool(v)
            elif isinstance(v, bytes):  # fixed-size strings (np.bytes_ is bytes and np.generic)
                v = v.decode()
            elif isinstance(v, np.generic):
                v = v.item()
            out["attrs"][k] = v
            out.setdefault("attr_types", {})[k] = type(f.attrs[k]).__name__
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1])
