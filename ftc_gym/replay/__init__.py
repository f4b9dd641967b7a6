"""Log replay and export: run any estimator over recorded sensor data."""
