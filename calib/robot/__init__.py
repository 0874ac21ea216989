"""What the robot is: its description and its exact kinematics, before anything is measured.

- `description`: the robot description (TOML, `calib/robots/`): `Robot`, `load_robot`.
- `describe`: a description derived from a URDF, and one checked against it (`h4 describe`).
- `kinematics`: the chain's frames, the loop closure, the analytic Jacobian (`evaluate`);
  `chain_batch`: the frames of all poses at once, component-major (the fit's hot path);
  `kernels_pose` (its tables in `fused`) and `kernels`: an evaluation in one compiled pass
  (numba), loaded only where `chain_batch.compiled` says.
- `four_bar`, `spatial_closure`: the parallelogram's planar and spatial closures.
- `gravity`: the static gravity model of the arm (Model 5's regressor).
- `sampling`: joint configurations within the limits and away from the loop's singularity.
- `transforms`: rotations and homogeneous transforms.

May import: nothing of the other rooms (only the floor: calib.errors, calib.blas).
"""
