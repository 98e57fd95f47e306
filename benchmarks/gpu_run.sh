#!/usr/bin/env bash
# The GPU benchmarks on a bare GPU machine that has JAX but no MuJoCo/MJX/Brax.
#   on the full-stack machine first:  bash benchmarks/gpu_wheels.sh; make all TASK=.. HAND=..  (references); then
#     .venv/bin/regrind-scene --all --out-dir runs/bench --no-visual --force
#     for p in runs/bench/*/; do cp runs/$(basename $p)/reference.npz $p 2>/dev/null; done
#   then on the GPU machine, from the repo root:  bash benchmarks/gpu_run.sh [pairs...]
# The physics and env benchmarks run as parallel processes: each compiles on its own CPU cores
# and takes the accelerator lock (benchmarks/gpu_lock.py) only to execute its timed work.
# Results: benchmarks/results/mjx_physics_<card>.json and env_<card>.json (merged per scene);
# logs: benchmarks/results/logs/.
set -euo pipefail
cd "$(dirname "$0")/.."
source benchmarks/gpu_env.sh
pairs=("${@:-scissors-leap screwdriver-leap scissors-wuji screwdriver-wuji}")
read -r -a pairs <<<"${pairs[*]}"
logs=benchmarks/results/logs
mkdir -p "$logs"
pids=()
for p in "${pairs[@]}"; do
  python3 benchmarks/bench_mjx_physics.py --scenes "runs/bench/$p/scene.xml" --out "$logs/physics_$p.json" \
    >"$logs/physics_$p.log" 2>&1 &
  pids+=($!)
  python3 benchmarks/bench_env.py --runs runs/bench --pairs "$p" --out "$logs/env_$p.json" >"$logs/env_$p.log" 2>&1 &
  pids+=($!)
done
status=0
for pid in "${pids[@]}"; do wait "$pid" || status=1; done
python3 benchmarks/merge_results.py "$logs"/physics_*.json "$logs"/env_*.json
exit $status
