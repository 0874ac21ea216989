"""What to measure: choosing the configurations (and targets) of a campaign.

- `selection`: pose selection by an optimality criterion (greedy, exchange, the design bound;
  `h4 select`).
- `target_selection`: the same for a campaign of several targets, from a file of candidates.

May import: calib.robot, calib.data, calib.fit (and the floor: calib.errors, calib.blas).
"""
