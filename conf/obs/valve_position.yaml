# (y, e, int e, x): the paper's observation and the valve's stem position, %, as a positioner
# reports it (the position the valve held over the last agent step).
defaults:
  - base_obs
  - _self_
name: valve_position
kind: valve_position
k: null
