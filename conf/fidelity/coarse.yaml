# @package model.net.physics.fidelity
# A coarse prior: derivatives 40 % low, thrust 30 % low, inertia 30 % high; the scales the
# issue names as an example of a user's first prior for a real aircraft.
name: coarse
aero_derivative_scale: 0.6   # every aerodynamic coefficient but CL_0, CD_0, Cm_0
thrust_scale: 0.7            # thrust_0/throttle/throttle2/airspeed fit (prop torque follows)
inertia_scale: 1.3           # the whole inertia tensor
