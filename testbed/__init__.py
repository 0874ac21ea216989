"""testbed: the true robot in MuJoCo, a simulated laser tracker, experiments."""
