"""Optimal maneuvers: problems, their collocation, the search over local optima, validation."""
