"""Scenario files: the only place text becomes objects."""

from nadare.scenario.load import ScenarioError, builtin_names, load_scenario

__all__ = ["ScenarioError", "builtin_names", "load_scenario"]
