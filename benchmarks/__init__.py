"""lie_opt's benchmarks: ``python -m benchmarks run|plot|table|compare|export-models`` (README.md).

Importing this package imports neither jax nor mujoco: ``run`` sets the backend and dtype first
(:func:`benchmarks.common.setup_jax`), and mujoco is imported only where it is used.
"""
