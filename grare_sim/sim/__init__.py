"""Simulation: cell, robot, objects, scenes and rendering."""
