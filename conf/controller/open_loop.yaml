# A constant valve command, % open (controller.u=U).
name: open_loop
kind: open_loop
u: 50.0
dt: ${sim.dt}
