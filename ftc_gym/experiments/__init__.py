"""The paper's experiments (section 6): Monte Carlo tables and Figures 7-13, and the
``ftc-gym reproduce`` command. This top layer may import :mod:`ftc_gym.agents`."""
