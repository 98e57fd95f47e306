# Training recipe (env side) for this pair: the LEAP recipe's levers (stages/env/configs/<task>-leap.yaml;
# README "Training recipe per pair" says why each is here), with the hand-specific values changed only
# where a comment says why. What is WUJI's whatever the recipe stays in assets/hands/wuji/hand.yaml
# `env`: MJX solver 6/12 (the 1x objects' small inertia), action L2 0.5, the fingertip-table
# termination at 10 N, robot friction x0.5-1.5, no finger offset; its tools are the real ones at 1x
# (object_scale 1.0, steel blades/shaft and plastic, object.yaml's densities: scissors 77 g, screwdriver
# 104 g), not LEAP's PLA prints at 2x / 1.5x.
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
  # only episodes that lifted the scissors themselves lower the level (LEAP's scissors recipe)
  pickup_gate: true
# The support's gravity compensation fades with it, so gravity is full from the first step instead
# of the fixed 130k-step ramp (which a 30-GPU-minute budget, ~36k steps per env, never finishes).
curriculum:
  gravity_steps: [0]
  gravity_min: [9.81]
  gravity_max: [9.81]
# end hopeless episodes early at 6 cm mean keypoint error, as for LEAP: once the object is dropped
# the error is its position error, the same metres at 1x as at 2x (README diagnosis: WUJI's
# zero-residual replays end as LEAP's do)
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
# WUJI: finger residual +-0.3 rad, LEAP's (hand.yaml's 0.25 is the env's generic default). WUJI's
# finger ranges (1.4 rad abduction, 2.2-3.1 rad flexion) are about LEAP's (2.1, 2.4-3.2), so the
# same residual is the same share of them; with the vendor servos' kp of 0.18-0.69 N m/rad the
# residual, not the force limit, bounds the squeeze (0.05-0.2 N m at 0.3 rad); and in the grip
# search the best constant offsets within +-0.3 rad lift the screwdriver 19 cm and carry it further
# (40 mm mean error from the pickup to the demo's end, benchmarks/results/diagnose_grip_wuji.json)
# than within +-0.25 (261 mm, diagnose_grip_wuji_bound025.json), which drop it sooner.
action:
  alpha_finger: 0.3
