# @package model.net.physics
# Compact c172x physics prior f_phys (SPEC §3): 6-DoF rigid body + linear aerodynamics near cruise.
# Source: JSBSim 1.2.4 aircraft/c172x/c172x.xml (read, never copied), engine/eng_io320.xml and
# engine/prop_75in2f.xml. Cruise point: 1000 m, 100 kt trim (alpha 1.06 deg, elevator 4.8 deg,
# throttle 0.747); the linearisation holds over the data's 90-110 kt (alpha 0.4-1.7 deg).
# Aerodynamic coefficients: dimensionless, per rad; rate terms per unit p b/2V, q c/2V, r b/2V.
# docs/physics.md explains each choice and the measured accuracy.
_target_: ustar.physics.C172Prior
trainable: false                 # true: the aero + thrust coefficients become nn.Parameters

# --- mass properties: JSBSim inertia/* at the nominal loading
#     (empty 1454 lb + 6 point masses + 2 full tanks)
mass_kg: 1124.909                # inertia/mass-slugs 77.0808 slug (2480 lb)
# inertia/i??-slugs_ft2 as JSBSim's J: [[ixx, -ixy, ixz], [-ixy, iyy, -iyz], [ixz, -iyz, izz]]
inertia_kgm2:
  - [2841.435, -14.618, 18.378]  # ixx 2095.73, ixy 10.78, ixz 13.55 slug ft^2 (signs checked
  - [-14.618, 2040.522, 5.396]   #   against accelerations/pdot..rdot: 3e-5 rad/s^2)
  - [18.378, 5.396, 4271.422]    # iyy 1505.01, iyz -3.98, izz 3150.44 slug ft^2

# --- geometry: <metrics>
wing_area_m2: 16.1651            # <wingarea> 174.0 ft^2
wing_span_m: 10.9728             # <wingspan> 36.0 ft
chord_m: 1.49352                 # <chord> 4.9 ft
# Offsets from the CG (inertia/cg-{x,y,z}-in = 45.490, 4.227, 35.427 in, structural frame x aft,
# z up) converted to body axes (x fwd, y right, z down). The 80 lb PesticideBomb at y = 144 in
# puts the CG 4.2 in right of the centre line.
aero_rp_offset_m: [0.058154, -0.107376, -0.608914]   # AERORP (43.2, 0, 59.4) in
thrust_offset_m: [2.113014, -0.107376, 0.224206]     # thruster <location> (-37.7, 0, 26.6) in
gravity_mps2: 9.80665            # standard g; JSBSim's effective g at 45 deg, 1000 m: 9.803

# --- flight-control path: <flight_control name="c172">
surface_gain_rad_per_deg: 0.01745   # <gain> of every aerosurface_scale
# the elevator input is fcs/pitch-trim-sum = fcs/elevator-cmd-norm + fcs/pitch-trim-cmd-norm
elevator_range_deg: [-28.0, 23.0]   # fcs/elevator-control <range>
elevator_bias_rad: 0.002            # fcs/elevator-actuator <bias>
elevator_limit_rad: 0.34            # fcs/elevator-actuator <clipto> +-0.34
aileron_range_deg: [-20.0, 15.0]    # fcs/left- and right-aileron-control <range> (right gets -cmd)
aileron_limits_rad: [-0.35, 0.26]   # aileron actuators <clipto>; effective = (left - right) / 2
rudder_range_deg: [-16.0, 16.0]     # fcs/rudder-control <range>

# --- air density: ISA troposphere at a fixed altitude (the data fly within about 70 m of 1000 m)
density_altitude_m: 1000.0
density_follows_pos_d: false     # true: altitude = density_altitude_m - pos_d (not invariant)
isa_sea_level_density_kgm3: 1.225
isa_sea_level_temperature_K: 288.15
isa_lapse_rate_K_per_m: 0.0065
isa_gas_constant_J_per_kgK: 287.053
isa_gravity_mps2: 9.80665        # -> 1.11166 kg/m^3 at 1000 m; JSBSim atmosphere/rho: 1.111668
min_airspeed_mps: 1.0            # numerical floor on V in p b/2V, ...; the data fly at > 40 m/s

