"""Scenario files: the YAML schema, its validation and the objects the runner needs."""

from nsb_transport.scenario.loader import ScenarioError, load_scenario
from nsb_transport.scenario.schema import RecordRates, Scenario

__all__ = ["RecordRates", "Scenario", "ScenarioError", "load_scenario"]
