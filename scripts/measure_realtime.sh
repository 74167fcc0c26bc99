#!/bin/sh
# The real-time figures of the README ("Holding a deadline", "Wall-clock hardware-in-the-loop"), in one go.
# Run from the repository root on a quiet machine:  sh scripts/measure_realtime.sh [DURATION_S]   (default 60)

# Expected run time at 60 s per HIL run: ~20 min (11 HIL runs of 60 s + start-up ~15-25 s each,
# the benches ~4 min;
# at 1 ms the 1 ms policy, pid and model run). Figures land in $OUT/summary.txt.
set -u
D=${1:-60}
OUT=${OUT:-out/realtime}
PY=${PY:-.venv/bin/python}
export PYTHONPATH=${PYTHONPATH:-$(pwd)}
mkdir -p "$OUT"
S="$OUT/summary.txt"
echo "quiet re-measurement $(date -u) load $(cut -d' ' -f1-3 /proc/loadavg) on $(nproc) CPUs; sched_rt_runtime_us $(cat /proc/sys/kernel/sched_rt_runtime_us)" > "$S"
fast="--period-ms 1 --fps 1000 --camera-size 320x240"
run() {   # name, then the hil arguments
  name=$1; shift
  echo "== $name: pentabot hil $* --realtime --duration-s $D" | tee -a "$S"
  $PY -m pentabot.cli hil "$@" --realtime --duration-s "$D" --out "$OUT/$name" > "$OUT/$name.log" 2>&1
  grep -E "^hil:|deadline misses|command interval|cycle work|exposure -> PWM|link round trip|  ball|simavr:|cpu budget|the host used" "$OUT/$name.log" \
    | grep -v "note: realtime: the host" | sed 's/^/  /' >> "$S"
}
# the machine's own floor first (a loop that only sleeps to 1 ms deadlines, SCHED_FIFO)
echo "== bench jitter --realtime --duration-s 10" >> "$S"
$PY -m pentabot.cli bench jitter --realtime --duration-s 10 >> "$S" 2>&1
for c in pid model; do
  echo "== bench control --controller $c (this tree)" >> "$S"
  $PY -m pentabot.cli bench control --scenario 2d --controller $c --switches 4 --dwell-s 2 --no-figure --out "$OUT/bc" | grep "controller compute" >> "$S"
done
$PY -m pentabot.cli bench field --points 3 --n 256 --repeats 5 | tail -3 >> "$S"
run e10      # 10 ms, 100 fps, the shipped policy, emulator
run s10      --board simavr
run e10rob   --controller pentabot/policies/pentabot2d_robust.onnx
run s10rob   --board simavr --controller pentabot/policies/pentabot2d_robust.onnx
run e1pol    $fast                  # 1 ms, the 1 ms policy (pentabot2d_1ms, hil's default at 1 ms)
run s1pol    --board simavr $fast
run e1pid    $fast --controller pid
run e1model  $fast --controller model
run s1pid    --board simavr $fast --controller pid
run s1model  --board simavr $fast --controller model
run e10busy  --busy 2
echo "done $(date -u)" >> "$S"
cat "$S"
for sc in 2d 3d; do
  echo "== bench latency $sc paced 1 ms" >> "$S"
  $PY -m pentabot.cli bench latency --scenario $sc --realtime --cycles 3000 --period-ms 1 >> "$S" 2>&1
  echo "== bench latency $sc back to back" >> "$S"
  $PY -m pentabot.cli bench latency --scenario $sc --realtime --cycles 3000 --period-ms 0 >> "$S" 2>&1
done
echo "done2 $(date -u)" >> "$S"
