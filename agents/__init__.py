"""Controllers and learned policies for ``FTCMecanum-v0`` (they use ftc_gym's public API only)."""
