#!/usr/bin/python3
"""Benchmark: `avaloha dataset export --format lerobot` throughput (camera frames encoded per
second, every stage of the export included: HDF5 read, statistics, Parquet, MP4) next to the
encoder alone (tests/bench/bench_mp4: the same frames already in memory, through the same
Mp4Writer), for AV1 (SVT-AV1, LeRobot's default) and H.264 (x264).

Collects the episodes once (six cameras at --cameras), then runs every variant once a round in
an order that rotates each round; prints each round, then the median over the rounds with its
spread (min..max) and the export's ratio to the encoder alone.

  /usr/bin/python3 tests/bench/bench_export.py build [--rounds 3] [--episodes 2] [--cameras 480x640]
"""
import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("build", help="the build folder (bin/avaloha, tests/bench/bench_mp4)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--cameras", default="480x640")
    a = ap.parse_args()
    avaloha = os.path.join(a.build, "bin", "avaloha")
    mp4 = os.path.join(a.build, "tests", "bench", "bench_mp4")
    for exe in (avaloha, mp4):
        if not os.access(exe, os.X_OK):
            sys.exit(f"bench_export: {exe} is not built (ninja -C {a.build})")
    if a.rounds < 1 or a.episodes < 1:
        sys.exit("bench_export: --rounds and --episodes must be >= 1")
    scratch = tempfile.mkdtemp(prefix="bench_export_")
    try:
        src = os.path.join(scratch, "hdf5")
        print(f"collecting {a.episodes} episodes, six cameras at {a.cameras} ...", flush=True)
        r = subprocess.run([avaloha, "collect", "--task", "peg_insertion", "--episodes",
                            str(a.episodes), "--cameras", a.cameras, "--out", src],
                           capture_output=True, text=True)
        if r.returncode != 0:
            sys.exit(f"bench_export: collect failed: {r.stderr.strip()[-400:]}")
        episodes = sorted(f for f in os.listdir(src) if f.endswith(".hdf5"))
        variants = [(kind, codec) for codec in ("av1", "h264") for kind in ("export", "encoder")]
        results = {v: [] for v in variants}
        for k in range(a.rounds):
            order = variants[k % len(variants):] + variants[:k % len(variants)]
            for kind, codec in order:
                if kind == "export":
                    out = os.path.join(scratch, f"lr_{codec}_{k}")
                    t0 = time.monotonic()
                    r = subprocess.run([avaloha, "dataset", "export", "--format", "lerobot",
                                        "--codec", codec, "--from", src, "--out", out, "--json"],
                                       capture_output=True, text=True)
                    wall = time.monotonic() - t0
                    if r.returncode != 0:
                        sys.exit(f"bench_export: export failed: {r.stderr.strip()[-400:]}")
                    rep = json.loads(r.stdout[r.stdout.index("{"):])
                    frames = rep["frames"] * len(rep["cameras"])
                    fps = frames / wall
                    shutil.rmtree(out)
                else:
                    frames, secs = 0, 0.0
                    for e in episodes:
                        d = tempfile.mkdtemp(dir=scratch)
                        r = subprocess.run([mp4, os.path.join(src, e), codec, d],
                                           capture_output=True, text=True)
                        if r.returncode != 0:
                            sys.exit(f"bench_export: bench_mp4 failed: {r.stderr.strip()}")
                        j = json.loads(r.stdout)
                        frames += j["frames"]
                        secs += j["seconds"]
                        shutil.rmtree(d)
                    fps = frames / secs
                results[(kind, codec)].append(fps)
                print(f"round {k + 1} {kind} {codec}: {frames} camera frames, {fps:.1f} frames/s",
                      flush=True)
        print(f"\ncamera frames per second, {a.cameras}, median of {a.rounds} rounds [min..max]")
        print("| codec | export (all of it) | encoder alone | export / encoder |")
        print("|---|---|---|---|")
        for codec in ("av1", "h264"):
            ex, en = results[("export", codec)], results[("encoder", codec)]
            me, mn = statistics.median(ex), statistics.median(en)
            print(f"| {codec} | {me:.1f} [{min(ex):.1f}..{max(ex):.1f}] | {mn:.1f} "
                  f"[{min(en):.1f}..{max(en):.1f}] | {me / mn:.2f} |")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
