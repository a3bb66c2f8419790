# CoreXY FFF printer: 220 x 220 x 200 mm, NEMA17-class closed-loop steppers on every axis.
# ros__parameters form, so any node takes it with --params-file; motion-control reads the same file.
# Units are SI throughout (m, s, rad, kg, N, A, V, ohm, H).
#
# Sources and reasoning:
# - Belts: GT2 20-tooth pulleys, 40 mm/rev would be common; this machine uses 16-tooth (32 mm/rev)
#   as in the seed's printer (section 5.3.2), inverted (negative) as the seed's wiring is.
# - Z: 8 mm/rev lead screw (T8x8), bed lifted against gravity. E: geared extruder, 7.5 mm of
#   filament per motor revolution (3:1 on a 7.2 mm drive gear).
# - Motors: a 40 mm NEMA17, 2.5 A class (datasheet class: 1.5 ohm, 3.0 mH, 0.42 N*m holding
#   torque at 2.5 A gives kt about 0.17 N*m/A), 54 g*cm^2 rotor; ke = kt in SI units.
# - Moving masses: X carries the toolhead (0.45 kg); Y carries the X gantry and toolhead (1.1 kg);
#   the bed with its frame is 1.6 kg. Friction offsets are linear-rail class values.
# - Trapezoid limits come from the motor and axis models (limits.source: models).
/**:
  ros__parameters:
    machine:
      name: corexy_printer
      demo_job: demo_part.gcode     # the built-in job of `motion-control run`
      kinematics: corexy                # corexy | cartesian | linear
      axis_names: [x, y, z, e]
      actuator_names: [a, b, z, e]
      # rad of actuator per m of axis travel. CoreXY: a = (x - y) r_a, b = (x + y) r_b.
      rads_per_m: [-196.349540849, -196.349540849, 785.398163397, 837.758040957]
      workspace_min_m: [0.0, 0.0, 0.0]
      workspace_max_m: [0.22, 0.22, 0.20]
      start_position_m: [0.0, 0.0, 0.0, 0.0]
      gcode:
        # G-code dialect (docs/gcode.md): like Klipper, a printer skips a code it does not know
        # (BambuStudio's G392, M1002, ...) with a counted warning; code_policy overrides per code.
        unknown_codes: warn
        code_policy:
          G29.2: warn
        # Firmware retraction G10/G11 (as Klipper's [firmware_retraction] defaults, in m, m/s).
        retract_length_m: 0.0008
        retract_speed_m_s: 0.035
        unretract_extra_length_m: 0.0
        unretract_speed_m_s: 0.035
      limits:
        # models: per-axis max velocity and acceleration derived from the motor and axis models
        # below, keeping required current within model_margin of what the motors can deliver
        # (seed 7.3.1; `motion-control models limits` prints them). config: give them here as
        # max_velocity_m_s: [0.30, 0.30, 0.015, 0.08] and max_accel_m_s2: [3.0, 3.0, 0.3, 10.0].
        source: models
        model_margin: 0.8
        actuator_max_velocity_rad_s: [110.0, 110.0, 60.0, 80.0]   # 0: no actuator limit
        actuator_max_accel_rad_s2: [0.0, 0.0, 0.0, 0.0]
        rapid_velocity_m_s: 0.30
        junction_deviation_m: 0.00005
        square_corner_velocity_m_s: 0.0   # > 0: Klipper's square_corner_velocity instead of junction_deviation_m
        # Optimizing planner: each corner becomes an arc that leaves the corner by at most this
        # (LinuxCNC's G64 P). 0.05 mm is a quarter of a 0.2 mm layer and an eighth of a 0.4 mm
        # bead: invisible in a print, yet a 90 degree corner gets a 0.12 mm radius instead of a stop.
        blend_tolerance_m: 0.00005
        optimizer_horizon_m: 0.5   # optimizing planner: path per receding horizon, 500 mm, as the seed's printer (5.6.2): several braking distances at full speed
      motors:                           # nominal: what the planner believes
        resistance_ohm: [1.5, 1.5, 1.5, 1.5]
        inductance_h: [0.0030, 0.0030, 0.0030, 0.0030]
        pole_pairs: [50, 50, 50, 50]
        ke_v_s_per_rad: [0.17, 0.17, 0.17, 0.17]
        kt_nm_per_a: [0.17, 0.17, 0.17, 0.17]
        kd_nm_s_per_rad: [0.00005, 0.00005, 0.00005, 0.00005]
        coulomb_friction_nm: [0.004, 0.004, 0.004, 0.004]
        rotor_inertia_kg_m2: [5.4e-6, 5.4e-6, 6.5e-6, 5.4e-6]   # Z adds the 8 mm screw and coupler
        supply_voltage_v: [24.0, 24.0, 24.0, 24.0]
        current_limit_a: [2.5, 2.5, 2.5, 2.5]
        # ^ the driver's limit on its current target (CONFIGURE current_limit_a): the rated current of
        # a 2.5 A class NEMA17, about what a DRV8251A bridge gives (docs/driver-protocol.md 5.2).
        # OVER_CURRENT trips above 1.25 x the limit (3.1 A, driver-protocol.md 9.3): only a fault
        # gets there, as the targets never exceed the limit and near the no-load speed are held to
        # what the supply drives. The simulator's H-bridge limits at 1.3 x the true limit, above it.
      axes:
        moving_mass_kg: [0.45, 1.1, 1.6, 0.0]
        coulomb_friction_n: [2.0, 3.0, 4.0, 0.0]
        viscous_friction_n_s_per_m: [2.0, 3.0, 20.0, 0.0]
        gravity_m_s2: [0.0, 0.0, -9.81, 0.0]
      # The simulator's "true" machine: differs from the nominal model the way a real build does,
      # so that fitting has something to find: kt 8% low (a weaker motor than its datasheet),
      # axis friction 30% high (belt tension, rail preload), R 5% high (warm windings).
      true_motors:
        resistance_ohm: [1.575, 1.575, 1.575, 1.575]
        inductance_h: [0.0030, 0.0030, 0.0030, 0.0030]
        pole_pairs: [50, 50, 50, 50]
        ke_v_s_per_rad: [0.1564, 0.1564, 0.1564, 0.1564]
        kt_nm_per_a: [0.1564, 0.1564, 0.1564, 0.1564]
        kd_nm_s_per_rad: [0.00005, 0.00005, 0.00005, 0.00005]
        coulomb_friction_nm: [0.004, 0.004, 0.004, 0.004]
        rotor_inertia_kg_m2: [5.4e-6, 5.4e-6, 6.5e-6, 5.4e-6]
        supply_voltage_v: [24.0, 24.0, 24.0, 24.0]
        current_limit_a: [2.5, 2.5, 2.5, 2.5]
      true_axes:
        moving_mass_kg: [0.45, 1.1, 1.6, 0.0]
        coulomb_friction_n: [2.6, 3.9, 5.2, 0.0]
        viscous_friction_n_s_per_m: [2.6, 3.9, 26.0, 0.0]
        gravity_m_s2: [0.0, 0.0, -9.81, 0.0]