# --- lift: axis LIFT (flaps 0, out of ground effect, aero/stall-hyst-norm 0)
CL_0: 0.25                # CLwbh table at alpha 0.0
CL_alpha: 9.966027        # CLwbh slope (0.73-0.25)/0.09 = 5.333333 (linear on alpha 0..0.09 rad)
                          #   + CLalpha table (times alpha) at flap 0, beta 0, alpha 1 deg: 4.632694
CL_q: 3.9                 # CLq (times q ci2vel)
CL_de: 0.347              # CLDe (times fcs/elevator-pos-rad)
# --- drag: axis DRAG
CD_0: 0.0371894           # CDo 0.032 + CDwbh at alpha 0.0, flap 0: 0.0051894
CD_alpha: 0.316007        # CDwbh secant alpha 0 -> 0.0349066 rad (0.0051894 -> 0.0162201), flap 0
CD_de_abs: 0.06           # CDDe (times fcs/mag-elevator-pos-rad)
CD_beta_abs: 0.17         # CDbeta (times aero/mag-beta-rad)
# --- side force: axis SIDE
CY_beta: -0.309456        # CYb table, linear: -0.108 at beta 0.349 rad
CY_p: -0.037              # CYp
CY_r: 0.21                # CYr
CY_da: -0.05              # CYda (times fcs/effective-aileron-pos)
CY_dr: 0.098              # CYdr (times fcs/rudder-pos-rad)
# --- roll: axis ROLL
Cl_beta: -0.0891117       # Clb table, linear: -0.0311 at beta 0.349 rad
Cl_p: -0.47               # Clp
Cl_r: 0.101532            # Clr table (0.08 at alpha 0, 0.19 at 0.094) at alpha 0.01843 (100 kt)
Cl_da: 0.23               # Clda
Cl_dr: 0.0147             # Cldr
# --- pitch: axis PITCH (Cmadot -5.2 left out: alpha-dot is not a state)
Cm_0: 0.1                 # Cmo
Cm_alpha: -1.8            # Cmalpha
Cm_q: -12.4               # Cmq
Cm_de: -1.28              # Cmde
# --- yaw: axis YAW
Cn_beta: 0.065043         # Cnb table, linear: 0.0227 at beta 0.349 rad
Cn_p: -0.03               # Cnp
Cn_r: -0.099              # Cnr
Cn_da: 0.0053             # Cnda
Cn_dr: -0.043             # Cndr

# --- propeller (fixed pitch, 75 in, IO-320): least-squares fit to JSBSim's steady
# propulsion/engine/thrust-lbs and moments/l-prop-lbsft over 67 trims at 1000 m, 80-120 kt,
# flight-path -4..4 deg (throttle 0.50-0.93, V 41-62 m/s): thrust max error 64 N (rms 18 N),
# roll torque max error 24 N m. T = (rho/rho_ref)(T0 + T1 t + T2 t^2 + Tv V) along body x.
thrust_reference_density_kgm3: 1.111668   # JSBSim atmosphere/rho at 1000 m
thrust_0_N: 999.109                       # fit (see above): constant
thrust_throttle_N: -2473.664               # fit: times fcs/throttle-pos-norm
thrust_throttle2_N: 4521.273               # fit: times throttle^2 (power rises faster than linear)
thrust_airspeed_Ns_per_m: -10.78069         # fit: times true airspeed (C_THRUST falls with J)
# roll torque reaction of the propeller (<sense> -1: rolls right), fit to moments/l-prop-lbsft
prop_roll_moment_0_Nm: 44.556             # fit: constant
prop_roll_moment_per_thrust_m: 0.223344   # fit: times the thrust [N]
