# Electrical and mechanical parameters of one actuator (seed eq. 5.2, 5.3). SI units.

string name
float64 resistance_ohm       # phase resistance R
float64 inductance_h         # phase inductance L
uint32 pole_pairs            # p (50 for hybrid steppers)
float64 ke_v_s_per_rad       # back-EMF constant
float64 kt_nm_per_a          # torque constant
float64 kd_nm_s_per_rad      # rotor viscous damping
float64 coulomb_friction_nm  # actuator-side Coulomb friction
float64 rotor_inertia_kg_m2  # rotor plus anything rigidly on the shaft (couplers, screws)
float64 supply_voltage_v
float64 current_limit_a      # driver (H-bridge) current limit
# Standard deviations of the fitted values (NaN: not fitted, e.g. nominal or from characterisation)
float64 kt_nm_per_a_std
float64 kd_nm_s_per_rad_std
float64 coulomb_friction_nm_std
