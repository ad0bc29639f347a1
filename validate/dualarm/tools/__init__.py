"""Tools around the gate: the sweep of random correct models, planted-error sensitivity,
the benchmark, the viewer."""
