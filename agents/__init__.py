"""Controllers and learned policies for ``FTCMecanum-v0`` (they use ftc_gym's public API only).

This folder installs as ``ftc_gym.agents`` (``from ftc_gym.agents.pure_pursuit import
PurePursuit``): a top-level ``agents`` package would collide with others of that name
(e.g. ``openai-agents``).
"""

if __name__ == "agents":  # imported by its old name, from a checkout of the repository
    raise ImportError(
        "ftc_gym's controllers moved: `agents` is now `ftc_gym.agents` (e.g. "
        "`from ftc_gym.agents.pure_pursuit import PurePursuit`); the old name collided "
        "with other packages called `agents`"
    )
