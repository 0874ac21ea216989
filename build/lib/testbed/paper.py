"""Numbers printed in To & Webb (2012), for experiments to compare against.

Table III is in 1e-3 m and 1e-3 rad; Table IV in mm and degrees; Table V in mm and degrees.
Parameter names follow interfaces.md.
"""

from __future__ import annotations

# Table III, "Input" column: the simulated errors [1e-3 m, 1e-3 rad].
TABLE3_INPUT: dict[str, float] = {
    "theta_1": -1, "d_1": -4, "a_1": -1, "alpha_1": 4,
    "theta_2": 3, "a_2": -1,
    "theta_2p": -2, "d_2p": -3, "a_2p": -2, "alpha_2p": 3, "beta_2p": 0,
    "d_3p": -2, "a_3p": -3, "alpha_3p": 2, "beta_3p": 0,
    "d_4p": -1, "a_4p": -4, "alpha_4p": 1, "beta_4p": 0,
    "theta_3": 0, "d_3": 4, "a_3": 1, "alpha_3": -1,
    "theta_4": 3, "d_4": 3, "a_4": 2, "alpha_4": -2,
    "theta_5": 2, "d_5": 2, "a_5": 3, "alpha_5": -3,
    "theta_6": 1, "d_6": 1, "a_6": 4, "alpha_6": -4,
}  # fmt: skip

# Table III, Model 1 "Identified" column [1e-3 m, 1e-3 rad], and what each value stands for
# where it is a group of the inputs.
TABLE3_IDENTIFIED: dict[str, float] = {
    "theta_1": -0.9999, "d_1": -4.0000, "a_1": -1.0000, "alpha_1": 4.0000,
    "theta_2": 2.9905, "a_2": -1.0000,
    "theta_2p": -1.9992, "a_2p": 2.0089, "alpha_2p": 2.9962, "beta_2p": 0.0,
    "a_3p": -3.0089, "alpha_3p": 2.0000, "beta_3p": 0.0,
    "d_3": -2.0024, "a_3": 0.9949, "alpha_3": -0.8785,
    "theta_4": 3.9888, "d_4": 3.0004, "a_4": 2.0000, "alpha_4": -2.0000,
    "theta_5": 2.0, "d_5": 2.0, "a_5": 3.0, "alpha_5": -3.0,
    "theta_6": 1.0, "d_6": 1.0, "a_6": 4.0, "alpha_6": -4.0,
}  # fmt: skip
TABLE3_NOTES: dict[str, str] = {
    "theta_2p": "theta_2p + theta_3",
    "a_2p": "a_2p - a_4p",
    "d_3": "d_2p + d_3p + d_4p + d_3",
    "alpha_3": "alpha_3 + alpha_4p cos(7 deg)",
    "theta_4": "theta_4 + alpha_4p sin(7 deg)",
}
TABLE3_ITERATIONS = 7  # "Model 1 (after 7 iterations)"; Fig. 5 says it converged after five
TABLE3_RESIDUAL_MM = 3.4e-5  # average residual error, Sec. 3
FIG5_ITERATIONS = {"proposed": 5, "marie_et_al": 400}

# Table IV: residual errors on the 90 calibration configurations of the real robot.
# Columns: mean p, std p [mm]; mean, std of roll, pitch, yaw errors [deg].
TABLE4: dict[str, tuple[float, ...]] = {
    "nominal": (5.03, 0.66, 2.380, 1.283, 0.787, 0.571, 3.530, 0.917),
    "serial": (1.14, 0.60, 0.015, 0.013, 0.026, 0.020, 0.021, 0.016),
    "parallelogram": (1.08, 0.38, 0.015, 0.011, 0.020, 0.014, 0.020, 0.015),
    "serial+compliance": (0.78, 0.35, 0.015, 0.010, 0.020, 0.010, 0.020, 0.010),
    "parallelogram+compliance": (0.38, 0.18, 0.008, 0.007, 0.008, 0.005, 0.010, 0.007),
}

# Table V: parallelogram parameters identified by Model 4 on the real robot, (value, std),
# lengths in mm, angles in degrees.
TABLE5: dict[str, tuple[float, float]] = {
    "theta_2": (-0.05, 0.02), "a_2": (-0.06, 0.02),
    "alpha_2": (0.02, 0.01), "beta_2": (0.01, 0.006),
    "theta_2p": (-0.56, 0.02), "a_2p": (-1.52, 0.37),
    "a_3p": (-1.12, 0.37), "alpha_3p": (-0.01, 0.004), "beta_3p": (0.01, 0.003),
    "d_3": (-0.98, 0.25), "a_3": (0.34, 0.17), "alpha_3": (-0.02, 0.007),
}  # fmt: skip
