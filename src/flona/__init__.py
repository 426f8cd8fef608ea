"""flona: floor-plan guided visual navigation."""

__version__ = "0.1.0"
