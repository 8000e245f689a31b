"""hopplan: plan and check propellantless hop (self-toss) maneuvers of free-flying robots."""

__version__ = "0.1.0"  # the one place the version is written; pyproject.toml reads it from here
