#!/usr/bin/env python3
"""What crash-safe recording (HDF5 SWMR, a flush point every 0.25 s) costs the tick, against
recording written whole at the end (record.durable false), six cameras.

    /usr/bin/python3 tests/bench/bench_recording.py build/bin [--rounds 5] [--ticks 200]
        [--size 480x640] [--backend sim]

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


def run(exe, workdir, durable, ticks, size, backend, n):
    h, w = (int(x) for x in size.split("x"))
    out = workdir / f"{'durable' if durable else 'whole'}_{n}"
    cfg = {
        "backend": backend,
        "task": "peg_insertion",
        "seed": 1,
        "ticks": ticks,
        "controller": {"type": "wave", "amplitude": 0.2},
        "cameras": {"render": True, "width": w, "height": h},
        "record": {"episode": str(out / "episode.hdf5"), "durable": durable},
        "out": str(out),
    }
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
    return {
        "record p50": s["record"]["p50_us"],
        "record p99": s["record"]["p99_us"],
        "tick p50": s["tick_work"]["p50_us"],
        "tick p99": s["tick_work"]["p99_us"],
        "writer per tick": j["episode_ms_per_tick"]["hdf5_write_thread"] * 1e3,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bin", help="folder with avaloha (build/bin)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--ticks", type=int, default=200)
    ap.add_argument("--size", default="480x640", help="HEIGHTxWIDTH of the six cameras")
    ap.add_argument("--backend", default="sim")
    o = ap.parse_args()
    exe = pathlib.Path(o.bin) / "avaloha"
    if not exe.exists():
        sys.exit(f"bench_recording: no {exe}; build it first (ninja -C build avaloha)")
    if o.rounds < 3:
        sys.exit("bench_recording: --rounds must be at least 3 (a single sample proves nothing)")
    results = {True: [], False: []}
    with tempfile.TemporaryDirectory(prefix="avaloha_bench_recording_") as d:
        for r in range(o.rounds):
            for durable in (True, False):
                results[durable].append(run(exe, pathlib.Path(d), durable, o.ticks, o.size,
                                            o.backend, r))
            print(f"round {r + 1}/{o.rounds} done", file=sys.stderr)
    keys = list(results[True][0].keys())
    print(f"{o.rounds} rounds, {o.ticks} ticks, six cameras {o.size}, backend {o.backend}")
    print(f"{'':16} {'durable (us)':>22} {'whole (us)':>22} {'ratio':>7}")
    for k in keys:
        a = [x[k] for x in results[True]]
        b = [x[k] for x in results[False]]
        ma, mb = statistics.median(a), statistics.median(b)
        unit = 1.0
        print(f"{k:16} {ma * unit:9.1f} ({min(a):7.1f}..{max(a):7.1f}) "
              f"{mb * unit:9.1f} ({min(b):7.1f}..{max(b):7.1f}) {ma / mb if mb else 0:7.2f}")


if __name__ == "__main__":
    main()
