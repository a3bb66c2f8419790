# Mechanical parameters of one cartesian axis. SI units.

string name
float64 moving_mass_kg       # mass the axis accelerates
float64 coulomb_friction_n   # friction offset
float64 viscous_friction_n_s_per_m
float64 gravity_m_s2         # gravity acting along +axis (e.g. -9.81 on a vertical Z), 0 if none
# Standard deviations of the fitted values (NaN: not fitted)
float64 coulomb_friction_n_std
float64 viscous_friction_n_s_per_m_std
