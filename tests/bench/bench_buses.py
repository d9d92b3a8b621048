#!/usr/bin/python3
"""Benchmark: the tick's bus stage and the operator's input -> bus latency on hil, with the
buses exchanged one after another (the old loop) or in parallel (one worker per bus), at 50 and
200 Hz, with three buses (the teleop trace on the AV arm) and five (plus the leader arms).

Every variant runs once per round, in an interleaved order that rotates each round, so a busy
minute on this shared machine lands on every variant alike. Prints each round, then per variant
the median of the rounds' figures with their spread (min..max) next to the reference, as a ratio:
the bus stage against the slowest bus's wire time (what parallel buses can reach) and the sum of
the wires (what one after another cannot beat), input -> bus against the targets of issue 33
(p50 2 ms, p99 5 ms; p50 and p99 are upper bin edges of 12 % bins, the mean is exact). Then the wire: bytes per exchange and per bus, and the share of each rate's
period the wire takes.

  /usr/bin/python3 tests/bench/bench_buses.py build/bin [--rounds 3] [--seconds 6] [--rates 50,200]
      [--json FILE]
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CONFIGS = {3: "tools/configs/bench_teleop_hil.json", 5: "tools/configs/bench_teleop_hil_5bus.json"}
ROWS = {
    "input_p50": ("input received -> bus written", "p50_us"),
    "input_p99": ("input received -> bus written", "p99_us"),
    "input_mean": ("input received -> bus written", "mean_us"),
    "latch_p99": ("latch -> bus written", "p99_us"),
    "bus_p50": ("bus stage: all arms read", "p50_us"),
    "bus_p99": ("bus stage: all arms read", "p99_us"),
    "bus_mean": ("bus stage: all arms read", "mean_us"),
    "write_p99": ("bus stage: all arms written", "p99_us"),
    "work_p99": ("tick work", "p99_us"),
    "jitter_p99": ("jitter", "p99_us"),
}


def run(bin_dir, buses, parallel, rate, seconds, scratch):
    with open(os.path.join(ROOT, CONFIGS[buses])) as f:
        cfg = json.load(f)
    cfg["parallel_buses"] = parallel
    cfg.pop("record", None)  # the recorder's disk is not what this measures
    name = f"b{buses}_{'par' if parallel else 'ser'}_{rate}"
    path = os.path.join(scratch, name + ".json")
    with open(path, "w") as f:
        json.dump(cfg, f)
    out = os.path.join(scratch, name)
    r = subprocess.run([os.path.join(bin_dir, "avaloha"), "bench", "--config", path,
                        "--duration-s", str(seconds), "--rate-hz", str(rate), "--out", out,
                        "--json"], cwd=ROOT, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"bench_buses: {name} failed ({r.returncode}): {r.stderr.strip()[-400:]}")
    with open(os.path.join(out, "bench.json")) as f:
        rep = json.load(f)
    rows = {row["stage"]: row for row in rep["bench"]["rows"]}
    fig = {k: rows[s][col] / 1e3 if s in rows else float("nan") for k, (s, col) in ROWS.items()}
    fig["overruns"] = rep["overruns"]
    fig["late_exchanges"] = rep["safety"]["late_exchanges"]
    fig["ticks"] = rep["ticks"]
    fig["workers"] = rep["bench"]["bus_workers"]
    return fig, rep["bench"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("bin", help="the build's bin folder (avaloha, avaloha-firmware-sim)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=6)
    ap.add_argument("--rates", default="50,200", help="tick rates in Hz, comma-separated")
    ap.add_argument("--json", help="write every round's figures here")
    a = ap.parse_args()
    if a.rounds < 1 or a.seconds <= 0:
        sys.exit("bench_buses: --rounds must be >= 1 and --seconds > 0")
    try:
        rates = [int(x) for x in a.rates.split(",")]
    except ValueError:
        sys.exit(f"bench_buses: --rates '{a.rates}': whole numbers of Hz, e.g. 50,200")
    if any(r < 1 or r > 2000 for r in rates):
        sys.exit("bench_buses: --rates: each between 1 and 2000 Hz")
    variants = [(b, p, r) for b in (3, 5) for r in rates for p in (False, True)]
    results = {v: [] for v in variants}
    wire = {}
    with tempfile.TemporaryDirectory(prefix="bench_buses_") as scratch:
        for k in range(a.rounds):
            order = variants[k % len(variants):] + variants[:k % len(variants)]
            for v in order:
                fig, bench = run(a.bin, *v, a.seconds, scratch)
                results[v].append(fig)
                wire[v[0]] = bench
                print(f"round {k + 1} {label(v)}: input->bus p50 {fig['input_p50']:.2f} p99 "
                      f"{fig['input_p99']:.2f} ms, bus stage p50 {fig['bus_p50']:.2f} p99 "
                      f"{fig['bus_p99']:.2f} ms, overruns {fig['overruns']}/{fig['ticks']}, "
                      f"late {fig['late_exchanges']}", flush=True)

    def med(v, key):
        xs = [f[key] for f in results[v]]
        return statistics.median(xs), min(xs), max(xs)

    def cell(v, key, ref=None):
        m, lo, hi = med(v, key)
        s = f"{m:.2f} [{lo:.2f}..{hi:.2f}]"
        return s + (f" | {ref:.2f} | x{m / ref:.2f}" if ref else "")

    print("\nmedian [min..max] over the rounds, ms; reference; median / reference")
    print("| buses | rate | loop | stage | median [spread] | reference | ratio |")
    print("|---|---|---|---|---|---|---|")
    for v in variants:
        b, p, r = v
        w = wire[b]
        slow, total = w["wire_read_slowest_us"] / 1e3, w["wire_read_sum_us"] / 1e3
        loop = "parallel" if p else "one after another"
        head = f"| {b} | {r} Hz | {loop} |"
        print(f"{head} input received -> bus written p50 | {cell(v, 'input_p50', 2.0)} |")
        print(f"{head} input received -> bus written p99 | {cell(v, 'input_p99', 5.0)} |")
        print(f"{head} input received -> bus written mean | {cell(v, 'input_mean', 2.0)} |")
        print(f"{head} latch -> bus written p99 | {cell(v, 'latch_p99', 1000.0 / r)} |")
        print(f"{head} bus stage (all reads) mean | {cell(v, 'bus_mean', slow)} |")
        print(f"{head} bus stage (all reads) p99 | {cell(v, 'bus_p99', slow)} |")
        print(f"{head} bus stage vs the sum of wires, mean | {cell(v, 'bus_mean', total)} |")
        print(f"{head} tick work p99 | {cell(v, 'work_p99', 1000.0 / r)} |")
        print(f"{head} jitter p99 | {cell(v, 'jitter_p99', 1000.0 / r)} |")
        ov = [f["overruns"] for f in results[v]]
        late = [f["late_exchanges"] for f in results[v]]
        ticks = results[v][0]["ticks"]
        print(f"{head} overruns / late exchanges of {ticks} ticks | {statistics.median(ov):g} "
              f"[{min(ov)}..{max(ov)}] / {statistics.median(late):g} [{min(late)}..{max(late)}] | 0 | |")

    print("\nthe wire at 1 Mbps (10 bits a byte), per exchange and bus, and its share of a period")
    print("| buses | arm | read bytes | write bytes | read + write | 50 Hz | 100 Hz | 200 Hz | 333 Hz |")
    print("|---|---|---|---|---|---|---|---|---|")
    for b in sorted(wire):
        for arm in wire[b]["wire"]:
            both = (arm["read_wire_us"] + arm["write_wire_us"]) / 1e3
            shares = " | ".join(f"{both / (1000.0 / r):.0%}" for r in (50, 100, 200, 333))
            print(f"| {b} | {arm['arm']} | {arm['read_bytes']} | {arm['write_bytes']} | "
                  f"{both:.2f} ms | {shares} |")
        w = wire[b]
        total = (w["wire_read_sum_us"] + w["wire_write_sum_us"]) / 1e3
        slow = (w["wire_read_slowest_us"] + w["wire_write_slowest_us"]) / 1e3
        print(f"| {b} | all, one after another | | | {total:.2f} ms | "
              + " | ".join(f"{total / (1000.0 / r):.0%}" for r in (50, 100, 200, 333)) + " |")
        print(f"| {b} | all, in parallel (slowest bus) | | | {slow:.2f} ms | "
              + " | ".join(f"{slow / (1000.0 / r):.0%}" for r in (50, 100, 200, 333)) + " |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({label(v): results[v] for v in variants}, f, indent=1)


def label(v):
    b, p, r = v
    return f"{b} buses {r} Hz {'parallel' if p else 'serial'}"


if __name__ == "__main__":
    main()
