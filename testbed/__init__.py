"""testbed: the true robot in MuJoCo, a simulated laser tracker, experiments, and the gymnasium
environment `H4Calibration-v0` (registered here; MuJoCo loads only when it is made)."""

import gymnasium

# max_episode_steps: testbed.env.DEFAULT_BUDGET (not imported here, to keep MuJoCo unloaded)
gymnasium.register(
    id="H4Calibration-v0", entry_point="testbed.env:H4CalibrationEnv", max_episode_steps=30
)
