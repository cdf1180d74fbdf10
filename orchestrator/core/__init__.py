"""The co-simulation core: generic, it knows nothing about what the FMUs model.

After libcosim's structure:

- :mod:`.slave`: an FMU instance, driven through fmpy's ctypes bindings;
- :mod:`.system`: FMUs, their interfaces and connections, and the checks of both;
- :mod:`.algorithms`: Gauss-Seidel and Jacobi fixed-step coupling;
- :mod:`.execution`: owns time, runs the algorithm and calls the observers;
- :mod:`.observers`: observers, each declaring the variables it reads (a time series in
  memory, a CSV recorder, a progress bar);
- :mod:`.archive`: what an FMU's archive may hold before it is extracted;
- :mod:`.errors`: the exceptions.

Nothing here imports :mod:`orchestrator.cdpr` or :mod:`components`.
"""
