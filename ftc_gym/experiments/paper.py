"""The paper's published numbers (section 6, 100 trials) and the table layouts."""

from __future__ import annotations

__all__ = ["PAPER_NO_CAMERA", "PAPER_CAMERA", "TABLE_NO_CAMERA", "TABLE_CAMERA", "METRIC_LABELS"]

#: Table "Localization without Camera": mode -> metric -> value.
PAPER_NO_CAMERA = {
    "model": {
        "paper_xy": 2.2432,
        "rmse_theta": 0.1179,
        "rmse_xdot": 0.6692,
        "rmse_ydot": 0.6717,
        "rmse_thetadot": 0.6698,
    },
    "odometry": {
        "paper_xy": 2.9770,
        "rmse_theta": 0.1903,
        "rmse_xdot": 0.4578,
        "rmse_ydot": 0.4120,
        "rmse_thetadot": 0.2286,
    },
    "model+odometry": {
        "paper_xy": 2.8704,
        "rmse_theta": 0.1864,
        "rmse_xdot": 0.3589,
        "rmse_ydot": 0.3271,
        "rmse_thetadot": 0.1996,
    },
}

#: Table "Localization with Camera".
PAPER_CAMERA = {
    "model+odometry": {
        "paper_xy": 2.8704,
        "rmse_x": 6.4336,
        "rmse_y": 8.0909,
        "rmse_theta": 0.1864,
    },
    "model+odometry+camera": {
        "paper_xy": 1.2140,
        "rmse_x": 1.6400,
        "rmse_y": 1.8259,
        "rmse_theta": 0.0956,
    },
}

TABLE_NO_CAMERA = {
    "modes": ("model", "odometry", "model+odometry"),
    "metrics": ("paper_xy", "rmse_xy", "rmse_theta", "rmse_xdot", "rmse_ydot", "rmse_thetadot"),
}
TABLE_CAMERA = {
    "modes": ("model+odometry", "model+odometry+camera"),
    "metrics": ("paper_xy", "rmse_xy", "rmse_x", "rmse_y", "rmse_theta"),
}

METRIC_LABELS = {
    "paper_xy": '(x, y) "RMSE", paper metric sqrt(mean dist) (in)',
    "rmse_xy": "(x, y) RMSE, true (in)",
    "rmse_x": "x RMSE (in)",
    "rmse_y": "y RMSE (in)",
    "rmse_theta": "theta RMSE (rad)",
    "rmse_xdot": "xdot RMSE (in/s)",
    "rmse_ydot": "ydot RMSE (in/s)",
    "rmse_thetadot": "thetadot RMSE (rad/s)",
}
