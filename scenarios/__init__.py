"""Scenario files shipped with cdpr-cosim (installed as ``orchestrator.scenarios``)."""
