"""The co-simulation core: generic, it knows nothing about what the FMUs model.

After libcosim's structure:

- :mod:`.protocol`: what the core asks of a slave, whatever its FMI version;
- :mod:`.slave`: an FMU instance of FMI 2.0 or 3.0, over the ctypes bindings of
  :mod:`.fmi2_binding` and :mod:`.fmi3_binding`;
- :mod:`.system`: FMUs, their interfaces and connections, and the checks of both;
- :mod:`.algorithms`: Gauss-Seidel and Jacobi fixed-step coupling;
- :mod:`.execution`: owns time, runs the algorithm and calls the observers;
- :mod:`.observers`: observers, each declaring the variables it reads (a time series in
  memory, a CSV recorder, a progress bar);
- :mod:`.archive`: what an FMU's archive may hold before it is extracted;
- :mod:`.errors`: the exceptions.

Nothing here imports :mod:`orchestrator.cdpr` or :mod:`components`.
"""
