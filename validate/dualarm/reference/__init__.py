"""The MuJoCo side: the generated models (MJCF) and the MuJoCo plant with its readers and
the reference loop."""
