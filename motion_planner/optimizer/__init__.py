"""The optimizing planner (seed 5.6): speeds along the path chosen so that the motor currents
the models require stay inside what the motors and drivers deliver."""
