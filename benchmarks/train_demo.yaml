# A budget run on one GPU (benchmarks/bench_train.py): the curricula ramp 30x faster than the
# published schedule (full gravity by 3,900 steps per env), so minutes of training see them.
env:
  curriculum:
    time_scale: 0.03
ppo:
  num_timesteps: 60000000
  num_evals: 31
  num_eval_envs: 256
