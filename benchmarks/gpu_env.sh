# Source from the repo root on a bare GPU machine (JAX, no MuJoCo/MJX/Brax): installs the wheel kit
# that was copied to .whl/ (../shared/gpu/prepare.sh) into /tmp/site and sets the XLA/JAX variables.
# (once per machine: scripts started side by side after a first one has sourced this skip it)
if [[ ! -f /tmp/site/.regrind-kit ]]; then
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl
  touch /tmp/site/.regrind-kit
fi
export PYTHONPATH=$PWD:/tmp/site PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
# the compilation cache lives in the checkout (git-ignored) so a later machine can be handed it
export XLA_FLAGS=--xla_gpu_triton_gemm_any=true JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-$PWD/.jax_cache}
