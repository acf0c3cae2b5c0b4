# @package model.net.physics.fidelity
# python train.py experiment=E5 fidelity=moderate|coarse: a deliberately degraded physics prior
# (issue #15, docs/physics.md "Prior fidelity"): how much a wrong prior hurts, and how much of
# it the residual recovers. exact (= no fidelity= at all) is the prior as the file gives it, a
# careful linearisation of c172x's own tables. Variants without a prior (E2, E6) refuse it.
name: exact
aero_derivative_scale: 1.0   # every aerodynamic coefficient but CL_0, CD_0, Cm_0
thrust_scale: 1.0            # thrust_0/throttle/throttle2/airspeed fit (prop torque follows)
inertia_scale: 1.0           # the whole inertia tensor
