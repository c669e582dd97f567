"""Drivers: adapters that implement bedtask.manipulator.Manipulator."""
