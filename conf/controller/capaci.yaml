# The paper's PID plus di Capaci & Scali's two-move stiction compensation once the loop is at rest
# (valve_torchrl/controllers/capaci.py documents the readings: rest detection, hold, release).
name: capaci
kind: capaci
# PID part: the paper's auto-tuned gains, run every simulator step as controller=pid does, but no
# faster than 10 Hz: its rest logic is stepped one sample at a time, and at Expt-4's h = 1 ms that
# would be 2 million Python steps (the law is the same, sampled at 0.1 s there).
Kp: 0.3631
Ki: 0.0045
Kd: -1.72
N: 0.0114
dt: ${max:${sim.dt},0.1}
saturate: false
anti_windup: true
u_min: 0.0
u_max: 100.0
# Compensator
fS_hat: ${valve.fS}  # static-friction estimate, % (default: exact)
fD_hat: ${valve.fD}  # dynamic-friction estimate, %
k_hat: ${plant.k}    # process-gain estimate, flow per %: x_ss_hat = r_seen / k_hat (default: exact; 1 on Gp)
a: 2.0               # first move = a * fS_hat; a > 2 - fD/fS (1.58) lands exactly from any stuck start
rest_window_s: 20.0  # at rest: the flow moved less than rest_tol over this window (multiple of dt)
rest_tol: 0.05       # flow units
e_tol: 0.5           # compensate only if |e| > e_tol at rest, flow units
release_tol: 2.0     # hold until |r change| > release_tol or |e| > |e at compensation| + release_tol
