#!/usr/bin/env python3
"""What recording costs the tick, six cameras: crash-safe HDF5 (SWMR, a flush point every
0.25 s) against HDF5 written whole at the end (record.durable false); or, with --compare lerobot,
a LeRobot v3.0 dataset written live (H.264 encoders, one thread a camera) against crash-safe HDF5
and against no recording at all, at 50 Hz (period 20 ms), with the episode's end -> saved.

    /usr/bin/python3 tests/bench/bench_recording.py build/bin [--rounds 5] [--ticks 200]
        [--size 480x640] [--backend sim] [--compare durable|lerobot]

Each round runs `avaloha run` once per mode, in turn (interleaved: a noisy neighbour slows a
round, not one mode): the wave controller on the simulation, six rendered cameras, an episode
recorded. The table gives, per mode, the median over the rounds of each run's p50 and p99 of the
tick's record stage (the copy into the writer's queue, and the wait for a free slot in lockstep)
and of the whole tick's work, the writer thread's ms per tick (HDF5, compression, flushes), with
the spread (min..max over rounds) and durable / whole as a ratio."""
import argparse
import json
import pathlib
import statistics
import subprocess
import sys
import tempfile


def run(exe, workdir, mode, ticks, size, backend, n, period_ms):
    h, w = (int(x) for x in size.split("x"))
    out = workdir / f"{mode}_{n}"
    cfg = {
        "backend": backend,
        "task": "peg_insertion",
        "seed": 1,
        "ticks": ticks,
        "controller": {"type": "wave", "amplitude": 0.2},
        "cameras": {"render": True, "width": w, "height": h},
        "out": str(out),
    }
    if period_ms:
        cfg["period_ms"] = period_ms
    if mode in ("durable", "whole"):
        cfg["record"] = {"episode": str(out / "episode.hdf5"), "durable": mode == "durable"}
    elif mode == "lerobot":
        cfg["record"] = {"format": "lerobot", "episode": str(out / "dataset")}
    out.mkdir(parents=True)
    (out / "run.json").write_text(json.dumps(cfg))
    p = subprocess.run([str(exe), "run", "--json", "--config", str(out / "run.json")],
                       capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"bench_recording: avaloha run failed ({p.returncode}):\n{p.stdout}{p.stderr}")
    j = json.loads(p.stdout[p.stdout.find("{"):])
    for f in out.glob("episode*"):
        f.unlink()  # ~300 MB a run at 480x640: not the disk's to keep
    s = j["stages"]
    writer = j.get("episode_ms_per_tick", {})
    return {
        "record p50": s["record"]["p50_us"],
        "record p99": s["record"]["p99_us"],
        "tick p50": s["tick_work"]["p50_us"],
        "tick p99": s["tick_work"]["p99_us"],
        # The writer threads' time per tick (gzip + HDF5, or the six encoders summed).
        "writer per tick": (writer.get("hdf5_write_thread") or writer.get("encode_threads") or 0)
        * 1e3,
        "end -> saved": j.get("episode", {}).get("saved_s", 0) * 1e6,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bin", help="folder with avaloha (build/bin)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--ticks", type=int, default=200)
    ap.add_argument("--size", default="480x640", help="HEIGHTxWIDTH of the six cameras")
    ap.add_argument("--backend", default="sim")
    ap.add_argument("--compare", choices=["durable", "lerobot"], default="durable")
    o = ap.parse_args()
    exe = pathlib.Path(o.bin) / "avaloha"
    if not exe.exists():
        sys.exit(f"bench_recording: no {exe}; build it first (ninja -C build avaloha)")
    if o.rounds < 3:
        sys.exit("bench_recording: --rounds must be at least 3 (a single sample proves nothing)")
    modes = ["durable", "whole"] if o.compare == "durable" else ["lerobot", "durable", "none"]
    period = 20 if o.compare == "lerobot" else None
    results = {m: [] for m in modes}
    with tempfile.TemporaryDirectory(prefix="avaloha_bench_recording_") as d:
        for r in range(o.rounds):
            for m in modes:
                results[m].append(run(exe, pathlib.Path(d), m, o.ticks, o.size, o.backend, r,
                                      period))
            print(f"round {r + 1}/{o.rounds} done", file=sys.stderr)
    keys = list(results[modes[0]][0].keys())
    print(f"{o.rounds} rounds, {o.ticks} ticks, six cameras {o.size}, backend {o.backend}"
          + (f", period {period} ms" if period else ""))
    head = "".join(f"{m + ' (us)':>24}" for m in modes)
    print(f"{'':16}{head} {'ratio ' + modes[0] + '/' + modes[1]:>18}")
    for k in keys:
        cells, med = "", []
        for m in modes:
            v = [x[k] for x in results[m]]
            med.append(statistics.median(v))
            cells += f" {med[-1]:9.1f} ({min(v):7.1f}..{max(v):7.1f})"
        print(f"{k:16}{cells} {med[0] / med[1] if med[1] else 0:18.2f}")


if __name__ == "__main__":
    main()
