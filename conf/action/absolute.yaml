# The paper's action: u = 50 (a + 1) % open, the actor's tanh output mapped to the travel
# (SPEC section 2; controllers/actions.py).
defaults:
  - base_action
  - _self_
name: absolute
kind: absolute
delta_max: null
tau_c: null
