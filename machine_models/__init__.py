"""Machine models: the one source of truth for physics.

Configuration (config.py) turns a machine YAML into validated parameter containers;
kinematics, motor and friction models are pure JAX functions of those parameters, used alike
by the planners, the simulator and the fitting code.
"""
