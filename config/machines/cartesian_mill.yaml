# Small cartesian mill: 300 x 200 x 100 mm travel, lead screws on every axis, NEMA17-class motors.
# ros__parameters form, so any node takes it with --params-file; motion-control reads the same file.
#
# Sources and reasoning:
# - Screws: 8 mm/rev on X and Y, 4 mm/rev on Z, as the seed's mill (section 5.3.2).
# - Rotor inertia adds the screw (12 mm steel, 400 mm long: 6.4e-6 kg*m^2) and coupler (0.3e-6).
# - Moving masses: the X table 4 kg, the Y saddle with the table 8 kg, the Z head 2 kg (gravity).
# - Friction: sliding screws and preloaded rails, 15-20 N offsets.
# - Work coordinates: machine zero at the centre of the table top, Z down into the work.
/**:
  ros__parameters:
    machine:
      name: cartesian_mill
      demo_job: demo_mill.ngc       # the built-in job of `motion-control run --machine cartesian_mill`
      kinematics: cartesian
      axis_names: [x, y, z]
      actuator_names: [x, y, z]
      rads_per_m: [785.398163397, 785.398163397, 1570.796326795]
      workspace_min_m: [-0.15, -0.10, -0.10]
      workspace_max_m: [0.15, 0.10, 0.10]
      start_position_m: [0.0, 0.0, 0.0]
      gcode:
        # G-code dialect (docs/gcode.md): a code the ingest does not know is refused on a mill.
        unknown_codes: error
      limits:
        # models: per-axis max velocity and acceleration derived from the motor and axis models
        # below, keeping required current within model_margin of what the motors can deliver
        # (seed 7.3.1; `motion-control models limits` prints them). config: give them here as
        # max_velocity_m_s: [0.04, 0.04, 0.02] and max_accel_m_s2: [0.5, 0.5, 0.3].
        source: models
        model_margin: 0.8
        actuator_max_velocity_rad_s: [0.0, 0.0, 0.0]
        actuator_max_accel_rad_s2: [0.0, 0.0, 0.0]
        rapid_velocity_m_s: 0.04
        junction_deviation_m: 0.00002
        square_corner_velocity_m_s: 0.0
        # Optimizing planner: each corner becomes an arc that leaves the corner by at most this
        # (LinuxCNC's G64 P). 0.02 mm is within the usual +-0.05 mm of a small mill's part
        # tolerance with room to spare for tool deflection, and tighter than the printer's.
        blend_tolerance_m: 0.00002
        optimizer_horizon_m: 0.3   # optimizing planner: path per receding horizon, 300 mm, as the seed's mill (5.6.2)
      motors:
        resistance_ohm: [1.5, 1.5, 1.5]
        inductance_h: [0.0030, 0.0030, 0.0030]
        pole_pairs: [50, 50, 50]
        ke_v_s_per_rad: [0.17, 0.17, 0.17]
        kt_nm_per_a: [0.17, 0.17, 0.17]
        kd_nm_s_per_rad: [0.00005, 0.00005, 0.00005]
        coulomb_friction_nm: [0.004, 0.004, 0.004]
        rotor_inertia_kg_m2: [1.21e-5, 1.21e-5, 1.21e-5]
        supply_voltage_v: [24.0, 24.0, 24.0]
        current_limit_a: [2.5, 2.5, 2.5]
        # ^ the driver's limit on its current target (CONFIGURE current_limit_a): the rated current of
        # a 2.5 A class NEMA17, about what a DRV8251A bridge gives (docs/driver-protocol.md 5.2).
        # OVER_CURRENT trips above 1.25 x the limit (3.1 A, driver-protocol.md 9.3): only a fault
        # gets there, as the targets never exceed the limit and near the no-load speed are held to
        # what the supply drives. The simulator's H-bridge limits at 1.3 x the true limit, above it.
      axes:
        moving_mass_kg: [4.0, 8.0, 2.0]
        coulomb_friction_n: [15.0, 20.0, 15.0]
        viscous_friction_n_s_per_m: [50.0, 60.0, 50.0]
        gravity_m_s2: [0.0, 0.0, -9.81]
      # Simulator truth: kt 8% low, friction 30% high, R 5% high (see corexy_printer.yaml).
      true_motors:
        resistance_ohm: [1.575, 1.575, 1.575]
        inductance_h: [0.0030, 0.0030, 0.0030]
        pole_pairs: [50, 50, 50]
        ke_v_s_per_rad: [0.1564, 0.1564, 0.1564]
        kt_nm_per_a: [0.1564, 0.1564, 0.1564]
        kd_nm_s_per_rad: [0.00005, 0.00005, 0.00005]
        coulomb_friction_nm: [0.004, 0.004, 0.004]
        rotor_inertia_kg_m2: [1.21e-5, 1.21e-5, 1.21e-5]
        supply_voltage_v: [24.0, 24.0, 24.0]
        current_limit_a: [2.5, 2.5, 2.5]
      true_axes:
        moving_mass_kg: [4.0, 8.0, 2.0]
        coulomb_friction_n: [19.5, 26.0, 19.5]
        viscous_friction_n_s_per_m: [65.0, 78.0, 65.0]
        gravity_m_s2: [0.0, 0.0, -9.81]
