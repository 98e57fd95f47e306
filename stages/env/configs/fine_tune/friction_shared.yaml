# A fine-tune's extra randomisation for contact friction that sysid cannot identify (its replays run
# the hand in free air): one factor per env on every geom's friction, on top of the per-geom draws.
# The sim-to-sim gap's x0.7 lies inside it; the shipped screwdriver-leap policy holds on down to x0.8
# and drops the tool at x0.7 (README "Sim-to-sim transfer"). Pass it after the recipe and sysid's
# overrides: make sim2sim S2S_ENV_CONFIG=stages/env/configs/fine_tune/friction_shared.yaml
randomize:
  friction_all: [0.6, 1.1]
