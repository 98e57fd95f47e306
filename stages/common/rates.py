"""The pipeline's fixed rates, written once (import these instead of writing the numbers).

- ``REFERENCE_RATE_HZ``: a reference's frame rate, which is the scene's physics rate: the tracking
  env takes one reference frame per physics step (``PHYSICS_DT`` = its ``sim.dt``; the env refuses
  a reference of another ``meta.rate_hz`` in one line), the retargeter resamples a demo to it and
  deploy replays a reference at it.
- ``MOCAP_RATE_HZ``: the motion-capture rate of the synthetic captures' Motive export and of the
  deploy simulator's mocap stream (an OptiTrack system's usual 120 Hz; a real export states its own
  rate, which the reader uses).
"""

REFERENCE_RATE_HZ = 120.0
PHYSICS_DT = 1.0 / REFERENCE_RATE_HZ
MOCAP_RATE_HZ = 120.0
