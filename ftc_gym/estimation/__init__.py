"""State estimation: a generic EKF, the paper's robot model, localization modes, metrics,
and the Gymnasium wrapper that runs the filter every control step."""
