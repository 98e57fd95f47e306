# Training recipe (env side) for this pair: README "Training recipe" says why each value is here.
# Object support: the virtual PD carries the object along the reference and fades per env as its
# episodes succeed (stages/env/support.py); evaluation always runs without it.
support:
  enabled: true
  # start where the fade begins to matter: above 0.3 the blend alone keeps the zero-residual replay
  # within 6 mm (sag 5 mm at 0.3), and the 2 cm success gate lets it fall to ~0.15 with nothing
  # learned (benchmarks/support_levels.py); from 1.0 that stretch took ~90 of ~600 iterations
  start: 0.3
  # a failure raises the level by 15 % of itself (+0.002) rather than by a fixed 0.02: the fixed
  # step held the screwdriver-leap link at 0.08 with 62 % of its episodes succeeding (support.py)
  up: 0.002
  up_scale: 0.15
  # a good episode below 0.05 ends the support (level 0): the screwdriver-leap policy that ran 8 of
  # 8 episodes to the demo's end at its envs' level 0.04 ran none at 0.01 or 0 (support.py)
  zero_below: 0.05
  # only episodes that lifted the scissors themselves lower the level: the hook chain's late
  # starts (the scissors already in the hand) held it at 0.007 while nothing learned the pickup
  pickup_gate: true
# The support's gravity compensation fades with it, so gravity is full from the first step instead
# of the fixed 130k-step ramp (which a 30-GPU-minute budget, ~36k steps per env, never finishes).
curriculum:
  gravity_steps: [0]
  gravity_min: [9.81]
  gravity_max: [9.81]
# end hopeless episodes early: past 6 cm mean keypoint error no episode recovered
termination:
  keypoint_error: 0.06
# reward a normal force on the robot bodies the reference has in contact (stages/env/contacts.py):
# while the support carries the object, the keypoint reward alone never asks for a grip
reward:
  terms:
    contacts: {weight: 1.0}
    # the fingertips where the reference has them in the object's frame: the screwdriver-leap
    # policy kept its tips 2-3 cm off the lying tool until the pickup (the reference: 1-12 mm),
    # which neither the keypoint nor the contact reward had asked it not to (reward.fingertip_error)
    fingertips: {weight: 1.0}
# reference-state starts weighted towards where this env's episodes end early (stages/env/starts.py):
# at this budget uniform starts spend most samples on stretches the policy already tracks
rsi:
  failure_weight: 0.5
# train (and evaluate, deploy) on the reference with its open-loop feedforward (make all builds
# runs/scissors-leap/reference_ff.npz; README "An open-loop feedforward in the reference"): its
# zero residual already carries the scissors through 41 % of randomised episodes where the bare
# reference's carries none, and chain 5 on it reached 100 % at 7 mm in 109 M env steps where
# chain 4 on the bare one reached 12 mm in 97 M (README, Training, "Scissors-leap chain 5")
feedforward:
  train_on: true
