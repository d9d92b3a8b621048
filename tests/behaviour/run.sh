#!/bin/bash
# The runs whose output must not change in a change that claims to keep behaviour (issue 30):
# the five tasks' scripted episodes (seeds 0-4, cameras none and 96x128), a hil run, a teleop
# trace and its replay from the recorded inputs, a sim render. Usage:
#   tests/behaviour/run.sh BIN_DIR OUT_DIR   -> OUT_DIR/fingerprint.txt
# then `diff before/fingerprint.txt after/fingerprint.txt` must print nothing.
set -euo pipefail
bin=$(cd "$1" && pwd)
out=$2
rm -rf "$out" && mkdir -p "$out"
out=$(cd "$out" && pwd)
cd "$(dirname "$0")/../.."
av=$bin/avaloha
for task in peg_insertion slot_insertion hook_package pour_test_tube thread_needle; do
  for cams in none 96x128; do
    "$av" collect --task $task --episodes 5 --first-seed 0 --max-attempts 5 --failed mark \
      --cameras $cams --out "$out/collect/$task-$cams" --json > /dev/null
  done
done
# hil: firmware-sim with MuJoCo behind the servos, 250 ticks held.
sed "s#out/run/hil#$out/hil#g" tools/configs/hil_hold.json > "$out/hil.json.in"
"$av" run --config "$out/hil.json.in" > /dev/null
rm -f "$out"/hil/telemetry_*
# teleop: the peg insertion trace, then the same episode from its recorded inputs.
sed "s#out/teleop#$out/teleop#g" tools/configs/teleop_sim_peg.json > "$out/teleop.json.in"
"$av" teleop --config "$out/teleop.json.in" --episode "$out/teleop/trace.hdf5" > /dev/null
"$av" teleop --config "$out/teleop.json.in" --inputs-from "$out/teleop/trace.hdf5" \
  --episode "$out/teleop/replayed.hdf5" > /dev/null
"$av" sim render --task hook_package --seed 3 --width 128 --height 96 --out "$out/render" \
  --steps 20 > /dev/null
rm -f "$out"/*.json.in
/usr/bin/python3 tests/behaviour/fingerprint.py "$out" > "$out/fingerprint.txt"
wc -l < "$out/fingerprint.txt"
