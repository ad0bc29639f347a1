"""Real arms in 3-D: arms read from MJCF/URDF and their checks, 3-D scenes on both plants,
the closed loop and its levels, suspects, sensitivity, sweep and the spatial suite."""
