# @package model.net.physics.fidelity
# A moderately wrong prior: derivatives 20 % low (e.g. handbook estimates for a similar
# airframe), thrust 10 % low, inertia 10 % high (a rough mass-properties estimate).
name: moderate
aero_derivative_scale: 0.8   # every aerodynamic coefficient but CL_0, CD_0, Cm_0
thrust_scale: 0.9            # thrust_0/throttle/throttle2/airspeed fit (prop torque follows)
inertia_scale: 1.1           # the whole inertia tensor
