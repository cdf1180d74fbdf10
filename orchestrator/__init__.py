"""fmpy-based co-simulation master for the CDPR FMUs (after libcosim's structure).

- :mod:`orchestrator.slave`: an adapter over fmpy's ``FMU2Slave``;
- :mod:`orchestrator.system`: FMUs, roles and connections;
- :mod:`orchestrator.algorithms`: Gauss-Seidel and Jacobi fixed-step coupling;
- :mod:`orchestrator.execution`: owns time and calls the observers after each step;
- :mod:`orchestrator.scenario`: TOML scenarios loaded into frozen dataclasses.
"""
