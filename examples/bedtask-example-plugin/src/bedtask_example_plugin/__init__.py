"""An example bedtask plug-in: a pick-point strategy, a coverage checker and a node type (see README.md)."""
