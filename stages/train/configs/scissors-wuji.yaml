# Training recipe (PPO side) for this pair: the LEAP recipe (stages/train/configs/<task>-leap.yaml;
# README "Training recipe per pair"), every value the same: no PPO setting is hand-specific. The
# 20-DoF hand has 26 actions (LEAP 22) and its env runs at ~64k (scissors) / ~84k (screwdriver)
# policy steps/s on one H100 (LEAP ~115k), so the 150 M steps take ~1.4-1.8x as long.
num_timesteps: 150000000
num_envs: 4096
unroll_length: 24
batch_size: 1024
num_minibatches: 4
num_updates_per_batch: 5
learning_rate: 0.001
learning_rate_schedule: ADAPTIVE_KL
desired_kl: 0.01
entropy_cost: 0.002
discounting: 0.99
activation: elu
zero_init_actor_mean: true
# exploration std 0.2 on every action at the start: with the recipe's +-0.3 rad finger residual
# +-0.06 rad of finger (as LEAP), 8 mm / 0.05 rad of wrist noise per policy step
init_action_std: 0.2
log_training_metrics: true
training_metrics_steps: 4000000
num_evals: 61
num_eval_envs: 128
