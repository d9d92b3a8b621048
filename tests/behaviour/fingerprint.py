#!/usr/bin/python3
"""What a run produced, as one line per artefact: every HDF5 dataset's bytes and every attribute
(except code_version, which names the build), JSON files with paths made relative, and other files
by their bytes. Two trees of the same runs diff empty when the behaviour is the same
(tests/behaviour/run.sh; issue 30's before/after check)."""
import hashlib
import json
import os
import sys

import h5py
import numpy as np

SKIP_ATTRS = {"code_version"}


def h5_lines(path, rel):
    out = []
    with h5py.File(path, "r") as f:
        def attrs(name, obj):
            for k in sorted(obj.attrs):
                if k in SKIP_ATTRS:
                    continue
                v = obj.attrs[k]
                b = np.asarray(v).tobytes() if not isinstance(v, bytes) else v
                out.append(f"{rel}:{name}@{k} {hashlib.sha256(b).hexdigest()[:16]}")

        attrs("/", f)

        def visit(name, obj):
            attrs(name, obj)
            if isinstance(obj, h5py.Dataset):
                data = obj[()]
                b = np.asarray(data).tobytes()
                out.append(f"{rel}:{name} {obj.dtype} {obj.shape} "
                           f"{hashlib.sha256(b).hexdigest()[:16]}")

        f.visititems(visit)
    return out


def json_line(path, rel, root):
    with open(path, "rb") as fh:
        text = fh.read().decode("utf-8", "replace")
    text = text.replace(os.path.abspath(root), "ROOT")
    try:
        doc = json.loads(text)
    except ValueError:
        return [f"{rel} {hashlib.sha256(text.encode()).hexdigest()[:16]}"]

    def scrub(v):  # wall-clock fields say when, not what
        if isinstance(v, dict):
            return {k: scrub(x) for k, x in v.items()
                    if not any(w in k for w in ("wall", "seconds", "_s", "time", "date", "elapsed"))}
        if isinstance(v, list):
            return [scrub(x) for x in v]
        return v

    return [f"{rel} {hashlib.sha256(json.dumps(scrub(doc), sort_keys=True).encode()).hexdigest()[:16]}"]


def main():
    root = sys.argv[1]
    lines = []
    for d, _, files in sorted(os.walk(root)):
        for name in sorted(files):
            p = os.path.join(d, name)
            rel = os.path.relpath(p, root)
            if name == "timing.json" or name.endswith((".log", ".txt", ".lcmlog", ".lock", ".mp4")):
                continue  # timings and encoders' metadata, not behaviour
            if name.endswith(".hdf5"):
                lines += h5_lines(p, rel)
            elif name.endswith(".json"):
                lines += json_line(p, rel, root)
            else:
                with open(p, "rb") as fh:
                    lines.append(f"{rel} {hashlib.sha256(fh.read()).hexdigest()[:16]}")
    print("\n".join(lines))


main()
