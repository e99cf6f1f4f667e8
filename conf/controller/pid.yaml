# The paper's PID with filter, MATLAB parallel form, auto-tuned gains; runs every simulator step.
name: pid
kind: pid
Kp: 0.3631
Ki: 0.0045
Kd: -1.72
N: 0.0114
dt: ${sim.dt}
saturate: false      # output clipping to [u_min, u_max]; off as in the paper
anti_windup: true    # clamping, when saturate is on
u_min: 0.0
u_max: 100.0
