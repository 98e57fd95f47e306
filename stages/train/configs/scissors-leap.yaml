# Training recipe (PPO side) for this pair: README "Training recipe" says why each value is here.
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
# exploration std 0.2 on every action at the start: +-0.06 rad of finger, 8 mm / 0.05 rad of wrist
# noise per policy step (brax's default ~0.7 shakes a fingertip grip loose: 0.2 rad, 2.8 cm)
init_action_std: 0.2
log_training_metrics: true
training_metrics_steps: 4000000
num_evals: 61
num_eval_envs: 128
