#!/usr/bin/env bash
# The GPU benchmarks on a bare GPU machine that has JAX but no MuJoCo/MJX/Brax: install the wheel
# kit from .whl/ (copied there beforehand), then time MJX physics and the tracking env.
#   on the full-stack machine first:  make all TASK=.. HAND=..  (for references)  and
#     .venv/bin/regrind-scene --all --out-dir runs/bench --no-visual --force
#     for p in runs/bench/*/; do cp runs/$(basename $p)/reference.npz $p 2>/dev/null; done
#   then on the GPU machine, from the repo root:  bash benchmarks/gpu_run.sh [pairs...]
# Results: benchmarks/results/mjx_physics_<card>.json and env_<card>.json (merged per scene).
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl
export PYTHONPATH=$PWD:/tmp/site PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
export XLA_FLAGS=--xla_gpu_triton_gemm_any=true JAX_COMPILATION_CACHE_DIR=/tmp/jax_cache
pairs=("${@:-scissors-leap screwdriver-leap scissors-wuji screwdriver-wuji}")
read -r -a pairs <<<"${pairs[*]}"
scenes=()
for p in "${pairs[@]}"; do scenes+=("runs/bench/$p/scene.xml"); done
python3 benchmarks/bench_mjx_physics.py --scenes "${scenes[@]}"
python3 benchmarks/bench_env.py --runs runs/bench --pairs "${pairs[@]}"
