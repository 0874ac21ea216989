"""The identification, and the checks that decide whether to believe a dataset or a fit.

- `models`: the paper's calibration models (a structure and the parameters it identifies).
- `weights`: the measurement noise (`SIGMA_POS`, `SIGMA_ROT`) and the weighted Jacobian.
- `identifiability`: rank, conditioning and dependencies of a model at a pose set.
- `gauss_newton`: the one Levenberg-Marquardt loop both fits drive; `normal_equations`: the
  fit by chunks; `robust`: outlier rejection.
- `identify`: the one-probe fit (`fit`, `Calibration`, `FitOptions`); `targets`: the fit of
  several targets with their offsets; `fit_dataset`: a dataset file to either of them.
- `plausibility`: the joint rule, units and quaternion checks, doubts about a fit; `check`:
  everything wrong with a dataset before any fit (`h4 check`). Both register the data on the
  robot, so they sit with the fit.
- `crossvalidation`: held-out errors by configuration folds (`h4 crossvalidate`), run on Dask
  workers by `fold_workers`;
  `model_choice`: several models on the same folds, compared, one chosen (`--model A,B`).
- `evaluation`: residual statistics of predicted against measured poses (`h4 evaluate`).
- `statistics`: confidence intervals and orderings over repeated studies (seeds).

May import: calib.robot, calib.data (and the floor: calib.errors, calib.blas).
"""
