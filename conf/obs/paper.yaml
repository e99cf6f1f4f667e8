# The paper's observation (y, e, int e): flow, error against the reference the agent sees, and
# the error integral run every simulator step (SPEC section 2; controllers/observation.py).
defaults:
  - base_obs
  - _self_
name: paper
kind: paper
k: null
