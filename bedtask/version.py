"""bedtask's version: the one place it is written (pyproject.toml reads it; ``bedtask.__version__`` is it)."""

__version__ = "0.1.0"
