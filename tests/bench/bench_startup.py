#!/usr/bin/env python3
"""Start-up time of `avaloha` subcommands against the 50 ms reference (issue: "every avaloha call
takes about a second before it does anything").

    /usr/bin/python3 tests/bench/bench_startup.py build/bin [--rounds 15] [--old OLD_AVALOHA]

Each round runs every command once, in the same order (interleaved: a noisy neighbour slows a
round, not one command); the table gives the median over the rounds, the spread (10th..90th
percentile) and median / 50 ms. With --old, the same commands through another avaloha binary
(an older build) are interleaved into the same rounds and shown beside it. Output is discarded;
a command that fails is reported and its row marked."""
import argparse
import pathlib
import statistics
import subprocess
import sys
import time

REFERENCE_MS = 50.0
COMMANDS = [
    ("--help", ["--help"]),
    ("kin fk", ["kin", "fk", "--arm", "middle", "--q", "0,0,0,0,0,0,0"]),
    ("kin chains --json", ["kin", "chains", "--json"]),
    ("dxl --help", ["dxl", "--help"]),
    ("sim info", ["sim", "info", "--task", "peg_insertion"]),
    ("run --help", ["run", "--help"]),
    ("demo --help (avaloha-media)", ["demo", "--help"]),
    ("train --help (avaloha-learn)", ["train", "--help"]),
]


def once(exe, args):
    t = time.perf_counter()
    p = subprocess.run([str(exe)] + args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return (time.perf_counter() - t) * 1e3, p.returncode


def pct(v, q):
    v = sorted(v)
    return v[min(len(v) - 1, int(q * (len(v) - 1) + 0.5))]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bin", help="folder with avaloha (build/bin)")
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--old", help="another avaloha to interleave (e.g. a copy of an older build)")
    o = ap.parse_args()
    exe = pathlib.Path(o.bin) / "avaloha"
    if not exe.exists():
        sys.exit(f"bench_startup: no {exe}; build it first (ninja -C build avaloha)")
    if o.rounds < 3:
        sys.exit("bench_startup: --rounds must be at least 3 (a single sample proves nothing)")
    runs = [("new", exe)] + ([("old", pathlib.Path(o.old))] if o.old else [])
    times = {(w, n): [] for w, _ in runs for n, _ in COMMANDS}
    failed = set()
    for r in range(o.rounds):
        for name, args in COMMANDS:
            for which, path in runs:
                ms, rc = once(path, args)
                times[(which, name)].append(ms)
                if rc != 0:
                    failed.add((which, name))
        print(f"round {r + 1}/{o.rounds}", file=sys.stderr, end="\r")
    print(file=sys.stderr)
    head = f"{'command':30} {'median ms':>10} {'p10..p90 ms':>16} {'/ 50 ms':>8}"
    if o.old:
        head += f" {'old median':>11} {'new/old':>8}"
    print(head)
    for name, _ in COMMANDS:
        v = times[("new", name)]
        med = statistics.median(v)
        line = f"{name:30} {med:10.1f} {pct(v, .1):7.1f}..{pct(v, .9):<7.1f} {med / REFERENCE_MS:8.2f}"
        if o.old:
            ov = times[("old", name)]
            line += f" {statistics.median(ov):11.1f} {med / statistics.median(ov):8.3f}"
        if ("new", name) in failed or ("old", name) in failed:
            line += "  (exit code != 0)"
        print(line)
    print(f"{o.rounds} interleaved rounds; reference {REFERENCE_MS:.0f} ms")


if __name__ == "__main__":
    main()
