"""What was measured, and what is written: the file formats at the edges.

- `dataset`: a measurement file (CSV) read exactly or refused: joints, poses, units, targets,
  per-row sigma (`read_dataset`, `write_dataset`).
- `outputs`: the output files of a command, planned and written as a group (`plan_outputs`).

May import: calib.robot (and the floor: calib.errors, calib.blas).
"""
