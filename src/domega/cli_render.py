"""CLI commands that render: ``render`` and ``demo`` (filled in with the reference sum)."""


def add_commands(sub, add_env_args) -> None:
    return None
