"""Using a calibration: compensating a robot's commands, exporting it, scoring it by ISO 9283.

- `compensation`: joint commands that put the calibrated robot's tool where it was asked
  (`h4 compensate`).
- `export`: a calibration as a calibrated description, a parameter table (`h4 export`).
- `urdf`: a calibration as a URDF (`h4 export --format urdf`).
- `iso9283`: ISO 9283 pose accuracy and repeatability (`h4 iso9283`).

May import: calib.robot, calib.data, calib.fit (and the floor: calib.errors, calib.blas).
"""
