#!/usr/bin/env python3
"""Compares the episodes of two dataset folders (or two episode files) with h5py, an independent
reader: `action` and `observations/qpos` (and `qvel`, `all_qpos` where both have them) must be
byte-identical. Used to show that a refactor leaves the scripted demonstrations unchanged:

    avaloha collect --task T --episodes 5 --cameras none --out BEFORE/T   # old build
    avaloha collect --task T --episodes 5 --cameras none --out AFTER/T    # new build
    /usr/bin/python3 tests/integration/compare_episodes.py BEFORE AFTER

Prints one line per episode and exits 1 on the first difference (0 when all are identical)."""
import pathlib
import sys

import h5py
import numpy as np

REQUIRED = ("action", "observations/qpos")
OPTIONAL = ("observations/qvel", "observations/all_qpos")


def episodes(root):
    root = pathlib.Path(root)
    if root.is_file():
        return {root.name: root}
    return {str(p.relative_to(root)): p for p in sorted(root.rglob("episode_*.hdf5"))}


def compare(a, b):
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        for name in REQUIRED + OPTIONAL:
            if name not in fa or name not in fb:
                if name in REQUIRED:
                    return f"{name} missing"
                continue
            x, y = fa[name][()], fb[name][()]
            if x.shape != y.shape or x.dtype != y.dtype:
                return f"{name}: {x.shape} {x.dtype} vs {y.shape} {y.dtype}"
            if x.tobytes() != y.tobytes():
                row = int(np.argwhere((x != y).reshape(x.shape[0], -1).any(axis=1))[0][0])
                return f"{name}: first difference at row {row}"
    return None


def main(before, after):
    ea, eb = episodes(before), episodes(after)
    if not ea:
        print(f"compare_episodes: no episode_*.hdf5 under {before}", file=sys.stderr)
        return 2
    missing = sorted(set(ea) - set(eb))
    if missing:
        print(f"compare_episodes: {after} lacks {missing[0]} ({len(missing)} missing)")
        return 1
    for name in sorted(ea):
        why = compare(ea[name], eb[name])
        print(f"{name}: {'identical' if why is None else 'DIFFERENT: ' + why}")
        if why is not None:
            return 1
    print(f"compare_episodes: all {len(ea)} episodes identical (action, qpos, qvel, all_qpos)")
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 3:
        print("usage: compare_episodes.py BEFORE AFTER (folders or episode files)", file=sys.stderr)
        sys.exit(2)
    sys.exit(main(sys.argv[1], sys.argv[2]))
